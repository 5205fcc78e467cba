"""In-flight replanning: the rest of the flight from every UAV's current state, in the wind now
known, to the same rendezvous time, warm-started from the plan being flown.

`replan(plan, t_measured, states, wind)`:
1. the new plan takes effect at the first node of the plan's time grid at least `latency` seconds
   after the measurement (`t_start = k0 h`), so the new trajectories continue the old grid and the
   warm start is the old plan's nodes k0..K;
2. every UAV's measured state (air-relative speed, course and flight-path angle, as the planner
   models it) is predicted to t_start with the point-mass dynamics under the old plan's controls in
   the new wind (`predict_states`);
3. the remaining problem is the scenario from t_start: those states as initial states,
   rendezvous time tf - t_start, K - k0 intervals, the new wind, the same assignment and terminal
   course turns;
4. the warm start keeps the old plan's ground path and re-derives the air-relative speed, course
   and flight-path angle in the new wind (`rewind_nominal`), with the predicted initial state and
   the terminal speed, course and angle blended in (`blend_ends`); its controls are the old
   plan's, changed by what turns the new V, chi, gamma differently. When that warm start is
   already consistent and flyable (re-integrated), it is the plan and nothing is solved;
5. otherwise the SCP (phase 2, avoidance on) runs one step at a time (`_solve`): the first step in
   the penalized (soft) form, the next ones in the hard form (a third the size) until a hard step
   needs the soft fallback; the energy objective; Clarabel to 1e-3; obstacles out of reach left
   out. After each step whose node defect is small the iterate is re-integrated on the fine grid
   (`fine_check`): the first that passes the flyable tests (`flyable`) is the plan, as
   re-integrated (consistent by construction); a dip between nodes raises the margins there
   (one repair round). A step that converges gets the fine check and repair rounds of a fresh
   plan. No consistent plan in sight after `give_up` steps: the replan stops (the loop tries
   again later). The last step is re-integrated too: flyable, it is the plan ("flyable", even
   when its node defect was too large to check it earlier); consistent and safe but short of
   the formation, it is "partial";
6. only when asked (`allow_reassignment`) is the assignment reconsidered after a failure: the
   wind-aware (trochoidal) costs from the predicted states (`rendezvous.planner.trochoid`) pick
   the best assignment and, if it differs, the low level plans it from a Dubins guess.
The result carries the remaining plan (`sub`, times from 0 at t_start), the whole-flight plan
stitched from the old nodes before k0 and the new ones after (`plan`, for missions and reports),
and what it cost.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from rendezvous.planner.assignment import Assignment, cost_matrix, solve_hungarian, turning_radii
from rendezvous.planner.dynamics import integrate_foh
from rendezvous.planner.fine_check import FineCheck, fine_check, repair_margins
from rendezvous.planner.lowlevel import FORMATION_TOLERANCE, LowLevelOptions, plan_for_assignment
from rendezvous.planner.plan_info import PlanInfo
from rendezvous.planner.plan_io import Plan, Trajectory
from rendezvous.planner.scenario import UAV, Scenario
from rendezvous.planner.scp import ScpOptions, solve_scp, violation_summary
from rendezvous.planner.solvers import make_backend
from rendezvous.planner.transcription import Nominal, Transcription, TranscriptionOptions
from rendezvous.planner.trochoid import wind_cost_matrix


@dataclass(frozen=True)
class ReplanOptions:
    latency: float = 1.0  # s from the measurement to when new missions can take effect
    min_intervals: int = 3  # fewer remaining intervals than this: too late to replan
    # initial trust region (x, y, h, V, chi, gamma): small in position (the warm start is close),
    # room in speed and angles for the terminal conditions the new wind moves
    trust0: tuple[float, ...] = (250.0, 250.0, 40.0, 8.0, 0.8, 0.1)
    max_iterations: int = 8
    # (34)'s step tolerance: the replan stops at the first iterate that meets every constraint
    # with a step below this (the old plan is close to optimal already; feasibility matters)
    eps: tuple[float, ...] = (20.0, 20.0, 5.0, 1.0, 0.03, 0.02)
    repair_rounds: int = 1
    fine_dt: float = 0.25  # s, the fine-grid check's step
    # the subproblem: the penalized (soft) form from the first step (the hard one is mostly
    # infeasible from a warm start in a new wind, and finding that out costs a whole solve), the
    # energy objective (a QP; docs/replanning.md compares it with the L2 one), Clarabel to a
    # looser tolerance (the step is re-linearized anyway)
    transcription: TranscriptionOptions = field(
        default_factory=lambda: TranscriptionOptions(objective="energy", soft=True))
    solver: str = "clarabel"
    solver_tol: float = 1e-3
    # obstacles farther than this from every node of the warm start (beyond their radius and
    # margin) are left out of the subproblem (their slacks are most of its size); the checks
    # still see every obstacle
    obstacle_reach: float = 600.0
    # an iterate is checked on the fine grid (re-integrated from its controls) once its node
    # defect is below this; the first that passes the flyable tests is taken, as re-integrated
    check_defect: float = 1.0
    # steps in the soft form before the hard one is tried (a near-consistent nominal makes the
    # hard subproblem feasible, and it is a third the size); None: soft throughout
    hard_after: int | None = 1
    # a new assignment is planned from scratch (a whole low level: seconds) when the fixed one
    # fails; off by default (docs/replanning.md: what it cost and rescued on the bench)
    allow_reassignment: bool = False
    # (steps, m): a replan whose node defect is still above this after that many steps stops
    # there (docs/replanning.md: how far the flyable ones were by then)
    give_up: tuple[int, float] = (4, 8.0)
    # a plan that stops short of (34) is still flown when its re-integrated trajectories are
    # this close to every constraint (then they are the plan)
    flyable_violation: float = 0.5  # m of separation / obstacle / zone, m/s and rad of bounds
    flyable_energy: float = 0.03  # m/s^2 over the energy-rate band
    flyable_formation: float = 2.5  # m, re-integrated formation error
    speed_headroom: float | None = 1.0  # m/s kept from the speed limits; None: the scenario's
    # m/s^2: a UAV starting outside the headroom band gets a band of its own that closes in at
    # this rate (Limits.speed_headroom_ramp); 0: the band shrinks for every UAV instead; None:
    # the scenario's
    speed_headroom_ramp: float | None = None
    blend_start: int = 5  # nodes over which the initial deviation from the old plan fades out
    blend_end: int = 8  # nodes over which the terminal speed, course, angle are blended in


@dataclass
class ReplanResult:
    status: str  # "converged", or why not ("too_late", "max_iterations", "fine_check_failed", ...)
    plan: Plan  # the whole flight: old nodes before k_start, new ones from it
    sub: Plan  # the remaining flight only, its time 0 at t_start
    t_measured: float
    t_start: float
    k_start: int
    wind: tuple[float, float]
    objective: float
    iterations: int
    solve_time: float  # s of wall time for the whole replan
    cpu_time: float  # s of this process's CPU time for it (what it costs on a machine of its own)
    solver_time: float  # s inside the convex solver
    assignment_changed: bool
    predicted: dict[int, np.ndarray]  # UAV id -> predicted state at t_start
    messages: list[str] = field(default_factory=list)
    # m, the re-integrated formation error of the remaining plan (nan: not checked)
    formation_error: float = math.nan

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def usable(self) -> bool:
        """Converged, or close enough to be flown (see ReplanOptions.flyable_*)."""
        return self.status in ("converged", "flyable")

    @property
    def partial(self) -> bool:
        """Safe (separation, obstacles, bounds, energy) but short of the formation: flown only
        when it misses the formation by less than the plan being flown (the loop decides)."""
        return self.status == "partial"

    def summary(self) -> dict[str, Any]:
        return {"t_measured_s": self.t_measured, "t_start_s": self.t_start, "status": self.status,
                "formation_error_m": (None if math.isnan(self.formation_error)
                                      else self.formation_error),
                "wind_mps": list(self.wind), "objective": self.objective,
                "iterations": self.iterations, "solve_time_s": self.solve_time,
                "cpu_time_s": self.cpu_time,
                "solver_time_s": self.solver_time, "assignment_changed": self.assignment_changed,
                "assignment": self.plan.assignment, "messages": list(self.messages)}


def _wrap_to(angle: float, near: float) -> float:
    return near + math.remainder(angle - near, 2.0 * math.pi)


def start_node(plan: Plan, t_measured: float, latency: float) -> int:
    """First node of the plan's grid at least `latency` s after `t_measured`."""
    t = plan.trajectories[0].t
    return int(np.searchsorted(t, t_measured + latency - 1e-6))


def predict_states(plan: Plan, t_measured: float, states: dict[int, np.ndarray], t_start: float,
                   wind: tuple[float, float]) -> dict[int, np.ndarray]:
    """Measured states (x, y, h, V, chi, gamma; air-relative) propagated to `t_start` under the
    plan's controls (linear between its nodes) in `wind`."""
    if t_start <= t_measured + 1e-9:
        return {u: np.asarray(s, dtype=float).copy() for u, s in states.items()}
    ids = [tr.id for tr in plan.trajectories]
    tn = plan.trajectories[0].t
    grid = np.array([t_measured, t_start])
    u = np.array([[[np.interp(tt, tn, plan.trajectory(i).controls[:, c]) for c in range(3)]
                   for tt in grid] for i in ids])
    s0 = np.array([states[i] for i in ids], dtype=float)
    w = np.array(wind, dtype=float) if any(wind) else None
    _, x = integrate_foh(s0, u, grid, 0.1, w)
    return {i: x[n, -1].copy() for n, i in enumerate(ids)}


def rewind_nominal(states: np.ndarray, t: np.ndarray, old_wind: tuple[float, float],
                   new_wind: tuple[float, float], limits: Any) -> tuple[np.ndarray, np.ndarray]:
    """The same ground path in another wind: air-relative V, chi, gamma from the ground velocity
    (the old air velocity plus the old wind) less the new wind, and the controls that turn them."""
    S = np.array(states, dtype=float)
    V, chi, gam = S[..., 3], S[..., 4], S[..., 5]
    g = np.stack([V * np.cos(gam) * np.cos(chi) + old_wind[0], V * np.cos(gam) * np.sin(chi)
                  + old_wind[1], V * np.sin(gam)], axis=-1)
    a = g.copy()
    a[..., 0] -= new_wind[0]
    a[..., 1] -= new_wind[1]
    va = np.linalg.norm(a, axis=-1)
    chi_new = chi + np.angle(np.exp(1j * (np.arctan2(a[..., 1], a[..., 0]) - chi)))
    gam_new = np.arcsin(np.clip(a[..., 2] / np.maximum(va, 1e-6), -1.0, 1.0))
    S[..., 3], S[..., 4], S[..., 5] = va, chi_new, gam_new
    return S, controls_of(S, t, limits)


def blend_ends(S: np.ndarray, start: np.ndarray, terminal: np.ndarray, n_start: int, n_end: int
               ) -> np.ndarray:
    """The nominal (N, K+1, 6) moved to begin at `start` (N, 6), its deviation fading out over
    `n_start` nodes, and to end at the terminal (h, V, chi, gamma) `terminal` (N, 4), fading in
    over the last `n_end` nodes: the initial and terminal conditions then hold at the nominal,
    inside any trust region."""
    S = S.copy()
    k1 = S.shape[1]
    k = np.arange(k1)
    w0 = np.clip(1.0 - k / max(n_start, 1), 0.0, 1.0)
    S += (start - S[:, 0])[:, None, :] * w0[None, :, None]
    w1 = np.clip(1.0 - (k1 - 1 - k) / max(n_end, 1), 0.0, 1.0)
    S[..., 2:] += (terminal - S[:, -1, 2:])[:, None, :] * w1[None, :, None]
    S[:, 0] = start
    return S


def controls_of(S: np.ndarray, t: np.ndarray, limits: Any) -> np.ndarray:
    """Controls (N, K+1, 3) that turn the nominal's V, chi, gamma (finite differences), within
    the limits (unclipped when `limits` is None)."""
    V, chi, gam = S[..., 3], S[..., 4], S[..., 5]
    U = np.stack([np.gradient(V, t, axis=-1), V * np.cos(gam) * np.gradient(chi, t, axis=-1),
                  V * np.gradient(gam, t, axis=-1)], axis=-1)
    return U if limits is None else np.clip(U, limits.u_min, limits.u_max)


def terminal_targets(scenario: Scenario, points: tuple[int, ...], turns: np.ndarray) -> np.ndarray:
    """Terminal (h, V, chi, gamma) of each UAV (N, 4), chi at its multiple of 2 pi (as the
    transcription's terminal equalities)."""
    f = scenario.final
    return np.array([(f.altitude + scenario.formation.offsets[j, 2], f.speed,
                      f.course + 2.0 * np.pi * turns[i], f.flight_path_angle)
                     for i, j in enumerate(points)])


def remaining_scenario(scenario: Scenario, t_start: float, intervals: int,
                       initial: dict[int, np.ndarray], wind: tuple[float, float],
                       headroom: float | None = None, ramp: float | None = None) -> Scenario:
    """The scenario of the rest of the flight: these initial states, the time left, the wind.
    The speed headroom (kept for a wind the plan does not know) is `headroom` unless None. A UAV
    whose current speed lies inside it (it must stay feasible at the first node) shrinks it for
    every UAV; with a `ramp` (m/s^2, `Limits.speed_headroom_ramp`; None: the scenario's) only
    that UAV's band is widened near the start, closing in at that rate, and the headroom shrinks
    for every UAV only when one is within 1 m/s of a speed limit."""
    uavs = tuple(UAV(id=u.id, position=tuple(float(v) for v in initial[u.id][:3]),  # type: ignore
                     speed=float(initial[u.id][3]), course=float(initial[u.id][4]),
                     flight_path_angle=float(initial[u.id][5])) for u in scenario.uavs)
    lim = scenario.limits if headroom is None else replace(scenario.limits, speed_headroom=headroom)
    if ramp is not None:
        lim = replace(lim, speed_headroom_ramp=ramp)
    lo, hi = lim.speed
    room = min(min(u.speed - lo, hi - u.speed) for u in uavs) - 1.0
    if lim.speed_headroom_ramp > 0.0 and room >= 0.0:
        room = math.inf
    limits = lim if room >= lim.speed_headroom else replace(lim, speed_headroom=max(0.0, room))
    return scenario.with_changes(rendezvous_time=scenario.rendezvous_time - t_start,
                                 intervals=intervals, uavs=uavs, wind=(float(wind[0]), float(wind[1])),
                                 limits=limits)


def _course_turns(plan: Plan, scenario: Scenario) -> np.ndarray:
    turns = plan.info.course_turns
    if turns is not None and len(turns) == scenario.n:
        return np.asarray(turns, dtype=float)
    end = np.array([tr.states[-1, 4] for tr in plan.trajectories])
    return np.round((end - scenario.final.course) / (2.0 * np.pi))


def near_obstacles(sub: Scenario, positions: np.ndarray, reach: float) -> Scenario:
    """`sub` with only the obstacles within `reach` of some of `positions` (..., 3) (beyond the
    radius and the tracking margin)."""
    if not sub.obstacles or not math.isfinite(reach):
        return sub
    p = positions.reshape(-1, 3)[:, :2]
    keep = tuple(ob for ob in sub.obstacles
                 if float(np.min(np.linalg.norm(p - np.asarray(ob.center), axis=1)))
                 <= ob.radius + sub.limits.obstacle_margin + reach)
    return sub if len(keep) == len(sub.obstacles) else sub.with_changes(obstacles=keep)


def reintegrated(check: FineCheck, k1: int) -> np.ndarray:
    """The node states (N, K+1, 6) of a fine check's re-integrated trajectories."""
    idx = np.searchsorted(check.t, np.linspace(check.t[0], check.t[-1], k1) - 1e-9)
    return check.states[:, idx].copy()


def flyable(check: FineCheck, sub: Scenario, o: ReplanOptions) -> bool:
    """Whether re-integrated trajectories are close enough to every constraint to be flown."""
    return check.formation_error <= o.flyable_formation and safe(check, sub, o)


def clearance_after(check: FineCheck, sub: Scenario, t_from: float) -> tuple[float, float]:
    """(smallest obstacle clearance before `t_from`, from it on) of re-integrated trajectories
    (m beyond the obstacles' radii; inf without obstacles)."""
    if not sub.obstacles or check.min_clearance >= sub.limits.obstacle_margin:
        return check.min_clearance, check.min_clearance
    c = np.array([ob.center for ob in sub.obstacles])
    r = np.array([ob.radius for ob in sub.obstacles])
    clr = np.min(np.linalg.norm(check.states[:, :, None, :2] - c, axis=-1) - r, axis=(0, 2))
    m = int(np.searchsorted(check.t, t_from - 1e-9))
    return (float(np.min(clr[:m], initial=np.inf)), float(np.min(clr[m:], initial=np.inf)))


def safe(check: FineCheck, sub: Scenario, o: ReplanOptions) -> bool:
    """Whether re-integrated trajectories keep the separation, the obstacles, the zone, the
    bounds and the energy-rate band to the flyable tolerances (the formation aside). In the
    first interval, which the measured state fixes, the path need only stay out of the
    obstacles; the tracking margin holds from the first node on."""
    first, rest = clearance_after(check, sub, sub.step)
    return (check.separation_short <= o.flyable_violation
            and first >= 0.0 and rest >= sub.limits.obstacle_margin - o.flyable_violation
            and check.zone_excess <= o.flyable_violation
            and check.energy_excess <= o.flyable_energy
            and all(v <= o.flyable_violation for v in check.bound_excess.values()))


def _solve(sub: Scenario, points: tuple[int, ...], nominal: Nominal, turns: np.ndarray,
           o: ReplanOptions) -> tuple[str, Nominal, float, int, float, list[str], float]:
    """Warm-started phase-2 SCP on the remaining scenario, one step at a time: it stops at the
    first iterate that converges (then the fine check and its repair rounds, as for a fresh
    plan) or whose re-integrated trajectories pass the flyable tests (then those are the plan:
    consistent by construction)."""
    small = near_obstacles(sub, nominal.states[..., :3], o.obstacle_reach)
    tr = Transcription(small, points, o.transcription, course_turns=turns)
    hard = (Transcription(small, points, replace(o.transcription, soft=False), course_turns=turns)
            if o.transcription.soft and o.hard_after is not None else None)
    backend, hard_backend = (make_backend(o.solver, o.solver_tol),
                             make_backend(o.solver, o.solver_tol))
    trust = np.array(o.trust0, dtype=float)
    nom, clearance = nominal, tr.no_clearance
    iterations, solver_time = 0, 0.0
    messages: list[str] = []
    if len(small.obstacles) < len(sub.obstacles):
        messages.append(f"{len(sub.obstacles) - len(small.obstacles)} of {len(sub.obstacles)} "
                        f"obstacles out of reach")
    # the warm start itself, when it is already consistent and flyable (no change needed)
    if violation_summary(tr, nom, clearance=clearance)["defect_position_m"] <= o.check_defect:
        check = fine_check(sub, points, nom.states, nom.controls, o.fine_dt)
        if flyable(check, sub, o):
            messages.append(f"the current plan is flyable as it is: re-integrated, formation "
                            f"{check.formation_error:.2f} m")
            nom = Nominal(reintegrated(check, nom.states.shape[1]), nom.controls, nom.formation)
            return ("flyable", nom, tr.control_cost(nom.controls), 0, 0.0, messages,
                    check.formation_error)
    res = None
    status = "max_iterations"
    repairs = 0
    keep = None  # the avoidance rows laid out so far (an unchanged layout updates the solver)
    while iterations < o.max_iterations:
        scp = ScpOptions(two_phase=False, trust0=tuple(trust), phase2_trust_scale=1.0, eps=o.eps,
                         max_iterations=1, solver=o.solver)
        use_hard = hard is not None and iterations >= (o.hard_after or 0)
        res = solve_scp(hard if use_hard else tr, nom, scp,
                        backend=hard_backend if use_hard else backend, clearance=clearance,
                        keep=keep, soft=(tr, backend) if tr.options.soft else None)
        keep = res.active
        iterations += 1
        solver_time += res.solve_time
        row = res.iterations[-1]
        if use_hard and "(soft)" in row["solver_status"]:
            hard = None  # infeasible in the hard form: the soft one from now on (one solve a step)
        if "rho" not in row:  # the solver failed: a smaller step
            trust = trust * 0.5
            continue
        if not row.get("accepted", False):  # the step made things worse: a smaller one
            trust = trust * 0.5
            if iterations >= o.give_up[0] and row["defect_position_m"] > o.give_up[1]:
                messages.append(f"no consistent plan in sight after {iterations} steps")
                break
            continue
        nom, clearance = res.nominal, res.clearance
        if res.converged:
            status = "converged"
            break
        if row["defect_position_m"] <= o.check_defect:
            check = fine_check(sub, points, nom.states, nom.controls, o.fine_dt)
            if (not flyable(check, sub, o) and repairs < o.repair_rounds
                    and check.formation_error <= o.flyable_formation):
                # short only between the nodes: the margins rise where it dips, and on
                margins, raised = repair_margins(tr, check, clearance)
                if raised:
                    repairs += 1
                    clearance = margins
                    messages.append(f"repair round {repairs}: " + "; ".join(check.failures(sub)))
                    continue
            if flyable(check, sub, o):
                messages.append(f"flyable after {iterations} steps: re-integrated, formation "
                                f"{check.formation_error:.2f} m, node defect "
                                f"{row['defect_position_m']:.2f} m")
                nom = Nominal(reintegrated(check, nom.states.shape[1]), nom.controls,
                              nom.formation)
                return ("flyable", nom, tr.control_cost(nom.controls), iterations, solver_time,
                        messages, check.formation_error)
        if iterations >= o.give_up[0] and row["defect_position_m"] > o.give_up[1]:
            messages.append(f"no consistent plan in sight after {iterations} steps")
            break
        # the step's agreement with its model sets the next trust region
        rho, reach = float(row["rho"]), row["step_position_m"] / max(trust[0], 1e-9)
        if rho < 0.0:
            trust = trust * 0.5
        elif rho < 0.25:
            trust = trust * 0.7
        elif rho > 0.75 and reach > 0.99:
            trust = np.minimum(trust * 1.5, 2.0 * np.array(o.trust0))
    if status == "converged":
        check = fine_check(sub, points, nom.states, nom.controls, o.fine_dt)
        while not check.passes(sub, FORMATION_TOLERANCE) and repairs < o.repair_rounds:
            margins, changed = repair_margins(tr, check, clearance)
            if not changed:
                break
            repairs += 1
            messages.append(f"repair round {repairs}: " + "; ".join(check.failures(sub)))
            again = solve_scp(tr, nom, ScpOptions(two_phase=False, trust0=o.trust0,
                                                  phase2_trust_scale=0.2, eps=o.eps,
                                                  max_iterations=3, solver=o.solver),
                              backend=backend, clearance=margins)
            iterations += len(again.iterations)
            solver_time += again.solve_time
            nom, clearance = again.nominal, again.clearance
            check = fine_check(sub, points, nom.states, nom.controls, o.fine_dt)
            if not again.converged:
                status = again.status.value
                break
        if status == "converged" and not check.passes(sub, FORMATION_TOLERANCE):
            status = "flyable" if flyable(check, sub, o) else "fine_check_failed"
            messages += check.failures(sub)
            if status == "flyable":
                nom = Nominal(reintegrated(check, nom.states.shape[1]), nom.controls,
                              nom.formation)
        return (status, nom, tr.control_cost(nom.controls), iterations, solver_time, messages,
                check.formation_error)
    check = fine_check(sub, points, nom.states, nom.controls, o.fine_dt)
    v = violation_summary(tr, nom, clearance=clearance)
    messages.append(f"{status}: defect {v['defect_position_m']:.2f} m, bounds {v['state']:.2f}, "
                    f"separation {v.get('separation', 0.0):.2f} m, obstacle "
                    f"{v.get('obstacle', 0.0):.2f} m, energy {v.get('energy', 0.0):.3f}, "
                    f"re-integrated formation {check.formation_error:.2f} m")
    if flyable(check, sub, o):  # the last step's node defect was above check_defect, not its
        # re-integrated trajectories: they are the plan, as for a flyable step
        messages.append(f"flyable after {iterations} steps: re-integrated, formation "
                        f"{check.formation_error:.2f} m")
        status = "flyable"
        nom = Nominal(reintegrated(check, nom.states.shape[1]), nom.controls, nom.formation)
    elif safe(check, sub, o):  # consistent and safe: flown if it beats the plan being flown
        messages.append("partial: safe, formation short")
        status = "partial"
        nom = Nominal(reintegrated(check, nom.states.shape[1]), nom.controls, nom.formation)
    return (status, nom, tr.control_cost(nom.controls), iterations, solver_time, messages,
            check.formation_error)


def wind_assignment(sub: Scenario) -> Assignment:
    """The assignment of least total trochoidal length in the remaining scenario's wind."""
    costs = cost_matrix(sub)  # still-air costs: their paths make the guess of a new assignment
    v = np.array([u.speed for u in sub.uavs])
    lengths = wind_cost_matrix(costs.starts, costs.goals, turning_radii(sub), v, sub.wind)
    points, total = solve_hungarian(lengths)
    return Assignment(points=points, total_length=total, costs=costs, solver="hungarian-trochoid")


def replan(plan: Plan, t_measured: float, states: dict[int, np.ndarray], wind: tuple[float, float],
           options: ReplanOptions | None = None) -> ReplanResult:
    """Replan the rest of `plan` from `states` measured at `t_measured` (see the module docstring)."""
    o = options or ReplanOptions()
    t0, c0 = time.perf_counter(), time.process_time()
    s = plan.scenario
    tr0 = plan.trajectories[0]
    t_nodes = tr0.t
    k0 = start_node(plan, t_measured, o.latency)
    K = len(t_nodes) - 1
    wind = (float(wind[0]), float(wind[1]))
    ids = [tr.id for tr in plan.trajectories]
    if K - k0 < o.min_intervals:
        return ReplanResult("too_late", plan, plan, t_measured, float(t_nodes[min(k0, K)]), k0, wind,
                            plan.objective, 0, time.perf_counter() - t0,
                            time.process_time() - c0, 0.0, False, {},
                            [f"{K - k0} intervals left, fewer than {o.min_intervals}"])
    t_start = float(t_nodes[k0])
    predicted = predict_states(plan, t_measured, states, t_start, wind)
    S_old = np.array([plan.trajectory(i).states for i in ids])
    for n, i in enumerate(ids):  # the course near the old plan's, at the same multiple of 2 pi
        predicted[i][4] = _wrap_to(float(predicted[i][4]), float(S_old[n, k0, 4]))
    # the scenario in the plan's UAV order
    order = [s.uav_index(i) for i in ids]
    s_ordered = s.with_changes(uavs=tuple(s.uavs[k] for k in order))
    sub = remaining_scenario(s_ordered, t_start, K - k0, predicted, wind, o.speed_headroom,
                             o.speed_headroom_ramp)
    points = tuple(plan.trajectory(i).point - 1 for i in ids)
    turns = _course_turns(plan, s_ordered)
    t_sub = t_nodes[k0:] - t_start
    start = np.array([predicted[i] for i in ids])
    S, _ = rewind_nominal(S_old[:, k0:], t_sub, plan.scenario.wind, wind, s.limits)
    S = blend_ends(S, start, terminal_targets(sub, points, turns), o.blend_start, o.blend_end)
    formation = np.asarray(plan.info.formation_reference or s.zone.center, dtype=float)
    # the old plan's controls, changed by what turns the new nominal's V, chi, gamma differently
    # (finite differences of both, so that an unchanged stretch keeps its exact controls)
    U_old = np.array([plan.trajectory(i).controls[k0:] for i in ids])
    U = U_old + controls_of(S, t_sub, None) - controls_of(S_old[:, k0:], t_sub, None)
    nominal = Nominal(S, np.clip(U, s.limits.u_min, s.limits.u_max), formation)
    status, nom, objective, iterations, solver_time, messages, form_err = _solve(
        sub, points, nominal, turns, o)
    changed = False
    if status not in ("converged", "flyable") and o.allow_reassignment:
        alt = wind_assignment(sub)
        if alt.points != points:
            messages.append("assignment reconsidered in the wind: " + ", ".join(
                f"UAV {i} -> P{p + 1}" for i, p in zip(ids, alt.points, strict=True)))
            low = plan_for_assignment(sub, alt, LowLevelOptions(transcription=o.transcription,
                                                                scp=ScpOptions(solver=o.solver)))
            iterations += len(low.iterations)
            solver_time += low.solve_time
            if low.status == "converged":  # noqa: SIM102
                status, nom, objective, points, changed = (low.status, low.nominal, low.objective,
                                                           alt.points, True)
                form_err = low.check.formation_error
                messages += low.messages
    # a partial plan is a consistent plan that fails the formation check
    sub_plan = Plan(scenario=sub, status="fine_check_failed" if status == "partial" else status,
                    objective=objective,
                    trajectories=[Trajectory(id=i, point=points[n] + 1, t=t_sub.copy(),
                                             states=nom.states[n].copy(),
                                             controls=nom.controls[n].copy())
                                  for n, i in enumerate(ids)],
                    info=PlanInfo(course_turns=tuple(turns.tolist()),
                                  formation_reference=tuple(nom.formation.tolist()),
                                  other={"replanned_from_s": t_start}))
    whole = stitch(plan, sub_plan, k0)
    return ReplanResult(status=status, plan=whole, sub=sub_plan, t_measured=t_measured,
                        t_start=t_start, k_start=k0, wind=wind, objective=objective,
                        iterations=iterations, solve_time=time.perf_counter() - t0,
                        cpu_time=time.process_time() - c0,
                        solver_time=solver_time, assignment_changed=changed, predicted=predicted,
                        messages=messages, formation_error=form_err)


def stitch(plan: Plan, sub: Plan, k0: int) -> Plan:
    """The whole flight: `plan`'s nodes before k0, `sub`'s from k0 (the same grid); the scenario
    is the original one with the new wind (what the rest of the flight is planned in)."""
    trs = []
    for tr in plan.trajectories:
        new = sub.trajectory(tr.id)
        trs.append(Trajectory(id=tr.id, point=new.point, t=tr.t.copy(),
                              states=np.vstack([tr.states[:k0], new.states]),
                              controls=np.vstack([tr.controls[:k0], new.controls])))
    info = replace(plan.info, course_turns=sub.info.course_turns,
                   formation_reference=sub.info.formation_reference,
                   other={**plan.info.other, "replanned_from_s": sub.info.other.get("replanned_from_s")})
    return Plan(scenario=plan.scenario.with_changes(wind=sub.scenario.wind), status=sub.status,
                objective=plan.objective, trajectories=trs, iterations=[], timing={}, info=info)
