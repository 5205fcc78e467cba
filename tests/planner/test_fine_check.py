"""The fine check between the nodes and its repair: margins raised where the grid dips, returned
as new margins, the ones passed left as they were."""

from __future__ import annotations

import numpy as np
import pytest
from rendezvous.planner.fine_check import fine_check, repair_margins
from rendezvous.planner.plan_info import FineCheckSummary
from rendezvous.planner.scp import ScpOptions, solve_scp


def test_the_guess_dips_into_obstacles_and_the_repair_raises_only_those_nodes(case):
    s, tr, nom = case()
    check = fine_check(s, tr.points, nom.states, nom.controls)
    assert check.min_clearance < 0  # the Dubins guess of paper-v flies through obstacles
    start = tr.no_clearance
    raised, changed = repair_margins(tr, check, start)
    assert changed and raised is not start
    assert np.all(start.obstacle_repair == 0.0) and np.all(start.pair_repair == 0.0)
    assert np.all(raised.obstacle_repair[:, 0] == 0.0)  # the initial state is fixed
    clr = (np.linalg.norm(check.states[:, :, None, :2] - tr.obs_center, axis=-1) - tr.obs_radius)
    worst = clr.min(axis=1)  # (N, O): the deepest dip of UAV i into obstacle o
    bumped = raised.obstacle_repair.max(axis=1) > 0.0
    assert np.all(bumped[worst < -0.05]) and np.all(worst[bumped] < -0.05)  # there, and only there
    assert np.all(raised.obstacle_repair.max(axis=1)[bumped] >= -worst[bumped])  # by the dip
    assert raised.obstacle_chord is start.obstacle_chord  # chords are not the repair's


def test_a_plan_that_holds_between_the_nodes_needs_no_repair(case):
    s, tr, nom = case(n=2)
    res = solve_scp(tr, nom, ScpOptions())
    check = fine_check(s, tr.points, res.nominal.states, res.nominal.controls)
    assert check.passes(s)
    same, changed = repair_margins(tr, check, res.clearance)
    assert not changed
    np.testing.assert_array_equal(same.obstacle, res.clearance.obstacle)
    summary = check.summary()
    assert isinstance(summary, FineCheckSummary)
    assert summary.formation_error_m == check.formation_error and summary.dt == 0.05
    assert list(summary.to_json()) == ["dt", "node_error_m", "formation_error_m", "zone_excess_m",
                                       "min_separation_m", "separation_at", "separation_shortfall_m",
                                       "min_clearance_m", "clearance_at", "bound_excess",
                                       "energy_excess"]


@pytest.mark.parametrize(("key", "c", "side", "by"), [("altitude", 2, 1, 3.0),
                                                     ("flight_path_angle", 5, 0, 0.03)])
def test_a_state_beyond_its_bound_between_the_nodes_tightens_that_bound_at_its_nodes(
        case, key, c, side, by):
    from dataclasses import replace

    from rendezvous.planner.fine_check import BOUND_TOLERANCE
    from rendezvous.planner.transcription import Transcription

    s, tr, nom = case(n=2)
    res = solve_scp(tr, nom, ScpOptions())
    check = fine_check(s, tr.points, res.nominal.states, res.nominal.controls)
    x = check.states[..., c]
    lo, hi = getattr(s.limits, key)
    # the same plan with the bound moved `by` inside its extreme on the grid (the ceiling below
    # its highest point, the floor above its lowest)
    bound = float(x.max()) - by if side else float(x.min()) + by
    moved = replace(s, limits=replace(s.limits, **{key: (lo, bound) if side else (bound, hi)}))
    tr2 = Transcription(moved, tr.points, tr.options, tr.course_turns)
    check2 = fine_check(moved, tr.points, res.nominal.states, res.nominal.controls)
    assert check2.bound_excess[key] == pytest.approx(by)
    raised, changed = repair_margins(tr2, check2, tr2.no_clearance)
    assert changed and tr2.no_clearance.bound_repair is None
    margin = raised.bound_repair[:, :, c, side]  # (N, K+1): taken off that bound
    over = (x - bound) if side else (bound - x)  # (N, M): how far beyond it
    k_of = np.clip(np.searchsorted(tr2.t, check2.t, side="right") - 1, 0, tr2.K - 1)
    for i in range(tr2.N):
        crossed = set(k_of[over[i] > BOUND_TOLERANCE[key]])  # intervals beyond by more
        # the nodes of those intervals, not the first (fixed) nor the rendezvous node (the
        # terminal conditions fix it)
        nodes = ({int(k) for k in crossed} | {int(k) + 1 for k in crossed}) - {0, tr2.K}
        assert set(np.flatnonzero(margin[i] > 0.0).tolist()) == nodes  # there, and only there
        for k in crossed:
            depth = over[i][k_of == k].max()
            assert max(margin[i, k], margin[i, min(k + 1, tr2.K - 1)]) >= depth  # by the dip
    others = [j for j in range(6) if j != c]
    assert np.all(raised.bound_repair[:, :, others] == 0.0)  # only that state's
    assert np.all(raised.bound_repair[:, :, c, 1 - side] == 0.0)  # and only that side
    assert np.all(raised.bound_repair[:, 0] == 0.0)  # the initial state is fixed
