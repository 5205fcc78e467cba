"""The timed reference: through every waypoint on time, smooth, faithful to dense plans, and built
from mission items alone (build_mission -> recover_schedule -> reference_from_schedule)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rendezvous.mav.missions.build import MissionOptions, timed_mission
from rendezvous.mav.missions.geodesy import home_of
from rendezvous.mav.missions.schedule import recover_schedule
from rendezvous.planner.scenario import load_scenario
from rendezvous.sim.localframe import LocalFrame
from rendezvous.sim.reference import fit_reference, reference_from_schedule

from rendezvous.testing.synthetic import flyable_trajectory, synthetic_plan


def square(side: float = 600.0, speeds=(27.0, 31.0, 26.0, 30.0, 28.0)):
    corners = [(0, 0), (side, 0), (side, side), (0, side), (0, 0), (side, 0)]
    t, pts = [0.0], [(0.0, 0.0, 500.0)]
    for k in range(1, len(corners)):
        t.append(t[-1] + math.dist(corners[k - 1], corners[k]) / speeds[k - 1])
        pts.append((*corners[k], 500.0))
    return np.array(t), np.array(pts, dtype=float)


def test_passes_every_waypoint_at_its_time_with_consistent_derivatives():
    t, p = square()
    ref = fit_reference(t, p, start_velocity=(30.0, 0.0, 0.0))
    for tk, pk in zip(t, p, strict=True):
        assert np.allclose(ref.at(tk)[:3], pk, atol=1e-6)
    tt = np.linspace(0.0, t[-1], 40001)
    s = ref.sample(tt)
    v = np.gradient(s[:, :3], tt, axis=0)
    assert np.max(np.abs(v - s[:, 3:6])[2:-2]) < 0.01  # velocity is the derivative of position
    assert np.allclose(s[0, 3:6], (30.0, 0.0, 0.0))
    # sparse corners with different leg speeds: no wild speed overshoot
    speed = np.linalg.norm(s[:, 3:6], axis=1)
    assert 25.0 < speed.min() and speed.max() < 37.0


def test_extrapolates_straight_outside_the_schedule():
    t, p = square()
    ref = fit_reference(t, p)
    end = np.array(ref.at(t[-1] + 10.0))
    assert np.allclose(end[:3], p[-1] + 10.0 * np.array(ref.end_velocity))
    assert np.allclose(end[6:], 0.0)
    assert np.allclose(ref.at(-2.0)[:3], p[0] - 2.0 * np.array(ref.start_velocity))


def test_dense_nodes_reproduce_a_flyable_trajectory_within_a_metre():
    for seed in range(3):
        s0 = np.array([0.0, 0.0, 500.0, 30.0, 0.7 * seed, 0.0])
        fl = flyable_trajectory(1, s0, 80.0, 2.0, seed)
        tr = fl.trajectory
        ref = fit_reference(tr.t, tr.states[:, :3], start_velocity=(30 * math.cos(s0[4]),
                                                                     30 * math.sin(s0[4]), 0.0))
        err = np.linalg.norm(ref.sample(fl.fine_t)[:, :3] - fl.fine_states[:, :3], axis=1)
        assert err.max() < 1.0, (seed, err.max())


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4", "generic"])
def test_reference_from_mission_items_matches_the_plan_nodes(configs, autopilot):
    sc = load_scenario(configs / "paper-v-j3cub.toml").first(2)
    plan = synthetic_plan(sc, seed=5)
    frame = LocalFrame(sc.origin.lat, sc.origin.lon, sc.origin.alt)
    for tr in plan.trajectories:
        tm = timed_mission(plan, tr.id, MissionOptions(autopilot=autopilot))
        schedule = recover_schedule(tm.items, home_of(sc.origin))
        ref = reference_from_schedule(schedule, frame)
        assert ref is not None
        nodes = ref.sample(tr.t)
        assert np.max(np.abs(nodes[:, :3] - tr.states[:, :3])) < 0.05  # lat/lon rounding only
        rendezvous = next(w for w in tm.planned if w.kind == "rendezvous")
        assert rendezvous.seq in ref.seqs
        assert ref.times[ref.seqs.index(rendezvous.seq)] == pytest.approx(tr.t[-1], abs=1e-3)


def test_too_few_timed_waypoints_give_no_reference():
    from rendezvous.mav.missions.schedule import Schedule, TimedWaypoint

    one = Schedule(home=(47.4, 8.5, 500.0),
                   waypoints=(TimedWaypoint(1, 16, 47.4, 8.5, 600.0, 0.0, 0.0, None, 2.0),))
    assert reference_from_schedule(one, LocalFrame(47.4, 8.5, 500.0)) is None
