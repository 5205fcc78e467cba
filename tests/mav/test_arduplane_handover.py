"""A new mission handed to a real ArduPlane SITL in flight (binary from $RENDEZVOUS_ARDUPLANE):
the upload client uploads and verifies it while the aircraft flies its old mission in AUTO, then
switches it to the hand-over item (`UploadJob.switch_to`); the aircraft never leaves AUTO, flies
to that item of the new mission; ArduPlane refuses a MISSION_START that names a first item, which
is why the hand-over sets the current item instead."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from rendezvous.mav.dialect import MAV_CMD_MISSION_START, MAV_RESULT_DENIED
from rendezvous.mav.gcs.protocol import MavlinkLink, PymavlinkSession
from rendezvous.mav.gcs.upload import Missions, UploadJob, upload_all
from rendezvous.mav.gcs.vehicles import Vehicle
from rendezvous.mav.links import parse_link
from rendezvous.mav.missions.geodesy import geodetic_to_local, local_to_geodetic
from rendezvous.mav.missions.items import CMD_NAV_WAYPOINT, FRAME_GLOBAL_INT, MissionItem
from rendezvous.planner.scenario import load_scenario
from rendezvous.sim.arduplane import find_arduplane, why_no_arduplane
from rendezvous.sim.arduplane_fleet import MODE_AUTO, ArduPlaneFleet, ArduPlaneFleetOptions

BINARY = find_arduplane()
pytestmark = pytest.mark.skipif(BINARY is None, reason=f"no ArduPlane SITL: {why_no_arduplane()}")
ROOT = Path(__file__).resolve().parents[2]
SPEEDUP = 10.0


def waypoints(points: list[tuple[float, float]], h: float, origin: object) -> list[MissionItem]:
    """Item 0 (ArduPilot's home, overwritten) and a NAV_WAYPOINT at each local (x, y) at altitude h."""
    items = [MissionItem(seq=0, frame=FRAME_GLOBAL_INT, command=CMD_NAV_WAYPOINT)]
    for x, y in points:
        lat, lon, alt = (float(v) for v in local_to_geodetic(x, y, h, origin))
        items.append(MissionItem(seq=len(items), frame=FRAME_GLOBAL_INT, command=CMD_NAV_WAYPOINT,
                                 x=round(lat * 1e7), y=round(lon * 1e7), z=alt))
    return items


@contextmanager
def holding_arduplane(scenario: object) -> Iterator[tuple[Vehicle, MavlinkLink, int]]:
    """One ArduPlane SITL of `scenario`, started and holding in its loiter: (vehicle, our link to
    it, its system id); the link is closed and the SITL stopped afterwards."""
    with ArduPlaneFleet(scenario, ArduPlaneFleetOptions(binary=BINARY, speedup=SPEEDUP)) as fleet:
        fleet.start()
        fleet.wait_holding(300.0)
        uav, conn, sysid = fleet.connections[0]
        vehicle = Vehicle(uav=uav, connection=conn, link=parse_link(conn), system_id=sysid)
        link = MavlinkLink(vehicle.link)
        try:
            yield vehicle, link, sysid
        finally:
            link.close()


def test_arduplane_takes_a_new_mission_in_flight_at_the_hand_over_item():
    scenario = load_scenario(ROOT / "configs" / "paper-v-arduplane.toml").first(1)
    x0, y0, h0 = (float(v) for v in scenario.uavs[0].position[:3])
    old = waypoints([(x0 + 500.0 * k, y0) for k in range(1, 8)], h0, scenario.origin)
    new = waypoints([(x0 + 500.0 * k, y0 + 1500.0) for k in range(1, 8)], h0, scenario.origin)
    seq = 4  # the hand-over item of the new mission
    target = (x0 + 2000.0, y0 + 1500.0)
    with holding_arduplane(scenario) as (vehicle, link, sysid):
        seen: list[tuple[float, str, int]] = []  # (our time, kind, mode or current item)

        def tap(msg: object) -> None:
            kind = msg.get_type()
            if kind == "HEARTBEAT" and msg.type == 1:  # the aircraft's own (fixed wing)
                seen.append((time.monotonic(), kind, int(msg.custom_mode)))
            elif kind == "MISSION_CURRENT":
                seen.append((time.monotonic(), kind, int(msg.seq)))

        s = PymavlinkSession(link, sysid)
        s.channel.taps.append(tap)
        s.connect(10.0)
        links = {vehicle.link.key: link}
        # the old mission, started in AUTO from the loiter
        r = upload_all([UploadJob(vehicle, lambda _ap: Missions(old))], start=True, links=links)[0]
        assert r.ok, r.error
        assert s.channel.wait_for(lambda: getattr(s.channel.latest.get("MISSION_CURRENT"), "seq", 0) >= 2,
                                  120.0 / SPEEDUP + 10.0), "the old mission did not get to its item 2"
        t_handover = time.monotonic()
        r = upload_all([UploadJob(vehicle, lambda _ap: Missions(new), switch_to=seq)], links=links)[0]
        assert r.ok, r.error
        assert r.verified and r.extra["switched_to"] == seq
        current = lambda: getattr(s.channel.latest.get("MISSION_CURRENT"), "seq", 0)  # noqa: E731
        assert s.channel.wait_for(lambda: current() == seq, 2.0), "not switched to the hand-over item"

        def distance() -> float:
            m = s.channel.latest["GLOBAL_POSITION_INT"]
            x, y, _ = geodetic_to_local(m.lat / 1e7, m.lon / 1e7, m.alt / 1e3, scenario.origin)
            return math.hypot(float(x) - target[0], float(y) - target[1])

        def boot_s() -> float:
            return s.channel.latest["GLOBAL_POSITION_INT"].time_boot_ms / 1000.0

        d0, b0 = distance(), boot_s()
        # 15 s of flight on the vehicle's clock (a loaded machine runs the SITL slower than SPEEDUP)
        assert s.channel.wait_for(lambda: boot_s() >= b0 + 15.0, 60.0), "the vehicle's clock stopped"
        d1 = distance()
        assert d0 - d1 > 200.0, f"not flying to the hand-over item: {d0:.0f} m -> {d1:.0f} m"
        assert getattr(s.channel.latest.get("MISSION_CURRENT"), "seq", None) == seq
        # ArduPlane's MISSION_START with a first item: refused (it supports none), the current
        # item kept
        assert s.client.command(MAV_CMD_MISSION_START, 2, 2) == MAV_RESULT_DENIED
        time.sleep(2.0)
        assert s.channel.latest["MISSION_CURRENT"].seq == seq
        modes = {m for t, kind, m in seen if kind == "HEARTBEAT" and t >= t_handover}
        assert modes == {MODE_AUTO}, f"left AUTO during the hand-over: modes {sorted(modes)}"
        items = [c for t, kind, c in seen if kind == "MISSION_CURRENT" and t >= t_handover]
        assert items and set(items) <= {2, 3, seq}, items  # no detour through other items


def switched_north(shifted: int, switch_to: int) -> tuple[np.ndarray, list[tuple[float, float]],
                                                         tuple[float, float]]:
    """One ArduPlane flying north through items 500 m apart, switched 100-400 m short of item 3
    (the item it is flying to) to item `switch_to` of the same mission with item `shifted` moved
    20 m east (acceptance radius 10 m): (its position at the switch, the new mission's points,
    its position when it moved on from `switch_to`)."""
    scenario = load_scenario(ROOT / "configs" / "paper-v-arduplane.toml").first(1)
    x0, y0, h0 = (float(v) for v in scenario.uavs[0].position[:3])
    north = [(x0 + 500.0 * k, y0) for k in range(1, 8)]
    moved = list(north)
    moved[shifted - 1] = (north[shifted - 1][0], north[shifted - 1][1] + 20.0)

    def mission(points: list[tuple[float, float]]) -> list[MissionItem]:
        return [replace(it, param2=10.0) if k else it
                for k, it in enumerate(waypoints(points, h0, scenario.origin))]

    with holding_arduplane(scenario) as (vehicle, link, sysid):
        s = PymavlinkSession(link, sysid)
        s.connect(10.0)
        links = {vehicle.link.key: link}

        def here() -> tuple[float, float]:
            m = s.channel.latest["GLOBAL_POSITION_INT"]
            x, y, _ = geodetic_to_local(m.lat / 1e7, m.lon / 1e7, m.alt / 1e3, scenario.origin)
            return float(x), float(y)

        current = lambda: getattr(s.channel.latest.get("MISSION_CURRENT"), "seq", 0)  # noqa: E731
        r = upload_all([UploadJob(vehicle, lambda _ap: Missions(mission(north)))], start=True,
                       links=links)[0]
        assert r.ok, r.error
        # on its way to item 3, lined up on the leg from item 2, 400 m short of item 3; the
        # upload and the switch take a few hundred ms, in which it flies on (about 270 m a
        # second of ours at SPEEDUP 10)
        assert s.channel.wait_for(
            lambda: current() == 3 and here()[0] > north[2][0] - 400.0, 300.0 / SPEEDUP + 20.0)
        r = upload_all([UploadJob(vehicle, lambda _ap: Missions(mission(moved)), switch_to=switch_to)],
                       links=links)[0]
        assert r.ok and r.extra["switched_to"] == switch_to, r.error
        p = np.array(here())  # where it was switched
        assert 100.0 < north[2][0] - p[0] < 400.0, f"switched {north[2][0] - p[0]:.0f} m short of item 3"
        assert s.channel.wait_for(lambda: current() == switch_to + 1, 100.0 / SPEEDUP + 5.0), \
            "never moved on"
        return p, moved, here()


def test_arduplane_passes_a_waypoint_short_when_its_new_leg_runs_across_the_way():
    """The geometry `clean_switch` refuses, on the real vehicle: flying north to item 3, the
    aircraft is switched to a new item 3 moved 20 m east. ArduPlane starts the leg at the old
    item 3, so the new one's finish line runs north-south, along the aircraft's way: turning onto
    the leg, the aircraft crosses it and moves on to item 4 far outside the 10 m acceptance
    radius. The item after it (item 4, straight ahead) is a clean switch."""
    from rendezvous.workflows.live_replan import clean_switch

    p, moved, (x, y) = switched_north(3, 3)
    old_target = np.array([moved[2][0], moved[2][1] - 20.0])
    assert not clean_switch(p, old_target, np.array(moved[2]), 10.0)
    assert clean_switch(p, old_target, np.array(moved[3]), 10.0)
    short = math.hypot(x - moved[2][0], y - moved[2][1])
    print(f"switched {math.hypot(*(p - np.array(moved[2]))):.0f} m from the new item 3, "
          f"moved on {short:.0f} m from it")
    assert short > 30.0, f"moved on {short:.0f} m from item 3: within reach of its radius"


def test_arduplane_flies_a_clean_switch_to_its_waypoint():
    """What `clean_switch` accepts, on the real vehicle: switched from the leg to item 3 to a new
    item 4 moved 20 m east (its leg from the old item 3 runs within a few degrees of the
    aircraft's way), the aircraft flies to it and moves on near the point."""
    from rendezvous.workflows.live_replan import clean_switch

    p, moved, (x, y) = switched_north(4, 4)
    assert clean_switch(p, np.array(moved[2]), np.array(moved[3]), 10.0)
    short = math.hypot(x - moved[3][0], y - moved[3][1])
    print(f"switched {math.hypot(*(p - np.array(moved[3]))):.0f} m from the new item 4, "
          f"moved on {short:.0f} m from it")
    assert short <= 30.0, f"moved on {short:.0f} m from item 4"
