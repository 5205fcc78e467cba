"""Sequential convex programming (the paper's Algorithm 1) over a `Transcription`: the loop.

Phase 1 solves the subproblem without the avoidance half-spaces, phase 2 with them (its first
nominal is phase 1's result, and the trust region restarts, at L0 in the paper). The trust-region
rule is a strategy from `rendezvous.planner.kernel.trust` ("paper" by default, or "ratio"; the
ratio rule creeps further along the flat valleys of the L2 objective, sometimes to a lower
objective, at two to three times the iterations).
Convergence is the paper's (34), |s - s_bar| < eps componentwise, together with every constraint
of the phase satisfied on the nonlinear problem; in phase 2 also a settled objective with (34) in
position and altitude when the caller's test (the low level's fine-grid check) accepts the
candidate. Otherwise the status says why it stopped (`rendezvous.planner.status.ScpStatus`).
Defaults measured on the paper's cases and the generated suite (docs/planner.md): shrink 0.6
instead of 0.5, phase 1 capped at 5 iterations, phase 2 restarting at L0 / 4, the early
subproblems solved coarsely, the soft form directly after an infeasible hard step (and, in the
transcription, a proximal term once the trust region is small: `TranscriptionOptions.prox_weight`).
The iteration state lives in one `ScpState` (the margins included); every iteration adds a row
to the table. The result carries the margins the loop ended with, for the repair rounds.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from rendezvous.planner.kernel.active_set import ActiveSet
from rendezvous.planner.kernel.clearance import Clearance
from rendezvous.planner.kernel.evaluation import summarize
from rendezvous.planner.kernel.trust import TRUST_RULES, StepMeasure, make_trust_rule
from rendezvous.planner.solvers import Backend, make_backend
from rendezvous.planner.status import ScpStatus
from rendezvous.planner.transcription import ALL_AVOIDANCE, Avoid, Nominal, Transcription

__all__ = ["PAPER_TRUST0", "TABLE_HEADER", "TRUST_RULES", "ScpOptions", "ScpResult", "ScpState",
           "ScpStatus", "format_row", "phase_avoidance", "satisfied", "solve_scp", "summarize",
           "violation_summary"]

# Empty avoidance rows kept for an unchanged sparsity: at most this factor over the active ones
# (plus the slack)
KEEP_ROWS_FACTOR = 1.25
KEEP_ROWS_SLACK = 16

# The paper's initial trust region L0 = (2000 m, 2000 m, 200 m, 20 m/s, 2 pi, pi).
PAPER_TRUST0 = (2000.0, 2000.0, 200.0, 20.0, 2 * np.pi, np.pi)


@dataclass(frozen=True)
class ScpOptions:
    trust_rule: str = "paper"  # a name in TRUST_RULES
    trust0: tuple[float, ...] = PAPER_TRUST0
    eps: tuple[float, ...] = (2.0, 2.0, 1.0, 0.2, 5e-3, 5e-3)  # (34), per state component
    phase1_eps_factor: float = 20.0  # phase 1 only shapes the nominal for phase 2
    defect_tol: float = 5e-5  # max |defect| / STATE_SCALE (5 cm of position)
    violation_tol: float = 0.05  # m (obstacles, separation), and m/s, rad for bounds
    energy_tol: float = 1e-3  # m/s^2
    max_iterations: int = 60
    phase1_max_iterations: int = 5  # phase 1 only shapes the nominal for phase 2
    phase1_defect_tol: float = 1e-3  # phase 1 ends when roughly consistent
    two_phase: bool = True
    phase1_obstacles: bool = False  # True: obstacles already in phase 1, only separation waits
    phase2_trust_scale: float = 0.25  # phase 2 restarts at L0 times this (the paper: 1)
    shrink: float = 0.6  # trust-region factor of the "paper" rule (the paper: 0.5)
    solver: str = "clarabel"
    # the convex solver's tolerance in phase 1 and while the position trust radius is above
    # coarse_above x L0 (None: the backend's own throughout); the later steps, which decide
    # convergence, get the backend's own accuracy (docs/planner.md: why not coarser). 0.05 x the
    # paper's L0 is 100 m: where the transcription's proximal term starts
    # (TranscriptionOptions.prox_below, in metres), after which a step may already converge
    coarse_tol: float | None = 1e-4
    coarse_above: float = 0.05
    # steps that go to the soft form directly after a hard subproblem failed and the soft step
    # in its place still needed slack (0: the hard form first at every step)
    soft_first: int = 1
    # after this many soft steps in a row with a defect still above 10 x defect_tol, the trust
    # region counts as collapsed below soft_collapse x L0 (the paper rule only shrinks it from
    # there: the defect is not going to close)
    soft_collapse_streak: int = 3
    soft_collapse: float = 1e-3
    # phase 2 also ends when every constraint holds, the step is within eps in position and
    # altitude, the objective changed by at most settled_tol (relative) and the caller's
    # `settled` test accepts the candidate (None: only (34))
    settled_tol: float | None = 1e-4


@dataclass
class ScpState:
    """Everything the iteration carries from one step to the next."""

    nominal: Nominal
    trust: np.ndarray
    phase: int
    clearance: Clearance  # the margins the next step is judged against
    iteration: int = 0
    phase_iteration: int = 0
    failures: int = 0
    soft_streak: int = 0  # consecutive iterations that needed the soft (penalized) form
    soft_first: int = 0  # steps to go to the soft form directly (a hard subproblem failed, and
    # the soft step after it still needed slack)
    solve_time: float = 0.0
    history: list[dict[str, Any]] = field(default_factory=list)
    active: ActiveSet | None = None  # every avoidance row used in this phase (the layout kept)


@dataclass(frozen=True)
class ScpResult:
    status: ScpStatus
    nominal: Nominal
    objective: float
    iterations: list[dict[str, Any]]
    solve_time: float  # s spent in the convex solver
    total_time: float  # s for the whole SCP
    violations: dict[str, float]  # the largest violation of each kind at the result
    clearance: Clearance  # the margins at the end (chord margins as last refreshed)
    active: ActiveSet | None = None  # the avoidance rows laid out at the end (for `keep`)

    @property
    def converged(self) -> bool:
        return self.status is ScpStatus.CONVERGED


def violation_summary(tr: Transcription, nom: Nominal, avoid: Avoid = ALL_AVOIDANCE,
                      clearance: Clearance | None = None) -> dict[str, float]:
    """The largest violation of each kind at `nom` against the margins `clearance`."""
    return summarize(tr.violations(nom, avoid, clearance))


def satisfied(summary: dict[str, float], options: ScpOptions, defect_tol: float | None = None
              ) -> bool:
    """Every constraint of the nonlinear problem holds (to the tolerances) at the nodes."""
    if summary["defect"] > (options.defect_tol if defect_tol is None else defect_tol):
        return False
    if summary["state"] > options.violation_tol or summary["control"] > 1e-4:
        return False
    for key in ("obstacle", "separation"):
        if summary.get(key, 0.0) > options.violation_tol:
            return False
    return summary.get("energy", 0.0) <= options.energy_tol


def phase_avoidance(phase: int, options: ScpOptions) -> Avoid:
    if phase >= 2:
        return ALL_AVOIDANCE
    return Avoid(obstacles=options.phase1_obstacles, separation=False)


def solve_scp(tr: Transcription, initial: Nominal, options: ScpOptions | None = None,
              backend: Backend | None = None, log: Callable[[dict[str, Any]], None] | None = None,
              clearance: Clearance | None = None, keep: ActiveSet | None = None,
              soft: tuple[Transcription, Backend] | None = None,
              settled: Callable[[Nominal], bool] | None = None) -> ScpResult:
    """Run Algorithm 1 from `initial` with the margins `clearance` (none by default) and return
    the last accepted trajectory with a status and the margins it ended with.

    A caller that runs the loop a step at a time passes on what one call ended with: `keep`
    (`ScpResult.active`, the avoidance rows laid out, so that an unchanged layout updates the
    solver in place) and `soft` (the soft form and its backend, used when the hard subproblem
    is infeasible; made on first need otherwise).

    `settled`: the caller's test of a phase-2 candidate that holds every constraint at the nodes,
    moved within eps in position and altitude and left the objective within
    `ScpOptions.settled_tol`, but still steps further in speed or the angles (at the trust
    region's edge, on the flat valleys of the objective); when it accepts, the loop stops there
    as converged (the low level passes the fine-grid check).

    The backend's tolerance is its accuracy for the steps that decide convergence; the early
    steps are solved to `ScpOptions.coarse_tol` and the backend is left as it came."""
    o = options or ScpOptions()
    backend = backend or make_backend(o.solver)
    fine_tol = backend.tol
    soft_backend = None if soft is None else soft[1]
    soft_tol = None if soft_backend is None else soft_backend.tol
    try:
        return _loop(tr, initial, o, backend, log, clearance, keep, soft, settled)
    finally:
        if fine_tol is not None:
            backend.set_tolerance(fine_tol)
        if soft_backend is not None and soft_tol is not None:
            soft_backend.set_tolerance(soft_tol)


def _loop(tr: Transcription, initial: Nominal, o: ScpOptions, backend: Backend,
          log: Callable[[dict[str, Any]], None] | None, clearance: Clearance | None,
          keep: ActiveSet | None, soft: tuple[Transcription, Backend] | None,
          settled: Callable[[Nominal], bool] | None) -> ScpResult:
    rule = make_trust_rule(o.trust_rule, o.shrink)
    soft_tr: Transcription | None = None if soft is None else soft[0]
    soft_backend: Backend | None = None if soft is None else soft[1]
    t_start = time.perf_counter()
    fine_tol = backend.tol
    trust0 = np.array(o.trust0, dtype=float)
    eps = np.array(o.eps, dtype=float)
    st = ScpState(nominal=initial.copy(), trust=trust0.copy(), phase=1 if o.two_phase else 2,
                  clearance=tr.no_clearance if clearance is None else clearance,
                  active=None if o.two_phase else keep)
    if not o.two_phase:
        st.trust = trust0 * o.phase2_trust_scale
    status = ScpStatus.MAX_ITERATIONS

    def next_phase() -> None:
        st.phase, st.phase_iteration, st.active = 2, 0, None
        st.soft_first = 0
        st.trust = trust0 * o.phase2_trust_scale

    while st.iteration < o.max_iterations:
        st.iteration += 1
        st.phase_iteration += 1
        phase = st.phase
        avoid = phase_avoidance(phase, o)
        form = tr
        st.clearance = clr = tr.refresh_margins(st.clearance, st.nominal, st.trust)
        v_nom = tr.violations(st.nominal, avoid, clr)
        j_old = tr.merit(st.nominal, avoid, clr, v_nom)
        # the hard form first, unless the nominal breaks an avoidance constraint by more than
        # the trust region can mend, or the last hard subproblem was infeasible and the soft step
        # after it still needed slack (then the hard subproblem would be infeasible)
        s_nom = summarize(v_nom)
        worst = max(s_nom.get("obstacle", 0.0), 0.5 * s_nom.get("separation", 0.0))
        if not tr.options.soft and (
                st.soft_first > 0
                or worst > 0.5 * float(np.hypot(st.trust[0], st.trust[1]))):
            soft_tr = soft_tr or tr.soft_twin()
            form = soft_tr
        res = prog = None
        active = None
        if avoid.obstacles or avoid.separation:
            active = tr.active_avoidance(st.nominal, st.trust, clr)
            st.active = _kept_rows(active, st.active)
        # a coarse solve while the step is far from the end
        tol = fine_tol
        if (fine_tol is not None and o.coarse_tol is not None
                and (phase == 1 or st.trust[0] > o.coarse_above * trust0[0])):
            tol = max(fine_tol, o.coarse_tol)
        hard_failed = False
        if form is tr:
            if tol is not None:
                backend.set_tolerance(tol)
            prog = tr.program(st.nominal, st.trust, avoid, clr, active, keep=st.active)
            res = backend.solve(prog)
            st.solve_time += res.solve_time
            hard_failed = not res.ok
        if res is None or (not res.ok and not tr.options.soft):
            soft_tr = soft_tr or tr.soft_twin()
            soft_backend = soft_backend or make_backend(o.solver, fine_tol)
            if tol is not None:
                soft_backend.set_tolerance(tol)
            form = soft_tr
            prog = soft_tr.program(st.nominal, st.trust, avoid, clr, active, keep=st.active)
            res = soft_backend.solve(prog)
            st.solve_time += res.solve_time
        assert prog is not None
        row: dict[str, Any] = {"phase": phase, "iteration": st.iteration,
                               "trust": float(st.trust[0]), "solve_time": res.solve_time,
                               "solver_status": res.status + (" (soft)" if form is not tr else ""),
                               "solver_iterations": res.iterations,
                               "active_rows": list(prog.active_rows)}
        if not res.ok:
            st.failures += 1
            st.trust = st.trust * 0.5
            row.update(cost=tr.control_cost(st.nominal.controls), accepted=False)
            _record(st, row, log)
            if st.failures >= 4:
                status = ScpStatus.SOLVER_FAILED
                break
            continue
        st.failures = 0
        st.soft_streak = st.soft_streak + 1 if form is not tr else 0
        assert res.z is not None
        cand = form.unpack(res.z)
        slack = form.slack_penalty(res.z)
        j_lin = form.linear_merit(res.z)
        if form is not tr:
            # the hard form is back in reach once a soft step needs no slack
            needed = slack >= 1e-6 * max(1.0, abs(j_lin))
            st.soft_first = ((o.soft_first if hard_failed else max(0, st.soft_first - 1)) if needed
                             else 0)
        step = np.max(np.abs(cand.states - st.nominal.states).reshape(-1, 6), axis=0)
        v_cand = tr.violations(cand, avoid, clr)
        j_new = tr.merit(cand, avoid, clr, v_cand)
        predicted = j_old - j_lin
        rho = (j_old - j_new) / predicted if abs(predicted) > 1e-12 else 1.0
        summary = summarize(v_cand)
        reach = float(np.max(step / st.trust))  # 1.0: the step reached the trust region's edge
        decision = rule.update(StepMeasure(trust=st.trust, trust0=trust0, merit_old=j_old,
                                           merit_model=j_lin, rho=rho,
                                           slack=slack, reach=reach,
                                           soft_streak=st.soft_streak))
        st.trust, accept = decision.trust, decision.accept
        if phase == 1:
            small_step = bool(np.all(step < eps * o.phase1_eps_factor))
            done = accept and small_step and satisfied(summary, o, o.phase1_defect_tol)
        else:
            small_step = bool(np.all(step < eps))
            done = accept and small_step and satisfied(summary, o)
            if (not done and accept and settled is not None and o.settled_tol is not None
                    and bool(np.all(step[:3] < eps[:3])) and satisfied(summary, o)):
                cost_old = tr.control_cost(st.nominal.controls)
                if abs(tr.control_cost(cand.controls) - cost_old) <= o.settled_tol * cost_old:
                    done = row["settled"] = settled(cand)
        row.update(cost=tr.control_cost(cand.controls), merit=j_new, predicted=predicted,
                   rho=float(rho), defect=summary["defect"],
                   defect_position_m=summary["defect_position_m"],
                   violation=max(summary.get(k, 0.0) for k in
                                 ("state", "obstacle", "separation", "energy")),
                   step_position_m=float(max(step[0], step[1])), accepted=accept)
        _record(st, row, log)
        if accept:
            st.nominal = cand
        if done:
            if phase == 1:
                next_phase()
                continue
            status = ScpStatus.CONVERGED
            break
        if phase == 1 and st.phase_iteration >= o.phase1_max_iterations:
            next_phase()
        elif float(np.max(st.trust / trust0)) < (
                o.soft_collapse if (st.soft_streak >= o.soft_collapse_streak
                                    and summary["defect"] > 10.0 * o.defect_tol) else 1e-6):
            status = ScpStatus.TRUST_REGION_COLLAPSED
            break
    final = violation_summary(tr, st.nominal, ALL_AVOIDANCE, st.clearance)
    if status is ScpStatus.CONVERGED and not satisfied(final, o):
        status = ScpStatus.MAX_ITERATIONS
    return ScpResult(status=status, nominal=st.nominal, objective=tr.control_cost(st.nominal.controls),
                     iterations=st.history, solve_time=st.solve_time,
                     total_time=time.perf_counter() - t_start, violations=final,
                     clearance=st.clearance, active=st.active)


def _kept_rows(active: ActiveSet, kept: ActiveSet | None) -> ActiveSet:
    """The rows to lay out: the union with those kept so far while it stays close to the active
    set (the solver's workspace is then updated in place), else the active set alone (empty rows
    cost fill-in in every factorization: worth a new set-up once the set has shrunk)."""
    union = active.union(kept)
    if sum(union.counts) <= KEEP_ROWS_FACTOR * sum(active.counts) + KEEP_ROWS_SLACK:
        return union
    return active


def _record(st: ScpState, row: dict[str, Any], log: Callable[[dict[str, Any]], None] | None) -> None:
    st.history.append(row)
    if log is not None:
        log(row)


def format_row(row: dict[str, Any]) -> str:
    """One line of the per-iteration table."""
    def num(key: str, fmt: str) -> str:
        v = row.get(key)
        return format(v, fmt) if isinstance(v, (int, float)) else "-"
    return (f"{row['phase']:>2} {row['iteration']:>3} {num('cost', '10.3f')} {num('defect', '9.2e')} "
            f"{num('violation', '9.2e')} {num('trust', '8.1f')} {num('rho', '7.2f')} "
            f"{row['solve_time'] * 1e3:7.1f} {row['solver_status']:<17} "
            f"{'' if row.get('accepted', True) else 'rejected'}")


TABLE_HEADER = ("ph  it       cost    defect violation    trust     rho  ms     solver status")
