"""The hierarchical planner (the paper's Figure 4): assignment, then the low level; when the low
level fails for an assignment, the next-best assignments (Murty's k-best) before giving up.

`plan(scenario, options)` returns a `Plan` ready for `plan.json`, with every attempt recorded
(`PlanInfo.attempts`): which assignment, its Dubins total, the low level's status and what was
wrong.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from rendezvous.planner.assignment import assign, cost_matrix, k_best
from rendezvous.planner.feasibility import require_feasible
from rendezvous.planner.lowlevel import LowLevelOptions, LowLevelResult, plan_for_assignment
from rendezvous.planner.plan_info import Attempt, PlanInfo
from rendezvous.planner.plan_io import Plan, Trajectory
from rendezvous.planner.scenario import Scenario
from rendezvous.planner.status import PlanStatus
from rendezvous.planner.transcription import ALL_AVOIDANCE


@dataclass(frozen=True)
class PlanOptions:
    low: LowLevelOptions = field(default_factory=LowLevelOptions)
    assignment_solver: str = "hungarian"
    max_assignments: int = 3  # assignments tried, best first
    fallback_guess: str | None = "dubins"  # tried on the best assignment when the guess fails
    feasibility: bool = True  # refuse what no trajectory can satisfy before solving (exit 2)


def _trajectories(scenario: Scenario, low: LowLevelResult) -> list[Trajectory]:
    t = np.linspace(0.0, scenario.rendezvous_time, scenario.intervals + 1)
    out = []
    for i, (u, j) in enumerate(zip(scenario.uavs, low.assignment.points, strict=True)):
        out.append(Trajectory(id=u.id, point=j + 1, t=t.copy(), states=low.nominal.states[i].copy(),
                              controls=low.nominal.controls[i].copy()))
    return out


def _attempt(scenario: Scenario, low: LowLevelResult, seconds: float, guess: str) -> Attempt:
    return Attempt(guess=guess, rank=low.assignment.rank,
                   assignment=tuple(low.assignment.pairs(scenario)),
                   dubins_total_m=low.assignment.total_length, status=low.status,
                   objective=low.objective, iterations=len(low.iterations), repairs=low.repairs,
                   time_s=seconds, violations=low.scp.violations, fine_check=low.check.summary(),
                   messages=tuple(low.messages),
                   diagnosis=None if low.status is PlanStatus.CONVERGED else tuple(diagnose(low)))


def plan(scenario: Scenario, options: PlanOptions | None = None,
         log: Callable[[dict[str, Any]], None] | None = None,
         say: Callable[[str], None] | None = None) -> Plan:
    o = options or PlanOptions()
    t0 = time.perf_counter()
    feasibility = require_feasible(scenario).summary() if o.feasibility else None
    costs = cost_matrix(scenario)
    first = assign(scenario, o.assignment_solver, costs)
    if o.max_assignments > 1:
        ranked = [first] + [a for a in k_best(scenario, o.max_assignments, costs)
                            if a.points != first.points][: o.max_assignments - 1]
    else:
        ranked = [first]
    ranked = [replace(a, rank=rank) for rank, a in enumerate(ranked, start=1)]
    t_assign = time.perf_counter() - t0
    attempts: list[Attempt] = []
    best: LowLevelResult | None = None
    best_guess = o.low.guess
    t_scp = 0.0
    # each assignment from the guess asked for; the best one also from the fallback guess before
    # the next assignments
    tries = [(a, g) for a in ranked
             for g in ((o.low.guess, o.fallback_guess)
                       if a.rank == 1 and o.fallback_guess not in (None, o.low.guess)
                       else (o.low.guess,))]
    for a, guess in tries:
        fallback = guess != o.low.guess
        if say and not fallback:
            say(f"assignment {a.rank}: " + ", ".join(f"UAV {p['uav']} -> P{p['point']}"
                                                    for p in a.pairs(scenario))
                + f" (Dubins total {a.total_length:.0f} m)")
        t1 = time.perf_counter()
        low = plan_for_assignment(scenario, a, replace(o.low, guess=guess), log=log)
        seconds = time.perf_counter() - t1
        t_scp += seconds
        record = _attempt(scenario, low, seconds, guess)
        attempts.append(record)
        if say:
            say(f"  {f'with the {guess} guess' if fallback else 'low level'}: {low.status} after "
                f"{len(low.iterations)} iterations ({seconds:.2f} s)"
                + ("" if record.diagnosis is None else ": " + "; ".join(record.diagnosis[:3])))
        if best is None or _better(low, best):
            best, best_guess = low, guess
        if low.status is PlanStatus.CONVERGED:
            break
    assert best is not None
    timing = {"assignment_s": t_assign, "scp_s": t_scp, "solver_s": best.solve_time,
              "total_s": time.perf_counter() - t0}
    tr = best.transcription
    info = PlanInfo(
        objective_kind=o.low.transcription.objective,
        solver=o.low.scp.solver,
        discretization=o.low.transcription.discretization,
        trust_rule=o.low.scp.trust_rule,
        initial_guess=best_guess,
        formation_reference=tuple(best.nominal.formation.tolist()),
        course_turns=tuple(tr.course_turns.tolist()),
        planning_separation_m=scenario.planning_separation,
        fine_check=best.check.summary(),
        violations=best.scp.violations,
        attempts=tuple(attempts),
        diagnosis=None if best.status is PlanStatus.CONVERGED else tuple(diagnose(best)),
        other={} if feasibility is None else {"feasibility": feasibility},
    )
    return Plan(scenario=scenario, status=best.status, objective=best.objective,
                trajectories=_trajectories(scenario, best), iterations=best.iterations,
                timing=timing, info=info, check=best.check)


def _better(a: LowLevelResult, b: LowLevelResult) -> bool:
    """Converged beats not converged; then the smaller total violation; then the objective."""
    if (a.status is PlanStatus.CONVERGED) != (b.status is PlanStatus.CONVERGED):
        return a.status is PlanStatus.CONVERGED
    va = sum(a.scp.violations.values())
    vb = sum(b.scp.violations.values())
    if abs(va - vb) > 1e-6:
        return va < vb
    return a.objective < b.objective


def diagnose(low: LowLevelResult) -> list[str]:
    """What is violated, and by how much, in a plan that did not converge."""
    tr, nom, s = low.transcription, low.nominal, low.transcription.scenario
    v = tr.violations(nom, ALL_AVOIDANCE, low.clearance)
    out = []
    d = v["defect"]
    if d.size and d.max() > 1e-3:
        i, k, c = np.unravel_index(np.argmax(d / tr.ds), d.shape)
        name = ("x", "y", "h", "V", "chi", "gamma")[c]
        out.append(f"dynamics: UAV {s.uavs[i].id} interval {k} ({tr.t[k]:.0f}-{tr.t[k + 1]:.0f} s) "
                   f"{name} defect {d[i, k, c]:.3g}")
    for key in ("obstacle", "separation"):
        arr = v.get(key)
        if arr is not None and arr.size and arr.max() > 0.05:
            idx = np.unravel_index(np.argmax(arr), arr.shape)
            if key == "obstacle":
                i, k, o = idx
                out.append(f"obstacle {o + 1}: UAV {s.uavs[i].id} {arr[idx]:.1f} m inside at "
                           f"t = {tr.t[k + 1]:.0f} s")
            else:
                p, k = idx
                i, j = tr.pairs[p]
                out.append(f"separation: UAVs {s.uavs[i].id} and {s.uavs[j].id} "
                           f"{arr[idx]:.1f} m short of {tr.pair_need[p]:.1f} m at "
                           f"t = {tr.t[k + 1]:.0f} s")
    for key in ("state", "control", "energy"):
        arr = v.get(key)
        if arr is not None and arr.size and arr.max() > 1e-3:
            out.append(f"{key} limits exceeded by up to {arr.max():.3g}")
    out += low.check.failures(s)
    return out or ["no constraint violated; the iteration limit stopped it before (34) held"]

