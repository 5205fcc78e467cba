"""Replanning the rest of a real plan from a mid-flight state in a wind it did not know: usable,
separated, on the same grid and rendezvous time, warm-started and timed; the pieces (prediction,
the ground path kept in another wind, the blended ends, too late to replan)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rendezvous.planner.hierarchy import plan as make_plan
from rendezvous.planner.replan import (
    ReplanOptions,
    blend_ends,
    predict_states,
    replan,
    rewind_nominal,
    start_node,
)
from rendezvous.planner.scenario import load_scenario

from rendezvous.infra.resources import config_path


@pytest.fixture(scope="module")
def v_plan():
    p = make_plan(load_scenario(config_path("paper-v-j3cub.toml")))
    assert p.converged
    return p


def mid_flight(plan, k, seed=0, noise=(8.0, 0.4, 0.02)):
    rng = np.random.default_rng(seed)
    return {tr.id: tr.states[k] + np.r_[rng.normal(0, noise[0], 3), rng.normal(0, noise[1]),
                                        rng.normal(0, noise[2]), 0.0] for tr in plan.trajectories}


def test_replan_from_mid_flight_in_a_northerly_is_usable_separated_and_on_time(v_plan):
    s = v_plan.scenario
    t_meas = 7.3
    states = mid_flight(v_plan, 4)
    wind = (-5.0, 0.0)
    r = replan(v_plan, t_meas, states, wind)
    assert r.usable, r.messages
    # the same rendezvous time, on the old grid, from the first node after the latency
    k = r.k_start
    assert r.t_start == pytest.approx(10.0) and k == 5
    assert r.sub.scenario.rendezvous_time + r.t_start == pytest.approx(s.rendezvous_time)
    assert np.allclose(r.plan.trajectories[0].t, v_plan.trajectories[0].t)
    assert r.sub.scenario.wind == wind and r.plan.scenario.wind == wind
    # it starts where each UAV is predicted to be, and the stitched plan keeps the old past
    for tr_old, tr_new in zip(v_plan.trajectories, r.plan.trajectories, strict=True):
        assert np.allclose(tr_new.states[:k], tr_old.states[:k])
        assert np.allclose(tr_new.states[k], r.predicted[tr_old.id])
    assert not r.assignment_changed and r.plan.assignment == v_plan.assignment
    # separation and obstacles between the nodes, in the new wind (re-integrated)
    from rendezvous.planner.fine_check import fine_check

    sub = r.sub
    pts = tuple(t.point - 1 for t in sub.trajectories)
    chk = fine_check(sub.scenario, pts, np.array([t.states for t in sub.trajectories]),
                     np.array([t.controls for t in sub.trajectories]), 0.05)
    assert chk.min_separation >= s.separation
    assert chk.min_clearance >= 0.0
    assert chk.formation_error <= 4.0
    assert r.solve_time > 0.0 and r.cpu_time > 0.0 and r.iterations >= 1
    assert set(r.summary()) >= {"t_start_s", "status", "wind_mps", "objective", "solve_time_s"}


def test_replan_in_calm_air_from_the_plan_itself_stays_close(v_plan):
    states = {tr.id: tr.states[20].copy() for tr in v_plan.trajectories}
    r = replan(v_plan, 40.0, states, (0.0, 0.0), ReplanOptions(latency=0.0))
    assert r.usable and r.k_start == 20
    moved = max(float(np.max(np.linalg.norm(a.states[:, :3] - b.states[:, :3], axis=1)))
                for a, b in zip(v_plan.trajectories, r.plan.trajectories, strict=True))
    assert moved < 30.0


def test_a_plan_still_flyable_costs_no_solve(v_plan):
    states = {tr.id: tr.states[20].copy() for tr in v_plan.trajectories}
    r = replan(v_plan, 40.0, states, (0.0, 0.0), ReplanOptions(latency=0.0))
    assert r.status == "flyable" and r.iterations == 0 and r.solver_time == 0.0
    assert r.formation_error <= ReplanOptions().flyable_formation


def test_a_replanned_rest_is_consistent_with_its_controls(v_plan):
    from rendezvous.planner.fine_check import fine_check

    r = replan(v_plan, 7.3, mid_flight(v_plan, 4), (-5.0, 0.0))
    assert r.usable, r.messages
    sub = r.sub
    pts = tuple(t.point - 1 for t in sub.trajectories)
    chk = fine_check(sub.scenario, pts, np.array([t.states for t in sub.trajectories]),
                     np.array([t.controls for t in sub.trajectories]), 0.25)
    assert chk.node_error <= 0.5  # its nodes are where its controls take it (to RK4's error)
    assert chk.formation_error == pytest.approx(r.formation_error, abs=0.05)


def test_a_last_step_flyable_once_re_integrated_is_flyable_not_partial(v_plan):
    # no fine check between the steps (check_defect < 0): only the last step's is
    o = ReplanOptions(check_defect=-1.0, max_iterations=4, give_up=(99, 1e9))
    r = replan(v_plan, 7.3, mid_flight(v_plan, 4), (-5.0, 0.0), o)
    assert r.status == "flyable" and r.usable and not r.partial, r.messages
    assert r.iterations == 4 and r.formation_error <= o.flyable_formation


def test_too_late_to_replan(v_plan):
    states = {tr.id: tr.states[39].copy() for tr in v_plan.trajectories}
    r = replan(v_plan, 77.0, states, (0.0, 5.0))
    assert r.status == "too_late" and not r.usable and r.plan is v_plan


def test_prediction_follows_the_plan_in_its_own_air_and_drifts_with_wind(v_plan):
    tr = v_plan.trajectories[0]
    states = {t.id: t.states[10].copy() for t in v_plan.trajectories}
    same = predict_states(v_plan, 20.0, states, 22.0, v_plan.scenario.wind)
    assert np.allclose(same[tr.id][:3], tr.states[11, :3], atol=0.5)
    windy = predict_states(v_plan, 20.0, states, 22.0, (4.0, 0.0))
    assert windy[tr.id][0] - same[tr.id][0] == pytest.approx(8.0, abs=0.05)
    assert start_node(v_plan, 20.0, 1.0) == 11 and start_node(v_plan, 20.0, 0.0) == 10


def test_rewind_keeps_the_ground_velocity():
    t = np.linspace(0.0, 10.0, 6)
    S = np.zeros((1, 6, 6))
    S[..., 3], S[..., 4] = 30.0, math.radians(45.0)
    lim = load_scenario(config_path("paper-v-j3cub.toml")).limits
    R, U = rewind_nominal(S, t, (0.0, 0.0), (3.0, -2.0), lim)
    gn = R[..., 3] * np.cos(R[..., 4]) + 3.0
    ge = R[..., 3] * np.sin(R[..., 4]) - 2.0
    assert np.allclose(gn, 30.0 * math.cos(math.radians(45.0)))
    assert np.allclose(ge, 30.0 * math.sin(math.radians(45.0)))
    assert np.allclose(U, 0.0)


def test_blend_ends_meets_both_ends():
    S = np.zeros((2, 10, 6))
    start = np.arange(12.0).reshape(2, 6)
    end = np.array([[1.0, 2.0, 3.0, 4.0], [5.0, 6.0, 7.0, 8.0]])
    B = blend_ends(S, start, end, 3, 4)
    assert np.allclose(B[:, 0], start) and np.allclose(B[:, -1, 2:], end)
    assert np.allclose(B[:, 4:6], 0.0)  # untouched in the middle


def test_with_a_ramp_one_fast_uav_does_not_shrink_the_others_headroom():
    from rendezvous.planner.replan import remaining_scenario

    s = load_scenario(config_path("paper-v-arduplane.toml")).first(2)  # 20..33 m/s
    states = {u.id: u.state.copy() for u in s.uavs}
    states[1][3] = 31.0  # outside the 23..30 m/s band, 2 m/s below the limit
    shrunk = remaining_scenario(s, 20.0, 40, states, (5.0, 0.0), headroom=3.0)
    assert shrunk.limits.speed_headroom == pytest.approx(1.0)  # 33 - 31 - 1: for every UAV
    kept = remaining_scenario(s, 20.0, 40, states, (5.0, 0.0), headroom=3.0, ramp=0.25)
    assert kept.limits.speed_headroom == 3.0 and kept.limits.speed_headroom_ramp == 0.25
    states[1][3] = 32.5  # within 1 m/s of the limit: it shrinks even so
    assert remaining_scenario(s, 20.0, 40, states, (5.0, 0.0), headroom=3.0,
                              ramp=0.25).limits.speed_headroom == 0.0
