"""PX4 fixed-wing mission requirements (rendezvous.mav.missions.px4): speed items clamped into the
FW_AIRSPD band, a landing pattern or the operator's MIS_TKO_LAND_REQ choice; and, with
$RENDEZVOUS_PX4, a real PX4 SITL that rejects our plain mission and accepts the adapted one."""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import pytest
from rendezvous.mav.missions.build import build_mission
from rendezvous.mav.missions.items import CMD_DO_CHANGE_SPEED, CMD_NAV_LOITER_UNLIM
from rendezvous.mav.missions.px4 import (
    CMD_DO_LAND_START,
    CMD_NAV_LAND,
    CMD_NAV_LOITER_TO_ALT,
    Px4Params,
    px4_mission,
)
from rendezvous.planner.assignment import assign
from rendezvous.planner.guess import guess_plan

from tests.sim.test_px4 import one_uav_scenario


@pytest.fixture(scope="module")
def plan():
    scenario = one_uav_scenario()
    return guess_plan(scenario, assign(scenario))


def test_speed_items_are_clamped_into_the_airspeed_band(plan):
    items = build_mission(plan, 1, autopilot="px4")
    speeds = [it.param2 for it in items if it.command == CMD_DO_CHANGE_SPEED]
    assert max(speeds) > 20.0  # the J3Cub plan flies 20..40 m/s
    m = px4_mission(items, Px4Params(takeoff_land_req=0))
    out = [it.param2 for it in m.items if it.command == CMD_DO_CHANGE_SPEED]
    assert len(out) == len(speeds) and all(10.0 <= v <= 20.0 for v in out)
    assert m.clamped == sum(1 for v in speeds if not 10.0 <= v <= 20.0) > 0
    assert m.largest_clamp == pytest.approx(max(max(speeds) - 20.0, 10.0 - min(speeds)), abs=1e-4)
    assert "FW_AIRSPD_MIN..MAX = 10..20 m/s" in m.notes[0]
    assert m.items[:1] == items[:1] and len(m.items) == len(items)  # nothing else changed
    wide = px4_mission(items, Px4Params(airspeed_min=5, airspeed_trim=25, airspeed_max=60,
                                        takeoff_land_req=0))
    assert wide.items == items and wide.notes == [] and wide.clamped == 0


def test_landing_pattern_after_the_loiter(plan):
    items = build_mission(plan, 1, autopilot="px4")
    p = Px4Params(takeoff_land_req=2, landing_angle=5.0)
    m = px4_mission(items, p, course=0.0)
    assert [it.command for it in m.items[-4:]] == [CMD_NAV_LOITER_UNLIM, CMD_DO_LAND_START,
                                                   CMD_NAV_LOITER_TO_ALT, CMD_NAV_LAND]
    assert [it.seq for it in m.items] == list(range(len(m.items)))
    loiter, _, down, land = m.items[-4:]
    assert (down.x, down.y, down.z) == (loiter.x, loiter.y, 30.0)
    north = (land.x - loiter.x) * 1e-7 * math.pi / 180 * 6378137.0
    expected = abs(loiter.param3) + 1.5 * 30 / math.tan(math.radians(5))
    assert land.y == loiter.y and north == pytest.approx(expected, rel=1e-3)
    assert land.z == 0.0 and m.param_changes == {}
    assert any("landing pattern appended" in n for n in m.notes)


def test_operator_choice_of_the_parameter(plan):
    items = build_mission(plan, 1, autopilot="px4")
    m = px4_mission(items, Px4Params(takeoff_land_req=2), landing="param")
    assert m.param_changes == {"MIS_TKO_LAND_REQ": 0}
    assert len(m.items) == len(items) and any("MIS_TKO_LAND_REQ = 0" in n for n in m.notes)
    for req in (1, 3):  # a takeoff is required too: only the parameter helps
        with pytest.raises(ValueError, match="takeoff"):
            px4_mission(items, Px4Params(takeoff_land_req=req))
        with pytest.raises(ValueError, match="takeoff"):
            px4_mission(items, Px4Params(takeoff_land_req=req), landing="pattern")
        assert px4_mission(items, Px4Params(takeoff_land_req=req), landing="param").param_changes
    for req in (0, 4):
        assert px4_mission(items, Px4Params(takeoff_land_req=req)).param_changes == {}
    with pytest.raises(ValueError, match="landing must be"):
        px4_mission(items, landing="runway")


def test_params_from_vehicle_values():
    p = Px4Params.from_values({"FW_AIRSPD_MIN": 9.0, "FW_AIRSPD_TRIM": 12.0, "FW_AIRSPD_MAX": 18.0,
                               "MIS_TKO_LAND_REQ": 2, "NAV_ACC_RAD": None})
    assert (p.airspeed_min, p.airspeed_trim, p.airspeed_max, p.takeoff_land_req) == (9.0, 12.0, 18.0, 2)
    assert p.acceptance_radius == 10.0
    with pytest.raises(ValueError, match="FW_AIRSPD"):
        Px4Params.from_values({"FW_AIRSPD_MIN": 20.0, "FW_AIRSPD_MAX": 10.0})


def _mission_state(control, expect: int, wait: float = 10.0) -> int:
    """MISSION_CURRENT.mission_state once PX4 has checked the new mission (1: no valid mission,
    2: valid, not started): `expect` as soon as it is reported, else what it is after `wait` s."""
    end = time.monotonic() + wait
    time.sleep(0.5)
    while time.monotonic() < end and control.snapshot().mission_state != expect:
        time.sleep(0.1)
    time.sleep(0.3)  # and it stays there
    return control.snapshot().mission_state


def test_real_px4_rejects_without_landing_and_accepts_pattern_or_parameter(plan, tmp_path, run_cli):
    from rendezvous.planner.plan_io import save_plan
    from rendezvous.sim.px4 import PX4_ENV, Px4Fleet

    runtime = os.environ.get(PX4_ENV)
    if not runtime or not Path(runtime).exists():
        pytest.skip(f"{PX4_ENV} is not set or missing (a PX4 px4_sitl_default build folder or a .tgz of it)")
    save_plan(plan, tmp_path / "plan.json")
    vehicles = tmp_path / "vehicles.toml"
    upload = ("upload", "--no-position-check", tmp_path / "plan.json", "--vehicles", vehicles, "--force",
              "--quiet")
    with Px4Fleet(plan.scenario, runtime, max_seconds=120) as fleet:
        fleet.write_vehicles(vehicles)
        control = fleet.controls[1]
        code, out, err = run_cli(*upload)  # our plain px4 mission: stored, verified ...
        assert code == 0, err
        assert _mission_state(control, 1) == 1  # ... but not valid for PX4 (MIS_TKO_LAND_REQ 2)
        t0 = time.monotonic()
        assert control.command(300, 0, 0) == 2  # MISSION_START denied
        denied = lambda: any("No valid mission" in t for t in control.texts_since(t0))  # noqa: E731
        deadline = time.monotonic() + 5.0  # its STATUSTEXT may come a little after the ack
        while not denied() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert denied()

        code, out, err = run_cli(*upload, "--px4-landing", "pattern")
        assert code == 0, err
        assert "landing pattern appended" in out
        assert "speed items clamped into FW_AIRSPD_MIN..MAX = 10..20" in out
        assert "1 missions uploaded and verified" in out
        assert _mission_state(control, 2) == 2  # valid, not started

        code, out, err = run_cli(*upload)
        assert code == 0 and _mission_state(control, 1) == 1
        code, out, err = run_cli(*upload, "--px4-landing", "param")  # the operator's other choice
        assert code == 0, err
        assert "UAV 1: set MIS_TKO_LAND_REQ = 0 on the vehicle\n" in out and "NOT" not in out
        assert control.param("MIS_TKO_LAND_REQ") == 0
        assert _mission_state(control, 2) == 2
