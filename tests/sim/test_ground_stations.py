"""The SITL fleet with real ground stations on 127.0.0.1: MAVProxy (its own process, driven through
its command line), MAVSDK's telemetry plugin, and QGroundControl's initial connection sequence
replayed message by message (its order read from QGroundControl's InitialConnectStateMachine:
autopilot version, protocol version, component information, parameters, mission, fence, rally).
A mission uploaded during an AUTO flight is taken over without leaving AUTO."""

from __future__ import annotations

import os
import queue
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rendezvous.mav.gcs.protocol import MavlinkLink, PymavlinkSession
from rendezvous.mav.links import open_mavlink, parse_link
from rendezvous.mav.missions.fence import fence_items
from rendezvous.mav.missions.formats import wpl_text
from rendezvous.mav.missions.items import MissionItem
from rendezvous.planner.scenario import load_scenario
from rendezvous.sim.fleet import FleetOptions, autopilot_config
from rendezvous.sim.fleetproc import FleetProcess
from rendezvous.sim.parameters import sitl_parameters

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")


def one_uav(configs):
    sc = load_scenario(configs / "paper-v-j3cub.toml").first(1)
    return sc, (sc.origin.lat, sc.origin.lon, sc.origin.alt)


class MavproxyConsole:
    """mavproxy.py on a pipe: commands in, its printed lines collected by a thread."""

    def __init__(self, master: str, cwd: Path, system_id: int) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, str(MAVPROXY), f"--master={master}", "--target-system", str(system_id),
             "--nowait", "--default-modules=mode,param,wp,fence,rally,cmdlong,misc,link"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=cwd,
            env={**os.environ, "MAVLINK20": "1"})
        self.lines: list[str] = []
        self._new: queue.Queue[str] = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))
            self._new.put(line)

    def send(self, command: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout: float = 20.0, since: int = 0) -> re.Match[str]:
        """The first printed line from index `since` on matching `pattern` (waits for it)."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        i = since
        while True:
            while i < len(self.lines):
                m = rx.search(self.lines[i])
                if m:
                    return m
                i += 1
            left = deadline - time.monotonic()
            if left <= 0:
                tail = "\n".join(self.lines[-40:])
                raise AssertionError(f"MAVProxy never printed /{pattern}/; last lines:\n{tail}")
            try:
                self._new.get(timeout=min(left, 0.2))
            except queue.Empty:
                pass

    def run(self, command: str, pattern: str, timeout: float = 20.0) -> re.Match[str]:
        since = len(self.lines)
        self.send(command)
        return self.expect(pattern, timeout, since)

    def eventually(self, command: str, pattern: str, timeout: float = 20.0, every: float = 2.0
                   ) -> re.Match[str]:
        """Repeat `command` until a line printed after it matches `pattern`."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                return self.run(command, pattern, min(every, max(deadline - time.monotonic(), 0.1)))
            except AssertionError:
                if time.monotonic() > deadline:
                    raise

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.send("module unload map")
                self.proc.stdin.close()  # type: ignore[union-attr]
            except (OSError, ValueError):
                pass
            self.proc.terminate()
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


@pytest.mark.skipif(not MAVPROXY.exists(), reason="mavproxy.py is not installed (pip install '.[test]')")
def test_mavproxy_parameters_missions_modes_and_fence(configs, square, timed_mission_items, tmp_path):
    sc, home = one_uav(configs)
    pts, times = square(sc.uavs[0].position, side=600.0, speeds=(30.0, 30.0, 30.0))
    items = timed_mission_items(pts, times, home)
    (tmp_path / "mission.txt").write_text(wpl_text(items))
    fence = fence_items(sc)
    assert fence, "the scenario has obstacles: exclusion circles"
    (tmp_path / "fence.txt").write_text(wpl_text(fence))
    count = len(sitl_parameters(autopilot_config(sc), 1))
    with FleetProcess(sc, FleetOptions(base_port=0, speed=4.0, hold=False, duration=900.0),
                      max_wall=150.0) as fleet:
        (_, connection, system_id), = fleet.connections
        mp = MavproxyConsole(connection, tmp_path, system_id)
        try:
            mp.expect(rf"Received {count} parameters", 30.0)  # MAVProxy fetches them all on connect
            mp.expect(r"^LOITER> |Mode LOITER")
            mp.send("param set WP_RADIUS 42")
            mp.eventually("param fetch WP_RADIUS", r"WP_RADIUS = 42")  # read back from the vehicle
            mp.run("param show WP_RADIUS", r"WP_RADIUS\s+42")
            mp.send("param set SYSID_THISMAV 9")
            mp.expect(r"SYSID_THISMAV is read-only")  # the vehicle's STATUSTEXT
            mp.eventually("param fetch SYSID_THISMAV", r"SYSID_THISMAV = 1\b")  # refused: unchanged
            mp.run("wp load mission.txt", rf"Sent all {len(items)} waypoints")
            mp.run("wp list", rf"Requesting {len(items)} waypoints")
            mp.expect(rf"Saved {len(items)} waypoints")  # every item downloaded
            mp.expect(r"^16 0 {:.10f} {:.10f} {:.6f}".format(*home).replace(".", r"\."))  # item 0: home
            mp.run("fence load fence.txt", rf"Sent all {len(fence)} fence items")
            mp.run("fence list", rf"Requesting {len(fence)} fence items")
            mp.expect(rf"Saved {len(fence)} fence items")
            mp.run("fence enable", r"fence enabled|FENCE_ENABLE|ACCEPTED", 20.0)
            mp.run("rally list", r"Requesting 0 rally")
            for mode in ("AUTO", "LOITER", "RTL", "GUIDED", "AUTO"):
                mp.run(f"mode {mode}", rf"Mode {mode}|^{mode}> ", 20.0)
            m = mp.run("status HEARTBEAT", r"HEARTBEAT \{.*custom_mode : (\d+)")
            assert int(m.group(1)) == 10  # AUTO
            mp.run("mode GUIDED", r"Mode GUIDED")
            lat, lon = home[0] + 0.01, home[1] + 0.01
            mp.run(f"guided {lat:.6f} {lon:.6f} 300", r"Guided|MISSION_ACK|ACCEPTED")
            time.sleep(2.0)
            mp.run("mode FBWA", r"DENIED|Mode FBWA not available")
            text = "\n".join(mp.lines)
            assert "fence breach" not in text, text[-3000:]
            assert "Got COMMAND_ACK: DO_SET_MODE: ACCEPTED" in text
        finally:
            mp.close()


def test_mavsdk_telemetry_sees_in_air_gps_fix_and_the_mode_change(configs, square, timed_mission_items,
                                                                   mavsdk_autopilot):
    from mavsdk.plugins.mission_raw.mission_raw import MissionItem as RawItem
    from mavsdk.plugins.mission_raw.mission_raw import MissionRaw
    from mavsdk.plugins.telemetry.telemetry import Telemetry

    sc, home = one_uav(configs)
    pts, times = square(sc.uavs[0].position, side=600.0, speeds=(30.0, 30.0, 30.0))
    items = timed_mission_items(pts, times, home)
    with FleetProcess(sc, FleetOptions(base_port=0, speed=4.0, hold=False, duration=900.0),
                      max_wall=120.0) as fleet:
        (_, connection, _), = fleet.connections
        with mavsdk_autopilot(connection) as system:
            telemetry = Telemetry(system)
            modes: list[str] = []
            telemetry.subscribe_flight_mode(lambda mode, _: modes.append(repr(mode)))
            deadline = time.monotonic() + 15.0
            while time.monotonic() < deadline and not (telemetry.in_air() and telemetry.armed()):
                time.sleep(0.2)
            assert telemetry.in_air(), "MAVSDK: not in air"  # EXTENDED_SYS_STATE
            assert telemetry.armed()
            gps = telemetry.gps_info()
            assert "FIX_3D" in repr(gps.fix_type) and gps.num_satellites >= 6  # GPS_RAW_INT
            health = telemetry.health()
            assert health.is_global_position_ok and health.is_home_position_ok, health
            assert health.is_armable  # SYS_STATUS pre-arm check bit
            MissionRaw(system).upload_mission([
                RawItem(it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1, it.param2,
                        it.param3, it.param4, it.x, it.y, it.z, it.mission_type) for it in items])
            MissionRaw(system).start_mission()
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline and not any("MISSION" in m.upper() for m in modes):
                time.sleep(0.1)
            assert any("MISSION" in m.upper() for m in modes), modes  # AUTO is MAVSDK's MISSION
            assert telemetry.in_air()


def _rally_items(home):
    return [MissionItem(seq=0, frame=6, command=mavlink2.MAV_CMD_NAV_RALLY_POINT, x=round(home[0] * 1e7),
                        y=round((home[1] + 0.01) * 1e7), z=150.0, mission_type=2)]


def test_qgroundcontrol_initial_connection_sequence_gets_every_answer(configs, square, timed_mission_items):
    """QGroundControl's order (InitialConnectStateMachine): AUTOPILOT_VERSION by REQUEST_MESSAGE, the
    protocol version, component information, the full parameter list, then mission, fence and rally
    downloads; for ArduPilot it also asks for its stream rates (REQUEST_DATA_STREAM)."""
    sc, home = one_uav(configs)
    pts, times = square(sc.uavs[0].position, side=400.0, speeds=(30.0, 30.0))
    items = timed_mission_items(pts, times, home)
    fence = fence_items(sc)
    rally = _rally_items(home)
    count = len(sitl_parameters(autopilot_config(sc), 1))
    with FleetProcess(sc, FleetOptions(base_port=0, speed=None, hold=True, duration=10.0),
                      max_wall=90.0) as fleet:
        (_, connection, system_id), = fleet.connections
        with MavlinkLink(parse_link(connection)) as setup:  # another ground station loads the vehicle
            s = PymavlinkSession(setup, system_id)
            s.connect(5.0)
            s.upload(items)
            s.upload(fence, mission_type=1)
            s.upload(rally, mission_type=2)
        conn = open_mavlink(parse_link(connection))  # QGroundControl: system 255, component 190
        try:
            gcs_heartbeat = (mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            conn.mav.heartbeat_send(*gcs_heartbeat)
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=5.0)
            assert hb is not None and hb.autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
            assert hb.type == mavlink2.MAV_TYPE_FIXED_WING

            def wait(kind, timeout=3.0, match=None):
                deadline = time.monotonic() + timeout
                while time.monotonic() < deadline:
                    left = max(deadline - time.monotonic(), 0.01)
                    m = conn.recv_match(type=kind, blocking=True, timeout=left)
                    if m is not None and (match is None or match(m)):
                        return m
                return None

            def request(command, *params):
                p = list(params) + [0.0] * (7 - len(params))
                conn.mav.command_long_send(system_id, 1, command, 0, *p)
                ack = wait("COMMAND_ACK", 3.0, lambda m: m.command == command)
                assert ack is not None, f"no COMMAND_ACK for {command}"
                return ack.result

            def download(mission_type):
                conn.mav.mission_request_list_send(system_id, 1, mission_type)
                count = wait("MISSION_COUNT", 3.0, lambda m: m.mission_type == mission_type)
                assert count is not None, f"no MISSION_COUNT for type {mission_type}"
                out = []
                for seq in range(count.count):
                    conn.mav.mission_request_int_send(system_id, 1, seq, mission_type)
                    item = wait("MISSION_ITEM_INT", 3.0, lambda m, q=seq: m.seq == q)
                    assert item is not None, f"no MISSION_ITEM_INT {seq} of type {mission_type}"
                    out.append(item)
                conn.mav.mission_ack_send(system_id, 1, 0, mission_type)
                return out

            assert request(mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
            version = wait("AUTOPILOT_VERSION")
            assert version is not None
            caps = version.capabilities
            for cap in (mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
                        mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
                        mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE,
                        mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY,
                        mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST):
                assert caps & cap, cap
            assert version.flight_sw_version >> 16 == 0x0407  # ArduPlane 4.7
            # ArduPilot answers these two, refusing: QGroundControl then goes on
            assert request(mavlink2.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1) == mavlink2.MAV_RESULT_UNSUPPORTED
            component_metadata = 397  # COMPONENT_METADATA (not in pymavlink's ArduPilot dialect)
            assert request(mavlink2.MAV_CMD_REQUEST_MESSAGE,
                           component_metadata) == mavlink2.MAV_RESULT_UNSUPPORTED
            # the full parameter list
            conn.mav.param_request_list_send(system_id, 1)
            seen = {}
            deadline = time.monotonic() + 5.0
            while len(seen) < count and time.monotonic() < deadline:
                m = wait("PARAM_VALUE", 1.0)
                if m is not None:
                    assert m.param_count == count
                    seen[m.param_index] = m.param_id
            assert sorted(seen) == list(range(count))
            assert {"AIRSPEED_CRUISE", "AIRSPEED_MIN", "AIRSPEED_MAX", "WP_RADIUS", "WP_LOITER_RAD",
                    "FENCE_ENABLE", "FENCE_ACTION", "ROLL_LIMIT_DEG", "PTCH_LIM_MAX_DEG", "PTCH_LIM_MIN_DEG",
                    "SYSID_THISMAV", "MAV_SYSID"} <= set(seen.values())
            # mission (item 0: the vehicle's own home), fence, rally
            got = download(0)
            assert len(got) == len(items)
            assert [(g.command, g.x, g.y) for g in got[1:]] == [(it.command, it.x, it.y) for it in items[1:]]
            assert (got[0].x, got[0].y) == (round(home[0] * 1e7), round(home[1] * 1e7))
            assert [(f.command, f.x, f.y) for f in download(1)] == [(f.command, f.x, f.y) for f in fence]
            assert [(r.command, r.x, r.y) for r in download(2)] == [(r.command, r.x, r.y) for r in rally]
            # ArduPilot stream rates, as QGroundControl sets them (EXTRA1: ATTITUDE at 10 Hz)
            conn.mav.request_data_stream_send(system_id, 1, mavlink2.MAV_DATA_STREAM_EXTRA1, 10, 1)
            time.sleep(0.3)
            # the rate on the vehicle's own clock (time_boot_ms), so that a loaded machine that
            # delivers late does not count as a slow stream; the default is 2 Hz
            stamps: list[int] = []
            t0 = time.monotonic()
            while len(stamps) < 15 and time.monotonic() - t0 < 10.0:
                m = wait("ATTITUDE", 0.5)
                if m is not None:
                    stamps.append(m.time_boot_ms)
            assert len(stamps) >= 15, f"{len(stamps)} ATTITUDE in 10 s after asking for 10 Hz"
            rate = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1000.0)
            assert rate >= 7.0, f"ATTITUDE at {rate:.1f} Hz of vehicle time after asking for 10 Hz"
            for name in ("GPS_RAW_INT", "EXTENDED_SYS_STATE", "SYSTEM_TIME", "HOME_POSITION"):
                assert wait(name, 6.0) is not None, name  # 0.2 Hz and up
            status = wait("SYS_STATUS", 3.0)
            fence_bit = mavlink2.MAV_SYS_STATUS_GEOFENCE
            assert status.onboard_control_sensors_present & fence_bit  # a fence is loaded
            assert status.onboard_control_sensors_health & fence_bit  # and not breached
        finally:
            conn.close()


def test_a_mission_uploaded_in_auto_is_taken_over_without_leaving_auto(configs, square, timed_mission_items):
    sc, home = one_uav(configs)
    pts, times = square(sc.uavs[0].position, side=500.0, speeds=(30.0, 30.0, 30.0, 30.0))
    first = timed_mission_items(pts, times, home)
    pts2, times2 = square(sc.uavs[0].position, side=500.0, speeds=(26.0, 28.0, 30.0, 32.0))
    second = timed_mission_items(pts2, times2, home)
    wps = [it.seq for it in second if it.command == mavlink2.MAV_CMD_NAV_WAYPOINT][1:]
    with FleetProcess(sc, FleetOptions(base_port=0, speed=8.0, hold=False, duration=900.0),
                      max_wall=120.0) as fleet:
        (_, connection, system_id), = fleet.connections
        with MavlinkLink(parse_link(connection)) as link:
            session = PymavlinkSession(link, system_id)
            session.connect(5.0)
            session.upload(first)
            assert session.start("ardupilot") == 0
            ch = session.channel
            assert ch.wait_for(lambda: ch.latest["HEARTBEAT"].custom_mode == 10, 5.0)  # AUTO
            assert ch.wait_for(lambda: ch.latest["MISSION_CURRENT"].seq >= 5, 60.0), (
                str(ch.latest["MISSION_CURRENT"]), fleet.status(), list(ch.statustexts))  # two waypoints on
            modes: list[int] = []
            link_seen = threading.Event()

            def watch() -> None:  # the vehicle's mode in every HEARTBEAT from the upload on
                last = None
                while not link_seen.is_set():
                    m = ch.latest.get("HEARTBEAT")
                    if m is not None and m is not last:
                        modes.append(int(m.custom_mode))
                        last = m
                    time.sleep(0.02)

            watcher = threading.Thread(target=watch, daemon=True)
            watcher.start()
            before = ch.latest["MISSION_CURRENT"].seq
            session.upload(second)  # while flying AUTO
            assert ch.wait_for(lambda: ch.latest["MISSION_CURRENT"].total == len(second), 5.0)
            assert ch.latest["MISSION_CURRENT"].seq >= before  # flown on from the current item
            target = wps[-1]  # the last waypoint before the loiter
            ch.clear({"MISSION_ITEM_REACHED"})
            session.set_current(target)
            assert ch.wait_for(lambda: ch.latest["MISSION_CURRENT"].seq == target, 5.0)
            reached = ch.recv({"MISSION_ITEM_REACHED"}, 60.0)
            assert reached is not None and reached.seq == target  # the flight carries on from there
            link_seen.set()
            watcher.join(2.0)
            assert modes and set(modes) == {10}, modes  # AUTO all along
