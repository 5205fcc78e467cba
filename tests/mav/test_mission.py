"""Timed missions: item layout per autopilot, timing items, altitudes, the formation leg and
loiter, float32 storage, and fewer waypoints under a stated cross-track / timing bound."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rendezvous.mav.missions.build import (
    MissionOptions,
    build_mission,
    build_missions,
    resolve_formation_leg,
    timed_mission,
)
from rendezvous.mav.missions.fit import hermite, node_velocities, polyline_errors
from rendezvous.mav.missions.geodesy import geodetic_to_local, horizontal_distances, local_to_geodetic
from rendezvous.mav.missions.items import (
    CMD_DO_CHANGE_SPEED,
    CMD_NAV_LOITER_UNLIM,
    CMD_NAV_WAYPOINT,
    FRAME_GLOBAL_INT,
    FRAME_GLOBAL_RELATIVE_ALT_INT,
    FRAME_MISSION,
)
from rendezvous.planner.assignment import assign
from rendezvous.planner.guess import guess_plan
from rendezvous.planner.plan_io import Plan, Trajectory
from rendezvous.planner.scenario import load_scenario


def synthetic_plan(configs, wind=(0.0, 0.0)) -> Plan:
    """UAV 1 of the paper V case flying a consistent trajectory: a right turn, varying speed, a
    shallow descent (so positions, V, chi and gamma agree, as in a converged plan)."""
    s = load_scenario(configs / "paper-v-j3cub.toml").first(1).with_changes(wind=wind)
    dt = 0.005
    tt = np.arange(0.0, 80.0 + dt / 2, dt)
    v = 30.0 + 4.0 * np.sin(2 * np.pi * tt / 80.0)
    omega = np.select([tt < 20.0, tt < 50.0, tt < 70.0], [0.1, 0.0, -0.05], 0.0)  # rad/s
    chi = np.concatenate([[0.0], np.cumsum(0.5 * (omega[1:] + omega[:-1]) * dt)])
    gam = np.full_like(tt, math.radians(-2.0))
    vel = np.column_stack([v * np.cos(gam) * np.cos(chi) + wind[0], v * np.cos(gam) * np.sin(chi) + wind[1],
                           v * np.sin(gam)])
    pos = np.vstack([np.zeros(3), np.cumsum(0.5 * (vel[1:] + vel[:-1]) * dt, axis=0)])
    pos += np.array(s.uavs[0].position)
    nodes = np.arange(0, len(tt), int(round(2.0 / dt)))
    t = tt[nodes]
    states = np.column_stack([pos[nodes], v[nodes], chi[nodes], gam[nodes]])
    u = np.column_stack([np.gradient(v, tt), v * np.cos(gam) * np.gradient(chi, tt),
                         v * np.gradient(gam, tt)])[nodes]
    tr = Trajectory(id=1, point=1, t=t, states=states, controls=u)
    return Plan(scenario=s, status="converged", objective=0.0, trajectories=[tr])


@pytest.fixture(scope="module")
def guess():
    s = load_scenario(Path(__file__).resolve().parents[2] / "configs" / "paper-v-j3cub.toml")
    return guess_plan(s, assign(s))


def nav(items):
    return [it for it in items if it.command < 100]


def test_layout_per_autopilot(configs):
    plan = synthetic_plan(configs)
    k = plan.scenario.intervals
    for autopilot, per_leg in (("ardupilot", 3), ("px4", 3), ("generic", 2)):
        tm = timed_mission(plan, 1, MissionOptions(autopilot=autopilot))
        items = tm.items
        home = 1 if autopilot == "ardupilot" else 0
        # home, node 0, then per leg (speed items + waypoint) for K node legs and the ahead leg, loiter
        assert len(items) == home + 1 + per_leg * (k + 1) + 1
        assert [it.seq for it in items] == list(range(len(items)))
        assert sum(it.current for it in items) == 1
        assert items[home].current == 1 and items[home].command == CMD_NAV_WAYPOINT
        if home:
            h = items[0]
            assert (h.command, h.frame, h.x, h.y, h.z) == (CMD_NAV_WAYPOINT, FRAME_GLOBAL_INT, 473977420,
                                                           85455940, 488.0)
        body = items[home + 1: -1]
        for leg in range(k + 1):
            chunk = body[leg * per_leg:(leg + 1) * per_leg]
            assert [c.command for c in chunk] == [CMD_DO_CHANGE_SPEED] * (per_leg - 1) + [CMD_NAV_WAYPOINT]
            assert chunk[0].param1 == 1.0  # ground speed carries the timing
            if per_leg == 3:
                assert chunk[1].param1 == 0.0  # then the airspeed, last so PX4 / ArduPlane fly it
            for c in chunk[:-1]:
                assert (c.frame, c.param3, c.param4, c.x, c.y, c.z) == (FRAME_MISSION, -1.0, 0.0, 0, 0, 0.0)
            assert chunk[-1].param3 == 0.0 and chunk[-1].param1 == 0.0  # pass-through
        assert items[-1].command == CMD_NAV_LOITER_UNLIM
        kinds = [w.kind for w in tm.planned]
        assert kinds == ["start"] + ["waypoint"] * (k - 1) + ["rendezvous", "ahead", "loiter"]
        assert tm.nodes == list(range(k + 1))


def test_positions_speeds_and_float32(configs):
    plan = synthetic_plan(configs)
    tr = plan.trajectories[0]
    tm = timed_mission(plan, 1, MissionOptions(autopilot="px4"))
    wps = [it for it in tm.items if it.command == CMD_NAV_WAYPOINT]
    lat, lon, alt = local_to_geodetic(tr.x, tr.y, tr.h, plan.scenario.origin)
    got = np.array([[w.x, w.y] for w in wps[:-1]])
    assert np.array_equal(got, np.rint(np.column_stack([lat, lon]) * 1e7).astype(int))
    assert np.allclose([w.z for w in wps[:-1]], alt - 488.0, atol=1e-4)
    assert all(w.frame == FRAME_GLOBAL_RELATIVE_ALT_INT for w in wps)
    for it in tm.items:  # every float is stored as float32 already
        for v in (it.param1, it.param2, it.param3, it.param4, it.z):
            assert float(np.float32(v)) == v
    # ground speed = stored leg length / planned duration; airspeed = the plan's mean V on the leg
    speeds = [it for it in tm.items if it.command == CMD_DO_CHANGE_SPEED]
    ground, air = speeds[0::2], speeds[1::2]
    la = np.array([w.x for w in wps]) / 1e7
    lo = np.array([w.y for w in wps]) / 1e7
    al = np.array([w.z for w in wps]) + 488.0
    legs = horizontal_distances(la, lo, al)
    times = np.array([w.t for w in tm.planned if w.kind != "loiter"])
    assert np.allclose([g.param2 for g in ground], legs / np.diff(times), rtol=1e-6)
    assert abs(air[0].param2 - 0.5 * (tr.V[0] + tr.V[1])) < 1e-4
    assert air[-1].param2 == 30.0  # formation leg at the final speed
    # the ground speed of a leg is close to the trajectory's (a chord of a gentle curve)
    assert np.all(np.abs(np.array([g.param2 for g in ground[:-1]]) - 0.5 * (tr.V[1:] + tr.V[:-1])) < 0.3)
    # acceptance: 1 s of flight, at most half the shorter adjacent leg, at least 2 m
    assert all(2.0 <= w.param2 <= 35.0 for w in wps)
    assert all(w.param2 <= 0.5 * min(a, b) + 1e-3 for w, a, b in zip(wps[1:-1], legs[:-1], legs[1:],
                                                                     strict=True))


def test_amsl_altitudes(configs):
    plan = synthetic_plan(configs)
    rel = build_mission(plan, 1, "generic", "relative")
    amsl = build_mission(plan, 1, "generic", "amsl")
    for a, b in zip(rel, amsl, strict=True):
        if a.command < 100:
            assert (a.frame, b.frame) == (FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_GLOBAL_INT)
            assert abs(b.z - a.z - 488.0) < 1e-3 and (a.x, a.y) == (b.x, b.y)
        else:
            assert a == b


def test_formation_leg_and_loiter_keep_the_formation(guess):
    ms = build_missions(guess)
    s = guess.scenario
    vectors, circles = [], []
    for tr in guess.trajectories:
        tm = ms[tr.id]
        assert tm.clearance >= 0.0  # the leg and circle chosen clear every obstacle
        w = [it for it in tm.items if it.command < 100 and it.seq >= tm.rendezvous_seq]
        p = np.column_stack(geodetic_to_local([i.x / 1e7 for i in w], [i.y / 1e7 for i in w],
                                              [i.z + 488.0 for i in w], s.origin))
        assert np.linalg.norm(p[0] - tr.states[-1, :3]) < 0.05  # the rendezvous waypoint
        vectors.append(p[1] - p[0])
        circles.append(p[2] - p[1])
        assert w[-1].command == CMD_NAV_LOITER_UNLIM
        assert w[-1].param3 == pytest.approx(1.25 * 30.0**2 / 5.0)
    vectors, circles = np.array(vectors), np.array(circles)
    # same leg (final course north at 30 m/s for the chosen time) and congruent circles for all
    ahead = ms[1].options.ahead_time
    assert np.allclose(vectors[:, :2], [30.0 * ahead, 0.0], atol=0.05)
    assert np.allclose(circles[:, :2], circles[0, :2], atol=0.05)
    assert abs(np.linalg.norm(circles[0, :2]) - 225.0) < 0.05
    # on the paper V case the 30 s leg would cross obstacles: a shorter one is chosen
    assert ahead in (20.0, 10.0)
    assert resolve_formation_leg(guess, MissionOptions()).ahead_time == ahead
    forced = build_missions(guess, MissionOptions(ahead_time=30.0, loiter_clockwise=True))
    assert min(m.clearance for m in forced.values()) < 0  # and reported when forced


def test_fewer_waypoints_within_the_stated_bounds(configs):
    plan = synthetic_plan(configs)
    tr = plan.trajectories[0]
    full = timed_mission(plan, 1, MissionOptions())
    # an independent, finer check of the bound on the continuous trajectory
    fine = hermite(tr.t, tr.states[:, :3], node_velocities(tr.states), per_interval=64)
    counts = []
    for max_error, max_time in ((2.5, 0.5), (5.0, 0.5), (20.0, 0.5), (20.0, 0.1)):
        tm = timed_mission(plan, 1, MissionOptions(max_error=max_error, max_time_error=max_time))
        counts.append(len(tm.nodes))
        assert tm.nodes[0] == 0 and tm.nodes[-1] == plan.scenario.intervals
        assert tm.cross_track_error <= max_error and tm.timing_error <= max_time
        seqs = {w.seq for w in tm.planned if w.node is not None}
        wps = [it for it in tm.items if it.seq in seqs]
        p = np.column_stack(geodetic_to_local([w.x / 1e7 for w in wps], [w.y / 1e7 for w in wps],
                                              [w.z + 488.0 for w in wps], plan.scenario.origin))
        cross, timing = polyline_errors(tr.t[tm.nodes], p, fine)
        assert cross <= max_error + 0.05 and timing <= max_time + 0.01
    assert counts[0] < len(full.nodes) and counts[1] < counts[0] and counts[2] < counts[1]
    assert counts[3] >= counts[2]  # a tighter timing bound needs at least as many waypoints
    assert 1.0 < full.cross_track_error < 2.5  # every node: sagitta of ~65 m chords, 300 m radius


def test_planned_wind_separates_airspeed_from_ground_speed(configs):
    plan = synthetic_plan(configs, wind=(0.0, 5.0))
    tm = timed_mission(plan, 1, MissionOptions(autopilot="ardupilot"))
    speeds = [it for it in tm.items if it.command == CMD_DO_CHANGE_SPEED]
    ground = np.array([it.param2 for it in speeds if it.param1 == 1.0])
    air = np.array([it.param2 for it in speeds if it.param1 == 0.0])
    assert np.max(np.abs(ground - air)) > 3.0  # with a 5 m/s crosswind they differ
    assert tm.cross_track_error < 2.5  # the Hermite velocities include the wind


def test_bad_options():
    with pytest.raises(ValueError, match="autopilot"):
        MissionOptions(autopilot="inav").check()
    with pytest.raises(ValueError, match="altitude"):
        MissionOptions(altitude="terrain").check()
    with pytest.raises(ValueError, match="max_error"):
        MissionOptions(max_error=0.0).check()
