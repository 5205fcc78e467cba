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


def test_an_untimed_mission_is_flown_at_cruise_airspeed_from_where_the_aircraft_is(fleet):
    v = fleet.vehicles[0]
    assert v.params.set("AIRSPEED_CRUISE", 27.0) is None
    untimed = [it for it in fleet.missions[v.uav_id].items if it.command != CMD_DO_CHANGE_SPEED]
    v.on_mission_changed(0, untimed, 0.0)
    assert v.on_mission_start(0, 0, 0.0) == MAV_RESULT_ACCEPTED
    assert v.schedule.waypoints[0].seq == -1  # the path starts where the aircraft is
    assert v.schedule.waypoints[1].seq == 1  # item 0 is ArduPilot's home: never flown
    speeds = [w.groundspeed for w in v.schedule.waypoints[1:]]
    assert np.allclose(speeds, 27.0, atol=0.01)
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
