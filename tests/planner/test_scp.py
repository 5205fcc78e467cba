"""The SCP loop: statuses, no state kept between runs, the margins passed in and returned, and
the iteration table."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from rendezvous.planner.scp import PAPER_TRUST0, ScpOptions, ScpStatus, satisfied, solve_scp
from rendezvous.planner.solvers import ClarabelBackend

VOLATILE = ("solve_time",)


def rows(result):  # noqa: ANN001, ANN201
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in result.iterations]


def test_two_runs_from_the_same_start_are_the_same_run(case):
    s, tr, nom = case(n=3)
    a = solve_scp(tr, nom, ScpOptions())
    b = solve_scp(tr, nom, ScpOptions())
    assert a.status is ScpStatus.CONVERGED and a.converged
    assert a.objective == b.objective and rows(a) == rows(b)
    np.testing.assert_array_equal(a.nominal.states, b.nominal.states)
    np.testing.assert_array_equal(a.clearance.obstacle, b.clearance.obstacle)
    assert a.violations == b.violations


def test_margins_go_in_and_come_out_without_changing_the_ones_passed(case):
    s, tr, nom = case(n=3)
    start = tr.no_clearance
    raised = start.with_repair(start.obstacle_repair + 5.0, start.pair_repair, start.energy_repair)
    res = solve_scp(tr, nom, ScpOptions(), clearance=raised)
    assert np.all(raised.obstacle_chord == 0.0) and not raised.chord_set  # as passed
    assert res.clearance.chord_set
    np.testing.assert_array_equal(res.clearance.obstacle_repair, raised.obstacle_repair)
    assert res.converged  # 5 m more from every obstacle, at every node after the first
    d = np.linalg.norm(res.nominal.states[:, 1:, None, :2] - tr.obs_center, axis=-1)
    need = tr.obs_radius + 5.0 + res.clearance.obstacle_chord[:, 1:]
    assert np.all(d - need >= -ScpOptions().violation_tol)


def test_phase_one_has_no_avoidance_rows_and_phase_two_has_them(case):
    s, tr, nom = case(n=3)
    res = solve_scp(tr, nom, ScpOptions())
    phases = [r["phase"] for r in res.iterations]
    assert phases[0] == 1 and phases[-1] == 2 and phases == sorted(phases)
    assert all(r["active_rows"] == [0, 0] for r in res.iterations if r["phase"] == 1)
    assert any(sum(r["active_rows"]) > 0 for r in res.iterations if r["phase"] == 2)
    assert [r["iteration"] for r in res.iterations] == list(range(1, len(res.iterations) + 1))


def test_statuses_say_why_it_stopped(case):
    s, tr, nom = case(n=3)
    short = solve_scp(tr, nom, ScpOptions(max_iterations=2))
    assert short.status is ScpStatus.MAX_ITERATIONS and not short.converged
    assert len(short.iterations) == 2
    ratio = solve_scp(tr, nom, replace(ScpOptions(), trust_rule="ratio", max_iterations=8))
    assert isinstance(ratio.status, ScpStatus) and len(ratio.iterations) <= 8
    with pytest.raises(ValueError, match="trust_rule"):
        solve_scp(tr, nom, ScpOptions(trust_rule="dogleg"))


class RecordingBackend(ClarabelBackend):
    """Clarabel, recording the tolerance and the status of every solve."""

    def __init__(self, tol: float = 1e-5) -> None:
        super().__init__(tol=tol)
        self.calls: list[tuple[float, str]] = []

    def solve(self, program):  # noqa: ANN001, ANN201
        result = super().solve(program)
        self.calls.append((self.tol, result.status))
        return result


def test_early_steps_are_coarse_and_the_last_ones_at_the_backends_accuracy(case):
    s, tr, nom = case(n=3)
    backend = RecordingBackend(tol=1e-5)
    res = solve_scp(tr, nom, ScpOptions(), backend=backend)
    assert res.converged and len(backend.calls) == len(res.iterations)
    tols = [t for t, _ in backend.calls]
    phase1 = sum(r["phase"] == 1 for r in res.iterations)
    assert set(tols[:phase1]) == {ScpOptions().coarse_tol}
    # coarse while the position trust radius is above coarse_above x L0, then the backend's own
    coarse = [r["phase"] == 1 or r["trust"] > ScpOptions().coarse_above * PAPER_TRUST0[0]
              for r in res.iterations]
    assert tols == [1e-4 if c else 1e-5 for c in coarse] and not coarse[-1]
    assert backend.tol == 1e-5  # left as it came
    exact = RecordingBackend(tol=1e-5)
    solve_scp(tr, nom, replace(ScpOptions(), coarse_tol=None), backend=exact)
    assert {t for t, _ in exact.calls} == {1e-5}


def test_after_an_infeasible_hard_step_the_next_one_goes_to_the_soft_form(case):
    s, tr, nom = case(n=3)
    # a trust region far too small to close the guess's defects: every hard subproblem is
    # infeasible, every soft step needs slack
    small = replace(ScpOptions(), trust0=tuple(np.array(PAPER_TRUST0) * 1e-4), max_iterations=4)
    calls = {}
    for soft_first in (1, 0):
        backend = RecordingBackend()
        res = solve_scp(tr, nom, replace(small, soft_first=soft_first), backend=backend)
        assert all(r["solver_status"] == "solved (soft)" for r in res.iterations)
        assert {status for _, status in backend.calls} == {"infeasible"}
        calls[soft_first] = len(backend.calls)
    assert calls == {1: 2, 0: 4}  # the hard form every other step, or at every step


def test_a_soft_streak_that_cannot_close_its_defect_gives_up_early(case):
    s, tr, nom = case(n=3)
    tiny = replace(ScpOptions(), two_phase=False, phase2_trust_scale=1e-3, max_iterations=12)
    res = solve_scp(tr, nom, tiny)
    assert res.status is ScpStatus.TRUST_REGION_COLLAPSED
    assert len(res.iterations) == ScpOptions().soft_collapse_streak
    assert res.iterations[-1]["defect"] > 10 * ScpOptions().defect_tol
    patient = solve_scp(tr, nom, replace(tiny, soft_collapse=1e-6))
    assert len(patient.iterations) > len(res.iterations)


def test_a_settled_objective_ends_phase_two_only_when_the_callers_test_accepts(case):
    # without the proximal term, whose steps rarely leave the objective settled short of (34)
    s, tr, nom = case(n=3, prox_weight=0.0)
    plain = solve_scp(tr, nom, ScpOptions())
    asked = []

    def refuse(candidate):  # noqa: ANN001, ANN202
        asked.append(candidate)
        return False

    refused = solve_scp(tr, nom, ScpOptions(), settled=refuse)
    assert asked and refused.converged
    assert [{k: v for k, v in r.items() if k != "settled"} for r in rows(refused)] == rows(plain)
    early = solve_scp(tr, nom, ScpOptions(), settled=lambda candidate: True)
    assert early.converged and early.iterations[-1]["settled"] is True
    assert len(early.iterations) < len(plain.iterations)
    assert satisfied(early.violations, ScpOptions())
    last = early.iterations[-1]
    assert last["step_position_m"] < ScpOptions().eps[0]
    assert abs(last["cost"] - early.iterations[-2]["cost"]) <= 1e-4 * early.iterations[-2]["cost"]
    off = solve_scp(tr, nom, replace(ScpOptions(), settled_tol=None), settled=lambda c: True)
    assert rows(off) == rows(plain)


def test_the_proximal_term_ends_the_wander_in_fewer_steps_at_nearly_the_same_objective(case):
    s, tr, nom = case("paper-column-j3cub")
    _, plain, _ = case("paper-column-j3cub", prox_weight=0.0)
    a = solve_scp(tr, nom, ScpOptions())
    b = solve_scp(plain, nom, ScpOptions())
    assert a.converged and b.converged
    assert len(a.iterations) < len(b.iterations)
    assert a.objective == pytest.approx(b.objective, rel=5e-3)
    # the same steps while the position trust radius is at or above prox_below
    far = next(k for k, r in enumerate(b.iterations) if r["trust"] < tr.options.prox_below)
    assert far >= 5 and rows(a)[:far] == rows(b)[:far]
