"""SITL vehicles with real MAVLink clients over UDP on 127.0.0.1: MAVSDK (MissionRaw) and our own
pymavlink client (rendezvous.mav.gcs.protocol) upload, download, start and watch MISSION_ITEM_REACHED; the
J3Cub flies a timed square mission on time.

Figures seen for the square (600 m side, legs at 27/31/26/30/28 m/s, +10 m on leg 2, calm air,
J3Cub at 50 Hz), time error / distance at the closest approach of each waypoint:
seq 1: 0.00 s / 0.0 m, 3: +0.05 s / 2.4 m, 5: +0.05 s / 0.2 m, 7: +0.02 s / 0.5 m,
9: -0.01 s / 1.4 m, 11: +0.01 s / 0.3 m (the test prints them; seq 0 is the vehicle's home, as
on ArduPilot).
"""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
from rendezvous.mav.gcs.protocol import MavlinkLink, PymavlinkSession
from rendezvous.mav.links import parse_link
from rendezvous.mav.missions.items import CMD_NAV_LOITER_UNLIM, CMD_NAV_WAYPOINT
from rendezvous.planner.scenario import load_scenario
from rendezvous.sim.fleet import FleetOptions
from rendezvous.sim.fleetproc import FleetProcess
from rendezvous.sim.localframe import LocalFrame


def one_uav(configs):
    sc = load_scenario(configs / "paper-v-j3cub.toml").first(1)
    return sc, (sc.origin.lat, sc.origin.lon, sc.origin.alt)


def nav_seqs(items):
    """The NAV items a vehicle flies and reports (item 0 is ArduPilot's home)."""
    return [it.seq for it in items[1:] if it.command in (CMD_NAV_WAYPOINT, CMD_NAV_LOITER_UNLIM)]


def closest_approach(log, uav: int, point: np.ndarray, t_sched: float, window: float = 8.0):
    """(time offset, 3D distance) of the closest approach to `point` near its scheduled time,
    interpolated between simulation steps."""
    p = log.track(uav)
    t = log.t
    sel = np.flatnonzero(np.abs(t - t_sched) <= window)
    d = np.linalg.norm(p[sel] - point, axis=1)
    j = sel[np.argmin(d)]
    if 0 < j < len(t) - 1:  # parabola through the three samples around the minimum
        d3 = np.linalg.norm(p[j - 1:j + 2] - point, axis=1) ** 2
        den = d3[0] - 2 * d3[1] + d3[2]
        off = 0.5 * (d3[0] - d3[2]) / den if den > 0 else 0.0
        off = max(-1.0, min(1.0, off))
        tmin = t[j] + off * (t[1] - t[0])
        dmin = math.sqrt(max(d3[1] - 0.25 * (d3[0] - d3[2]) * off, 0.0))
        return tmin - t_sched, dmin
    return t[j] - t_sched, float(np.linalg.norm(p[j] - point))


def test_mavsdk_missionraw_upload_download_start_and_items_reached(configs, square, timed_mission_items,
                                                                   mavsdk_autopilot):
    from mavsdk.plugins.mavlink_direct.mavlink_direct import MavlinkDirect
    from mavsdk.plugins.mission_raw.mission_raw import MissionItem as RawItem
    from mavsdk.plugins.mission_raw.mission_raw import MissionRaw

    sc, home = one_uav(configs)
    pts, times = square(sc.uavs[0].position, side=400.0, speeds=(28.0, 30.0, 26.0))
    items = timed_mission_items(pts, times, home)
    with FleetProcess(sc, FleetOptions(base_port=0, speed=None, hold=True, duration=times[-1] + 12.0),
                      max_wall=120.0) as fleet:
        (_, connection, system_id), = fleet.connections
        with mavsdk_autopilot(connection) as system:
            mission = MissionRaw(system)
            raw = [RawItem(it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1,
                           it.param2, it.param3, it.param4, it.x, it.y, it.z, it.mission_type)
                   for it in items]
            mission.upload_mission(raw)
            back = mission.download_mission()
            got = [(b.seq, b.frame, b.command, b.current, b.autocontinue, b.param1, b.param2,
                    b.param3, b.param4, b.x, b.y, b.z) for b in back]
            want = [(it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1,
                     it.param2, it.param3, it.param4, it.x, it.y, it.z) for it in items]
            assert got == want
            reached: list[int] = []
            direct = MavlinkDirect(system)
            direct.subscribe_message("MISSION_ITEM_REACHED",
                                     lambda msg, _: reached.append(json.loads(msg.fields_json)["seq"]))
            mission.start_mission()
            status = fleet.wait(60.0)
            assert status.started == (1,)
            deadline = time.monotonic() + 3.0
            while len(reached) < len(nav_seqs(items)) and time.monotonic() < deadline:
                time.sleep(0.05)
            assert reached == nav_seqs(items)  # every NAV item, once, in order


def test_pymavlink_client_flies_a_timed_square_on_time(configs, square, timed_mission_items, capsys):
    sc, home = one_uav(configs)
    pts, times = square(sc.uavs[0].position)
    items = timed_mission_items(pts, times, home)
    with FleetProcess(sc, FleetOptions(base_port=0, speed=None, hold=True, duration=times[-1] + 12.0),
                      max_wall=120.0) as fleet:
        (uav, connection, system_id), = fleet.connections
        with MavlinkLink(parse_link(connection)) as link:
            session = PymavlinkSession(link, system_id)
            info = session.connect(5.0)
            assert info.vehicle_type == 1 and info.armed  # a fixed wing, airborne
            session.upload(items)
            assert session.download() == items
            assert session.start("ardupilot") == 0  # DO_SET_MODE AUTO
            assert fleet.wait(60.0).phase == "done"
            reached = []
            while True:
                msg = session.channel.recv({"MISSION_ITEM_REACHED"}, 2.0)
                if msg is None:
                    break
                reached.append(int(msg.seq))
            assert reached == nav_seqs(items)
        log = fleet.flight_log()
    frame = LocalFrame(*home)
    waypoints = [it for it in items[1:] if it.command == CMD_NAV_WAYPOINT]
    rows = []
    for it, t_sched in zip(waypoints, times, strict=True):
        p = np.array(frame.to_local(it.lat, it.lon, home[2] + it.z))
        dt, dist = closest_approach(log, uav, p, t_sched)
        rows.append((it.seq, t_sched, dt, dist))
    with capsys.disabled():
        print("\nsquare mission: seq  scheduled_s  time_error_s  distance_m")
        for seq, ts, dt, dist in rows:
            print(f"                {seq:3d}  {ts:10.2f}  {dt:+11.3f}  {dist:9.2f}")
    for seq, _, dt, dist in rows:
        assert abs(dt) < 1.0, f"waypoint {seq}: {dt:+.2f} s from its scheduled time"
        assert dist < 15.0, f"waypoint {seq}: passed {dist:.1f} m from it"
    # the flight log samples at >= 10 Hz, with the contract columns
    assert log.sample_rate >= 10.0
    assert log.fields[:14] == ("t_s", "uav", "lat", "lon", "alt_m", "x_m", "y_m", "h_m", "speed_mps",
                               "course_rad", "gamma_rad", "roll_rad", "pitch_rad", "mission_seq")


@pytest.mark.parametrize("command", ["mission_start", "set_current_then_auto"])
def test_start_commands_and_modes(configs, square, timed_mission_items, command):
    """MISSION_START (generic/PX4 style) and DO_SET_MISSION_CURRENT + AUTO both start the path;
    HEARTBEAT reports AUTO (ArduPlane custom mode 10) and armed; MISSION_CURRENT follows."""
    sc, home = one_uav(configs)
    pts, times = square(sc.uavs[0].position, side=300.0, speeds=(30.0, 30.0))
    items = timed_mission_items(pts, times, home)
    with FleetProcess(sc, FleetOptions(base_port=0, speed=None, hold=True, duration=times[-1] + 5.0),
                      max_wall=120.0) as fleet:
        (_, connection, system_id), = fleet.connections
        with MavlinkLink(parse_link(connection)) as link:
            session = PymavlinkSession(link, system_id)
            hb = session.connect(5.0)
            assert hb.custom_mode == 12  # LOITER before any mission
            session.upload(items)
            if command == "mission_start":
                assert session.start("px4") == 0
            else:
                session.set_current(0)
                assert session.start("ardupilot") == 0
            assert fleet.wait(60.0).phase == "done"
            session.channel.wait_for(lambda: session.channel.latest["HEARTBEAT"].custom_mode == 10, 3.0)
            hb = session.channel.latest["HEARTBEAT"]
            assert hb.custom_mode == 10 and hb.base_mode & 128
            current = session.channel.latest["MISSION_CURRENT"]
            assert current.seq == nav_seqs(items)[-1]  # on the final loiter
            pos = session.channel.latest["GLOBAL_POSITION_INT"]
            assert abs(pos.relative_alt / 1000.0 - sc.uavs[0].position[2]) < 20.0
            for name in ("ATTITUDE", "VFR_HUD", "SYS_STATUS", "HOME_POSITION"):
                assert name in session.channel.latest, name
            home_msg = session.channel.latest["HOME_POSITION"]
            assert home_msg.latitude == round(home[0] * 1e7)
