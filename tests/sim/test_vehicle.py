"""The SITL vehicle's MAVLink hooks in-process: modes, pause and resume, arming, set current,
untimed missions, a new mission in flight."""

from __future__ import annotations

import numpy as np
import pytest
from rendezvous.mav.missions.build import build_missions
from rendezvous.mav.missions.items import CMD_DO_CHANGE_SPEED
from rendezvous.mav.vehicle.endpoint import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MISSION_STATE_ACTIVE,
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
    assert not v.on_set_mode("GUIDED", 0.0)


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


def test_an_untimed_mission_is_flown_at_the_current_speed(fleet):
    v = fleet.vehicles[0]
    untimed = [it for it in fleet.missions[v.uav_id].items if it.command != CMD_DO_CHANGE_SPEED]
    v.on_mission_changed(0, untimed, 0.0)
    assert v.on_mission_start(0, 0, 0.0) == MAV_RESULT_ACCEPTED
    speeds = [w.groundspeed for w in v.schedule.waypoints[1:]]
    assert np.allclose(speeds, 30.0, atol=0.01)
    fleet.run(until=10.0)
    assert len(v.log.reached) >= 4


def test_a_new_mission_in_flight_makes_it_loiter_until_started(fleet):
    v = fleet.vehicles[0]
    items = fleet.missions[v.uav_id].items
    v.on_mission_changed(0, items, 0.0)
    v.on_mission_start(0, 0, 0.0)
    fleet.run(until=5.0)
    v.on_mission_changed(0, items, 0.0)
    assert v.mode == "LOITER" and v.mission_state == MISSION_STATE_NOT_STARTED and not v.started
    assert v.autopilot.mode == "loiter"


def test_a_single_waypoint_mission_is_circled(fleet):
    v = fleet.vehicles[0]
    first = next(it for it in fleet.missions[v.uav_id].items if it.command == 16)
    v.on_mission_changed(0, [first], 0.0)
    assert v.on_mission_start(0, 0, 0.0) == MAV_RESULT_ACCEPTED
    assert v.reference is None and v.autopilot.mode == "loiter"
    assert v.autopilot.loiter_center == pytest.approx((v.nav[0].x, v.nav[0].y))
