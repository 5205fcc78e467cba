"""The SCP loop: statuses, no state kept between runs, the margins passed in and returned, and
the iteration table."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from rendezvous.planner.scp import ScpOptions, ScpStatus, solve_scp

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
