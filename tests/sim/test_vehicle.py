"""The SITL vehicle's MAVLink hooks in-process: modes, pause and resume, arming, set current,
untimed missions, a new mission in flight, parameters, RTL, GUIDED, speed changes, the fence,
MISSION_ITEM_REACHED on the acceptance radius."""

from __future__ import annotations

import numpy as np
import pytest
from rendezvous.mav.missions.build import build_missions
from rendezvous.mav.missions.items import CMD_DO_CHANGE_SPEED
from rendezvous.mav.vehicle.endpoint import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MISSION_STATE_ACTIVE,
    MISSION_STATE_COMPLETE,
    MISSION_STATE_NOT_STARTED,
    MISSION_STATE_PAUSED,
)
from rendezvous.planner.scenario import load_scenario
from rendezvous.sim.fleet import Fleet, FleetOptions

from rendezvous.testing.synthetic import synthetic_plan


@pytest.fixture
def fleet(configs):
    sc = load_scenario(configs / "paper-v-j3cub.toml").first(1)
    f = Fleet(sc, FleetOptions(mavlink=False, speed=None))
    f.missions = build_missions(synthetic_plan(sc, seed=3))  # type: ignore[attr-defined]
    yield f
    f.close()


def test_loiter_pauses_and_auto_resumes_at_the_current_item(fleet):
    v = fleet.vehicles[0]
    items = fleet.missions[v.uav_id].items
    v.on_mission_changed(0, items, 0.0)
    assert v.mission_state == MISSION_STATE_NOT_STARTED and v.mode == "LOITER"
    assert v.on_set_mode("AUTO", 0.0)  # AUTO starts the mission
    assert v.mission_state == MISSION_STATE_ACTIVE and v.started
    fleet.run(until=20.0)
    current = v.mission_seq
    assert v.on_set_mode("LOITER", 0.0)
    assert v.mission_state == MISSION_STATE_PAUSED and v.autopilot.mode == "loiter"
    fleet.run(until=30.0)
    assert v.mission_seq == current  # nothing reached while loitering
    assert v.on_set_mode("AUTO", 0.0)  # resumes at that item, at its scheduled time
    assert v.mission_state == MISSION_STATE_ACTIVE
    point = next(p for p in v.nav if p.seq == current)
    assert v.autopilot.tau == pytest.approx(point.t)
    assert not v.on_set_mode("FBWA", 0.0) and not v.on_set_mode("MANUAL", 0.0)  # need a pilot
    assert v.mode == "AUTO"


def test_disarm_in_flight_needs_force_and_cuts_the_engine(fleet):
    v = fleet.vehicles[0]
    assert v.on_arm(False, False, 0.0) == MAV_RESULT_DENIED and v.armed
    assert v.on_arm(False, True, 0.0) == MAV_RESULT_ACCEPTED and not v.armed
    fleet.run(until=2.0)
    assert v.controls[3] == 0.0
    v.on_mission_changed(0, fleet.missions[v.uav_id].items, 0.0)
    assert v.on_mission_start(0, 0, 0.0) == MAV_RESULT_DENIED  # not armed
    assert v.on_arm(True, False, 0.0) == MAV_RESULT_ACCEPTED


def test_set_current_in_auto_restarts_from_that_item(fleet):
    v = fleet.vehicles[0]
    v.on_mission_changed(0, fleet.missions[v.uav_id].items, 0.0)
    v.on_mission_start(0, 0, 0.0)
    target = v.nav[10]
    assert v.on_set_current(target.seq, 0.0)
    assert v.autopilot.tau == pytest.approx(target.t)
    assert v.mission_seq == target.seq
    assert not v.on_set_current(9999, 0.0)


def eas_legs(schedule, eas):
    """The true airspeed of each leg of `schedule` flown at `eas` (equivalent airspeed)."""
    from rendezvous.mav.missions.airspeed import tas_from_eas

    w = schedule.waypoints
    return [float(tas_from_eas(eas, 0.5 * (a.alt_amsl + b.alt_amsl)))
            for a, b in zip(w[:-1], w[1:], strict=True)]


def test_an_untimed_mission_is_flown_at_cruise_airspeed_from_where_the_aircraft_is(fleet):
    v = fleet.vehicles[0]
    assert v.params.set("AIRSPEED_CRUISE", 27.0) is None
    untimed = [it for it in fleet.missions[v.uav_id].items if it.command != CMD_DO_CHANGE_SPEED]
    v.on_mission_changed(0, untimed, 0.0)
    assert v.on_mission_start(0, 0, 0.0) == MAV_RESULT_ACCEPTED
    assert v.schedule.waypoints[0].seq == -1  # the path starts where the aircraft is
    assert v.schedule.waypoints[1].seq == 1  # item 0 is ArduPilot's home: never flown
    speeds = [w.groundspeed for w in v.schedule.waypoints[1:]]
    assert np.allclose(speeds, eas_legs(v.schedule, 27.0), atol=0.01)  # cruise is EAS, as ArduPlane's
    fleet.run(until=10.0)
    assert len(v.log.reached) >= 4
    for e in v.log.reached:  # on the acceptance radius (or a small miss past the line)
        p = next(p for p in v.nav if p.seq == e.seq)
        assert e.distance <= p.acceptance + 5.0, (e.seq, e.distance, p.acceptance)


def test_a_new_mission_in_auto_is_flown_on_from_the_current_item(fleet):
    v = fleet.vehicles[0]
    items = fleet.missions[v.uav_id].items
    v.on_mission_changed(0, items, 0.0)
    v.on_mission_start(0, 0, 0.0)
    fleet.run(until=5.0)
    current = v.mission_seq
    reached = len(v.log.reached)
    v.on_mission_changed(0, items, 0.0)
    assert v.mode == "AUTO" and v.mission_state == MISSION_STATE_ACTIVE and v.started
    assert v.mission_seq == current and v.autopilot.mode == "track"
    fleet.run(until=10.0)
    assert len(v.log.reached) > reached and v.mode == "AUTO"


def test_a_single_waypoint_mission_is_flown_to_then_complete(fleet):
    v = fleet.vehicles[0]
    home, first = [it for it in fleet.missions[v.uav_id].items if it.command == 16][:2]
    v.on_mission_changed(0, [home], 0.0)
    assert v.on_mission_start(0, 0, 0.0) == MAV_RESULT_DENIED  # only ArduPilot's home: nothing to fly
    v.on_mission_changed(0, [home, first], 0.0)
    assert v.on_mission_start(0, 0, 0.0) == MAV_RESULT_ACCEPTED
    assert [p.seq for p in v.nav] == [1]
    fleet.run(until=1.0)  # the waypoint is where the UAV starts: inside its acceptance radius
    assert [e.seq for e in v.log.reached] == [1]
    assert v.mission_state == MISSION_STATE_COMPLETE and v.autopilot.mode == "loiter"


def test_parameters_act_on_the_autopilot(fleet):
    v = fleet.vehicles[0]
    cfg = v.autopilot.cfg
    assert v.params["AIRSPEED_MIN"] == cfg.speed_min and v.params["AIRSPEED_MAX"] == cfg.speed_max
    assert v.params["ROLL_LIMIT_DEG"] == pytest.approx(np.degrees(cfg.bank_max))
    assert v.params.set("ROLL_LIMIT_DEG", 30.0) is None
    assert v.autopilot.cfg.bank_max == pytest.approx(np.radians(30.0))
    assert v.params.set("AIRSPEED_MAX", 35.0) is None and v.autopilot.cfg.speed_max == 35.0
    assert v.params.set("PTCH_LIM_MIN_DEG", -10.0) is None
    assert v.autopilot.cfg.pitch_min == pytest.approx(np.radians(-10.0))
    assert v.params.set("FENCE_ACTION", 3.0) is not None and v.params["FENCE_ACTION"] == 1.0
    assert v.params.set("MAV_SYSID", 7.0) is not None and v.params["MAV_SYSID"] == v.uav_id
    assert v.params.set("WP_LOITER_RAD", -200.0) is None  # LOITER now: the circle changes at once
    assert v.autopilot.loiter_radius == 200.0 and v.autopilot.loiter_direction == -1
    fleet.run(until=40.0)
    assert np.max(np.abs([s.phi for s in [v.sample]])) <= np.radians(30.0) + 0.05


def test_rtl_flies_home_and_circles_it_at_rtl_altitude(fleet):
    v = fleet.vehicles[0]
    assert v.params.set("RTL_ALTITUDE", 380.0) is None
    assert v.on_set_mode("RTL", 0.0) and v.mode == "RTL"
    assert v.autopilot.loiter_center == (0.0, 0.0) and v.autopilot.loiter_altitude == 380.0
    d0 = np.hypot(v.x, v.y)
    fleet.run(until=45.0)
    assert np.hypot(v.x, v.y) < d0 - 800.0  # turned and on its way home at ~30 m/s


def test_guided_reposition_and_speed_change(fleet):
    from rendezvous.mav.vehicle.endpoint import RepositionTarget

    v = fleet.vehicles[0]
    lat, lon, _ = v.frame.to_geodetic(v.x + 2000.0, v.y, v.h)
    target = RepositionTarget(lat, lon, None, radius=120.0, change_mode=False)
    assert v.on_reposition(target, 0.0) == MAV_RESULT_FAILED  # not GUIDED and no mode change asked
    assert v.on_reposition(RepositionTarget(lat, lon, None, radius=120.0), 0.0) == MAV_RESULT_ACCEPTED
    assert v.mode == "GUIDED" and v.autopilot.loiter_radius == 120.0
    assert v.on_change_speed(0, 99.0, 0.0) == MAV_RESULT_FAILED  # outside AIRSPEED_MIN..MAX
    assert v.on_change_speed(0, 24.0, 0.0) == MAV_RESULT_ACCEPTED and v.autopilot.loiter_speed == 24.0
    fleet.run(until=40.0)
    assert abs(v.sample.airspeed - 24.0) < 1.5
    assert np.hypot(v.x - v.target[0], v.y - v.target[1]) < 1200.0  # closing in on the point
    assert v.on_set_mode("LOITER", 0.0) and v.speed_cmd is None  # a mode change: back to cruise


def test_speed_change_in_auto_flies_on_at_that_speed(fleet):
    v = fleet.vehicles[0]
    untimed = [it for it in fleet.missions[v.uav_id].items if it.command != CMD_DO_CHANGE_SPEED]
    v.on_mission_changed(0, untimed, 0.0)
    v.on_mission_start(0, 0, 0.0)
    fleet.run(until=6.0)
    current = v.mission_seq
    assert v.on_change_speed(0, 25.0, 0.0) == MAV_RESULT_ACCEPTED
    assert v.mode == "AUTO" and v.mission_seq == current
    assert np.allclose([w.groundspeed for w in v.schedule.waypoints[1:]], eas_legs(v.schedule, 25.0))
    fleet.run(until=30.0)
    assert abs(v.sample.airspeed - 25.0) < 1.5


def test_an_enabled_fence_acts_on_a_breach(fleet):
    from rendezvous.mav.missions.fence import FenceCircle, circle_items

    v = fleet.vehicles[0]
    lat, lon, _ = v.frame.to_geodetic(v.x, v.y, 0.0)
    v.on_mission_changed(1, circle_items([FenceCircle(lat, lon, 300.0, False)]), 0.0)  # around it
    fleet.run(until=1.0)
    assert not v.fence_breached and v.mode == "LOITER"  # not enabled: nothing checked
    assert v.on_fence_enable(1, 0.0) == MAV_RESULT_ACCEPTED and v.params["FENCE_ENABLE"] == 1
    assert v.fence_breached and v.fence_breaches == 1 and v.mode == "RTL"  # FENCE_ACTION 1
    fence = v.fence_state(0.0)
    assert fence.present and fence.enabled and fence.breached


def test_a_far_first_waypoint_is_flown_towards_not_reported_reached(fleet):
    from rendezvous.mav.missions.items import MissionItem

    v = fleet.vehicles[0]
    home, first = [it for it in fleet.missions[v.uav_id].items if it.command == 16][:2]
    far = [home, MissionItem(seq=1, frame=6, command=16, x=-335000000, y=-1100000000, z=450.0),
           MissionItem(seq=2, frame=6, command=16, x=-336000000, y=-1100000000, z=450.0)]
    v.on_mission_changed(0, far, 0.0)  # 16,000 km away, untimed
    assert v.on_mission_start(0, 0, 0.0) == MAV_RESULT_ACCEPTED
    x0, y0 = v.x, v.y
    fleet.run(until=30.0)
    assert v.log.reached == [] and v.mission_seq == 1
    p = v.nav[0]
    towards = ((v.x - x0) * (p.x - x0) + (v.y - y0) * (p.y - y0)) / np.hypot(p.x - x0, p.y - y0)
    assert towards > 500.0  # flying towards it
