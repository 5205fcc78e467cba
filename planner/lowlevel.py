"""The low level for one assignment: initial guess -> SCP -> fine-grid check -> repair rounds.

`plan_for_assignment` returns the trajectories of every UAV with an honest status: "converged"
only when the SCP converged and the re-integrated plan holds every constraint between the nodes
too (the formation within 3 m, separation and obstacles everywhere). When the fine grid finds a
dip between two nodes, the margins at those nodes are raised (an airspeed out of its band between
nodes brings in the speed bounds at the intervals' midpoints) and phase 2 continues from the
current plan with a small trust region; the margins pass from each round to the next explicitly.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from rendezvous.planner.assignment import Assignment
from rendezvous.planner.fine_check import BOUND_TOLERANCE, FineCheck, fine_check, repair_margins
from rendezvous.planner.guess import initial_guess
from rendezvous.planner.scenario import Scenario
from rendezvous.planner.scp import ScpOptions, ScpResult, solve_scp
from rendezvous.planner.solvers import make_backend
from rendezvous.planner.status import PlanStatus
from rendezvous.planner.transcription import Clearance, Nominal, Transcription, TranscriptionOptions

FORMATION_TOLERANCE = 3.0  # m, the re-integrated formation error a delivered plan may have


@dataclass(frozen=True)
class LowLevelOptions:
    transcription: TranscriptionOptions = field(default_factory=TranscriptionOptions)
    scp: ScpOptions = field(default_factory=ScpOptions)
    guess: str = "timed"  # time-consistent Dubins guesses (rendezvous.planner.guess)
    repair_rounds: int = 4
    repair_trust_scale: float = 0.02  # trust region of a repair round, times L0
    fine_dt: float = 0.05


@dataclass(frozen=True)
class LowLevelResult:
    status: PlanStatus
    assignment: Assignment
    nominal: Nominal
    objective: float
    iterations: list[dict[str, Any]]
    check: FineCheck
    scp: ScpResult
    transcription: Transcription
    clearance: Clearance  # the margins the result was judged against (chord margins and repairs)
    repairs: int = 0
    messages: list[str] = field(default_factory=list)
    solve_time: float = 0.0


def course_turns(guess_states: np.ndarray, final_course: float) -> np.ndarray:
    """The multiple of 2 pi each UAV's terminal course is held at: where its guess ends."""
    return np.round((guess_states[:, -1, 4] - final_course) / (2.0 * np.pi))


def plan_for_assignment(scenario: Scenario, assignment: Assignment,
                        options: LowLevelOptions | None = None,
                        log: Callable[[dict[str, Any]], None] | None = None) -> LowLevelResult:
    o = options or LowLevelOptions()
    guess = initial_guess(scenario, assignment, o.guess)
    S = np.array([g.states for g in guess])
    U = np.array([g.controls for g in guess])
    turns = course_turns(S, scenario.final.course)
    tr = Transcription(scenario, assignment.points, o.transcription, course_turns=turns)
    nominal = Nominal(S, U, np.array(scenario.zone.center, dtype=float))
    backend = make_backend(o.scp.solver)
    last: list[tuple[Nominal, FineCheck]] = []  # the last candidate checked, and its check

    def passes(nom: Nominal) -> bool:
        """The fine-grid check of a candidate the SCP would stop at before (34)."""
        check = fine_check(scenario, assignment.points, nom.states, nom.controls, o.fine_dt)
        last[:] = [(nom, check)]
        return check.passes(scenario, FORMATION_TOLERANCE)

    def check_of(res: ScpResult) -> FineCheck:
        if last and last[0][0] is res.nominal:
            return last[0][1]
        return fine_check(scenario, assignment.points, res.nominal.states, res.nominal.controls,
                          o.fine_dt)

    result = solve_scp(tr, nominal, o.scp, backend=backend, log=log, clearance=tr.no_clearance,
                       settled=passes)
    iterations = list(result.iterations)
    solve_time = result.solve_time
    check = check_of(result)
    repairs = 0
    messages: list[str] = []
    while (result.converged and not check.passes(scenario, FORMATION_TOLERANCE)
           and repairs < o.repair_rounds):
        margins, changed = repair_margins(tr, check, result.clearance)
        if (check.bound_excess.get("speed", 0.0) > BOUND_TOLERANCE["speed"]
                and not tr.options.midpoint_speed):
            # the airspeed dips out of its band between nodes: bound it at the midpoints too
            tr = Transcription(scenario, assignment.points,
                               replace(tr.options, midpoint_speed=True), course_turns=turns)
            changed = True
        if not changed:
            break
        repairs += 1
        messages.append(f"repair round {repairs}: " + "; ".join(check.failures(scenario)))
        scp2 = replace(o.scp, two_phase=False, phase2_trust_scale=o.repair_trust_scale,
                       max_iterations=max(10, o.scp.max_iterations // 3))
        again = solve_scp(tr, result.nominal, scp2, backend=backend, log=log, clearance=margins,
                          settled=passes)
        for row in again.iterations:
            row = dict(row, iteration=len(iterations) + 1, repair=repairs)
            iterations.append(row)
        solve_time += again.solve_time
        result = again
        check = check_of(result)
    status = PlanStatus.of(result.status)
    if status is PlanStatus.CONVERGED and not check.passes(scenario, FORMATION_TOLERANCE):
        status = PlanStatus.FINE_CHECK_FAILED
        messages += check.failures(scenario)
    return LowLevelResult(status=status, assignment=assignment, nominal=result.nominal,
                          objective=result.objective, iterations=iterations, check=check,
                          scp=result, transcription=tr, clearance=result.clearance,
                          repairs=repairs, messages=messages, solve_time=solve_time)
