"""The schedule recovered from mission items alone: planned node times within 0.05 s (also after
the float32 / 1e-7 deg rounding of a real MAVLink wire round trip), positions, ArduPilot's home
item, airspeed-only timing, loiters, and the polyline's distance from the trajectory."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2
from rendezvous.mav.missions.airspeed import AirspeedBand, tas_from_eas
from rendezvous.mav.missions.build import MissionOptions, timed_mission
from rendezvous.mav.missions.fit import hermite, node_velocities, polyline_errors
from rendezvous.mav.missions.geodesy import deg_to_e7, horizontal_distances, local_to_geodetic
from rendezvous.mav.missions.items import (
    CMD_DO_CHANGE_SPEED,
    CMD_NAV_LOITER_TIME,
    CMD_NAV_LOITER_UNLIM,
    CMD_NAV_WAYPOINT,
    FRAME_GLOBAL_INT,
    FRAME_GLOBAL_RELATIVE_ALT_INT,
    FRAME_MISSION,
    MISSION_TYPE_FENCE,
    MissionItem,
)
from rendezvous.mav.missions.schedule import ScheduleError, recover_schedule
from rendezvous.planner.assignment import assign
from rendezvous.planner.guess import guess_plan
from rendezvous.planner.plan_io import Plan, Trajectory
from rendezvous.planner.scenario import load_scenario

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
HOME = (47.397742, 8.545594, 488.0)


@pytest.fixture(scope="module")
def plan() -> Plan:
    s = load_scenario(CONFIGS / "paper-v-j3cub.toml")
    return guess_plan(s, assign(s))


def consistent_plan() -> Plan:
    """One UAV on a constant-speed 300 m radius turn then straight, descending at 2 deg."""
    s = load_scenario(CONFIGS / "paper-v-j3cub.toml").first(1)
    t = np.linspace(0.0, 80.0, 41)
    v, w, gam = 30.0, np.where(t < 30.0, 0.1, 0.0), math.radians(-2.0)
    chi = np.minimum(t, 30.0) * 0.1
    r = v * math.cos(gam) / 0.1
    x = np.where(t < 30, r * np.sin(chi), r * math.sin(3.0) + v * math.cos(gam) * math.cos(3.0) * (t - 30))
    y = np.where(t < 30, r * (1 - np.cos(chi)),
                 r * (1 - math.cos(3.0)) + v * math.cos(gam) * math.sin(3.0) * (t - 30))
    h = 600.0 + v * math.sin(gam) * t
    p0 = s.uavs[0].position
    states = np.column_stack([x + p0[0], y + p0[1], h, np.full_like(t, v), chi, np.full_like(t, gam)])
    u = np.column_stack([np.zeros_like(t), v * math.cos(gam) * w, np.zeros_like(t)])
    return Plan(scenario=s, status="converged", objective=0.0,
                trajectories=[Trajectory(id=1, point=1, t=t, states=states, controls=u)])


def wire_round_trip(items: list[MissionItem]) -> list[MissionItem]:
    """Each item packed into a MAVLink 2 MISSION_ITEM_INT and decoded again (float32 params/z)."""
    link = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    out = []
    for it in items:
        msg = mavlink2.MAVLink_mission_item_int_message(
            1, 1, it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1, it.param2,
            it.param3, it.param4, it.x, it.y, it.z, it.mission_type)
        m = link.decode(bytearray(msg.pack(link)))
        out.append(MissionItem(seq=m.seq, frame=m.frame, command=m.command, current=m.current,
                               autocontinue=m.autocontinue, param1=m.param1, param2=m.param2,
                               param3=m.param3, param4=m.param4, x=m.x, y=m.y, z=m.z,
                               mission_type=m.mission_type))
    return out


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4", "generic"])
@pytest.mark.parametrize("altitude", ["relative", "amsl"])
@pytest.mark.parametrize("max_error", [None, 5.0])
def test_recovered_times_and_positions(plan, autopilot, altitude, max_error):
    o = MissionOptions(autopilot=autopilot, altitude=altitude, max_error=max_error)
    for tr in plan.trajectories:
        tm = timed_mission(plan, tr.id, o)
        sched = recover_schedule(tm.items, HOME)
        assert sched.seqs == [w.seq for w in tm.planned]
        assert sched.timing == "groundspeed"
        planned = np.array([w.t for w in tm.planned])
        assert np.max(np.abs(sched.times - planned)) < 0.05
        assert np.max(np.abs(sched.times - planned)) < 1e-3  # in fact float32 rounding only
        nodes = [w.node for w in tm.planned if w.node is not None]
        p = sched.local_positions(plan.scenario.origin)[: len(nodes)]
        assert np.max(np.linalg.norm(p - tr.states[nodes, :3], axis=1)) < 0.03  # 1e-7 deg, float32
        assert sched.waypoints[0].t == 0.0 and sched.waypoints[0].groundspeed == 0.0
        assert sched.waypoints[-1].command == CMD_NAV_LOITER_UNLIM
        assert sched.waypoints[-1].loiter_radius == 225.0
        assert sched.duration == pytest.approx(plan.scenario.rendezvous_time + tm.options.ahead_time,
                                               abs=1e-3)
        if autopilot == "generic":
            assert all(w.airspeed is None for w in sched.waypoints)
        else:
            assert sched.waypoints[-2].airspeed == 30.0


def test_wire_round_trip_of_unrounded_values(plan):
    """Items carrying float64 speeds (as another tool might write them) still time to 0.05 s after
    the wire's float32 / integer rounding."""
    tr = plan.trajectories[2]
    tm = timed_mission(plan, tr.id, MissionOptions(autopilot="ardupilot"))
    lat, lon, alt = local_to_geodetic(tr.x, tr.y, tr.h, HOME)
    exact = horizontal_distances(lat, lon, alt) / np.diff(tr.t)  # unrounded positions, float64
    items, leg = [], 0
    for it in tm.items:
        if it.command == CMD_DO_CHANGE_SPEED and it.param1 == 1.0 and leg < len(exact):
            it = replace(it, param2=float(exact[leg]))
            leg += 1
        items.append(it)
    assert any(float(np.float32(it.param2)) != it.param2 for it in items)
    back = wire_round_trip(items)
    assert [(b.x, b.y, b.command, b.frame) for b in back] == [(i.x, i.y, i.command, i.frame) for i in items]
    sched = recover_schedule(back, HOME)
    assert np.max(np.abs(sched.times[: len(tr.t)] - tr.t)) < 0.05
    # and our own items survive the wire unchanged
    assert wire_round_trip(tm.items) == tm.items


def test_ardupilot_home_item_is_skipped(plan):
    tm = timed_mission(plan, 1, MissionOptions(autopilot="ardupilot"))
    ref = recover_schedule(tm.items, HOME)
    # ArduPilot overwrites item 0 with its own home: another place and altitude
    moved = [replace(tm.items[0], x=473000000, y=85000000, z=612.5, frame=0)] + tm.items[1:]
    sched = recover_schedule(moved, HOME)
    assert sched.seqs[0] == 1 and np.array_equal(sched.times, ref.times)
    # fence items mixed in are ignored
    fence = [MissionItem(seq=0, frame=0, command=5004, param1=200.0, x=473977420, y=85455940,
                         mission_type=MISSION_TYPE_FENCE)]
    assert recover_schedule(fence + list(reversed(tm.items)), HOME) == ref


def test_airspeed_only_mission_reads_equivalent_airspeed_in_calm_air(plan):
    tm = timed_mission(plan, 4, MissionOptions(autopilot="px4"))
    only_air = [it for it in tm.items if not (it.command == CMD_DO_CHANGE_SPEED and it.param1 == 1.0)]
    sched = recover_schedule(only_air, HOME)
    assert sched.timing == "airspeed"
    wps = [it for it in only_air if it.command < 100]
    air = np.array([it.param2 for it in only_air if it.command == CMD_DO_CHANGE_SPEED])
    la = np.array([w.x for w in wps[:-1]]) / 1e7
    lo = np.array([w.y for w in wps[:-1]]) / 1e7
    al = np.array([w.z for w in wps[:-1]]) + HOME[2]
    tas = tas_from_eas(air[: len(al) - 1], 0.5 * (al[:-1] + al[1:]))
    assert np.all(tas > air[: len(al) - 1])  # thinner air at 1 km: true airspeed above equivalent
    expected = np.concatenate([[0.0], np.cumsum(horizontal_distances(la, lo, al) / tas)])
    assert np.allclose(sched.times[:-1], expected, atol=1e-9)


def test_a_mission_for_an_airspeed_band_keeps_its_schedule():
    """No ground-speed items (what a real ArduPlane gets): the EAS items read back as the plan's
    true airspeeds give the planned waypoint times in calm air (a flown plan, not a guess)."""
    from rendezvous.planner.hierarchy import plan as make_plan

    planned_plan = make_plan(load_scenario(CONFIGS / "paper-v-j3cub.toml").first(3))
    band = AirspeedBand(15.0, 45.0)
    tm = timed_mission(planned_plan, 2, MissionOptions(autopilot="ardupilot", airspeed_band=band))
    assert not any(it.command == CMD_DO_CHANGE_SPEED and it.param1 == 1.0 for it in tm.items)
    sched = recover_schedule(tm.items, HOME)
    planned = {w.seq: w.t for w in tm.planned}
    got = {w.seq: w.t for w in sched.waypoints if w.seq in planned}
    assert len(got) >= len(planned) - 1
    assert max(abs(got[s] - planned[s]) for s in got) < 0.3  # chords of the curved path


def test_hand_built_mission_with_loiter_hold_and_reference():
    lat0, lon0 = 47.0, 8.0

    def wp(seq, north, cmd=CMD_NAV_WAYPOINT, p1=0.0, p3=0.0, frame=FRAME_GLOBAL_RELATIVE_ALT_INT):
        lat, lon, alt = local_to_geodetic(north, 0.0, 100.0, (lat0, lon0, 500.0))
        return MissionItem(seq=seq, frame=frame, command=cmd, param1=p1, param3=p3, x=int(deg_to_e7(lat)),
                           y=int(deg_to_e7(lon)), z=float(alt) - 500.0)

    def speed(seq, v, kind=1.0):
        return MissionItem(seq=seq, frame=FRAME_MISSION, command=CMD_DO_CHANGE_SPEED, param1=kind,
                           param2=v, param3=-1.0)

    items = [wp(0, 0.0), speed(1, 10.0), wp(2, 100.0),
             wp(3, 200.0, CMD_NAV_LOITER_TIME, p1=20.0, p3=50.0),  # circle reached 50 m early
             speed(4, -1.0), speed(5, 20.0), wp(6, 400.0),
             MissionItem(seq=7, frame=FRAME_MISSION, command=20), wp(8, 900.0)]  # RTL ends it
    sched = recover_schedule(items, (lat0, lon0, 500.0))
    assert sched.seqs == [0, 2, 3, 6]
    assert np.allclose(sched.times, [0.0, 10.0, 15.0, 45.0], atol=1e-3)
    assert sched.waypoints[2].hold == 20.0 and sched.waypoints[2].loiter_radius == 50.0
    assert [w.groundspeed for w in sched.waypoints] == [0.0, 10.0, 10.0, 20.0]
    ref = sched.reference([5.0, 30.0, 40.0, 100.0])
    assert np.allclose(ref[:, 0], [50.0, 200.0, 300.0, 400.0], atol=0.05)
    assert np.allclose(ref[:, 2], 100.0, atol=0.05)


def test_missions_without_a_schedule():
    w = MissionItem(seq=0, frame=FRAME_GLOBAL_INT, command=CMD_NAV_WAYPOINT, x=470000000, y=80000000,
                    z=600.0)
    with pytest.raises(ScheduleError, match="no timing"):
        recover_schedule([w, w.with_seq(1)], HOME)
    terrain = replace(w.with_seq(2), frame=10)
    with pytest.raises(ScheduleError, match="frame 10"):
        recover_schedule([w, MissionItem(seq=1, frame=FRAME_MISSION, command=CMD_DO_CHANGE_SPEED,
                                         param1=1.0, param2=20.0), terrain], HOME)


def test_polyline_from_the_mission_stays_within_the_tolerance():
    p = consistent_plan()
    tr = p.trajectories[0]
    fine = hermite(tr.t, tr.states[:, :3], node_velocities(tr.states), per_interval=64)
    # the Hermite curve of a consistent plan is the trajectory itself (circle then line)
    assert np.max(np.abs(np.linalg.norm(fine.p[: 15 * 64, :2] - [2500.0, 1200.0 + 30 * math.cos(
        math.radians(2)) / 0.1], axis=1) - 30 * math.cos(math.radians(2)) / 0.1)) < 0.05
    for max_error in (None, 3.0, 10.0, 30.0):
        tm = timed_mission(p, 1, MissionOptions(max_error=max_error, max_time_error=0.5))
        sched = recover_schedule(tm.items, HOME)
        n = len(tm.nodes)
        pos = sched.local_positions(p.scenario.origin)[:n]
        cross, timing = polyline_errors(sched.times[:n], pos, fine)
        bound = max_error if max_error is not None else 1.6  # every node: sagitta 60^2 / (8 * 300)
        assert cross <= bound + 0.05 and timing <= 0.5 + 0.01
        # the reference at the node times is the planned position (to rounding)
        ref = sched.reference(tr.t[tm.nodes], p.scenario.origin)
        assert np.max(np.linalg.norm(ref - tr.states[tm.nodes, :3], axis=1)) < 0.03
