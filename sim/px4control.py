"""A control link to one PX4 SITL instance: heartbeats, state, parameters, commands with their acks.

Used by the PX4 fleet (rendezvous.sim.px4) on each instance's onboard link to take off, hold and
keep a ground station heard (PX4 counts a link without GCS HEARTBEATs as lost). A reader thread
keeps the latest position, airspeed, mode, mission progress and status texts; `command` waits for
the COMMAND_ACK of its command. PX4 sends integer parameters bytewise in the float field
(`param` decodes them, rendezvous.mav.gcs.px4params).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink import mavutil
from rendezvous.mav.gcs.px4params import decode_param, encode_param

MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAV_RESULT_ACCEPTED = 0
# PX4 custom_mode: main mode in byte 2, sub mode in byte 3
PX4_MAIN_AUTO = 4
PX4_AUTO_SUB = {2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND"}


def px4_mode(custom_mode: int) -> str:
    """PX4's flight mode name from HEARTBEAT.custom_mode (AUTO sub modes spelt out)."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    names = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED"}
    if main == PX4_MAIN_AUTO:
        return "AUTO." + PX4_AUTO_SUB.get(sub, str(sub))
    return names.get(main, f"MODE{main}.{sub}")


@dataclass
class Px4State:
    t: float = 0.0  # monotonic time of the last position
    lat: float = math.nan
    lon: float = math.nan
    alt: float = math.nan  # AMSL m
    relative_alt: float = math.nan  # m above home
    vn: float = 0.0
    ve: float = 0.0
    airspeed: float = math.nan
    groundspeed: float = math.nan
    mode: str = ""
    armed: bool = False
    mission_seq: int = -1
    mission_state: int = 0
    texts: list[tuple[float, str]] = field(default_factory=list)


class Px4Control:
    """A pymavlink link to one PX4 (system `system_id`, component 1); a context manager."""

    def __init__(self, connection: str, system_id: int, heartbeat_hz: float = 1.0,
                 on_message: Callable[[Any], None] | None = None) -> None:
        self.system_id = system_id
        # ardupilotmega (a superset of common): the dialect is process-wide, and the rest uses it
        self.master = mavutil.mavlink_connection(connection, source_system=245, source_component=190,
                                                 dialect="ardupilotmega")
        self.state = Px4State()
        self.on_message = on_message
        self._lock = threading.Lock()
        self._acks: dict[int, int] = {}
        self._params: dict[str, float | int] = {}
        self._heard = threading.Event()
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._beat = threading.Thread(target=self._heartbeats, args=(heartbeat_hz,), daemon=True)
        self._reader.start()
        self._beat.start()

    # -- threads -------------------------------------------------------------------------------
    def _heartbeats(self, hz: float) -> None:
        while not self._stop.wait(1.0 / hz):
            if self.master.mav is not None and self._heard.is_set():
                try:
                    self.master.mav.heartbeat_send(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, 0)
                except OSError:
                    pass

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.master.recv_match(blocking=True, timeout=0.2)
            except (OSError, ValueError):
                if self._stop.is_set():
                    return
                continue
            if msg is None or msg.get_srcSystem() != self.system_id:
                continue
            self._handle(msg)

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        s = self.state
        with self._lock:
            if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
                s.mode = px4_mode(msg.custom_mode)
                s.armed = bool(msg.base_mode & 128)
                self._heard.set()
            elif kind == "GLOBAL_POSITION_INT":
                s.t = time.monotonic()
                s.lat, s.lon, s.alt = msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1e3
                s.relative_alt = msg.relative_alt / 1e3
                s.vn, s.ve = msg.vx / 100.0, msg.vy / 100.0
            elif kind == "VFR_HUD":
                s.airspeed, s.groundspeed = float(msg.airspeed), float(msg.groundspeed)
            elif kind == "MISSION_CURRENT":
                s.mission_seq = msg.seq
                s.mission_state = getattr(msg, "mission_state", 0)
            elif kind == "STATUSTEXT":
                s.texts.append((time.monotonic(), msg.text))
            elif kind == "COMMAND_ACK":
                self._acks[msg.command] = msg.result
            elif kind == "PARAM_VALUE":
                self._params[msg.param_id] = decode_param(msg)
        if self.on_message is not None:
            self.on_message(msg)

    # -- use -----------------------------------------------------------------------------------
    def wait_heartbeat(self, timeout: float = 30.0) -> bool:
        return self._heard.wait(timeout)

    def snapshot(self) -> Px4State:
        with self._lock:
            s = self.state
            return Px4State(**{**s.__dict__, "texts": list(s.texts)})

    def texts_since(self, t: float) -> list[str]:
        with self._lock:
            return [text for when, text in self.state.texts if when >= t]

    def command(self, command: int, *params: float, timeout: float = 3.0) -> int | None:
        """COMMAND_LONG (params 1..7), resent until acknowledged; the MAV_RESULT or None."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        return self._until_ack(command, timeout, lambda: self.master.mav.command_long_send(
            self.system_id, 1, command, 0, *p))

    def command_int(self, command: int, frame: int, p1: float, p2: float, p3: float, p4: float,
                    lat: float, lon: float, z: float, timeout: float = 3.0) -> int | None:
        """COMMAND_INT with a position (deg, deg, m); the MAV_RESULT or None."""
        return self._until_ack(command, timeout, lambda: self.master.mav.command_int_send(
            self.system_id, 1, frame, command, 0, 0, p1, p2, p3, p4, int(round(lat * 1e7)),
            int(round(lon * 1e7)), z))

    def _until_ack(self, command: int, timeout: float, send: Callable[[], None]) -> int | None:
        with self._lock:
            self._acks.pop(command, None)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            send()
            step = time.monotonic() + 0.5
            while time.monotonic() < min(step, end):
                with self._lock:
                    if command in self._acks:
                        return self._acks.pop(command)
                time.sleep(0.01)
        return None

    def param(self, name: str, timeout: float = 3.0) -> float | int | None:
        end = time.monotonic() + timeout
        with self._lock:
            self._params.pop(name, None)
        while time.monotonic() < end:
            self.master.mav.param_request_read_send(self.system_id, 1, name.encode(), -1)
            step = time.monotonic() + 0.5
            while time.monotonic() < min(step, end):
                with self._lock:
                    if name in self._params:
                        return self._params[name]
                time.sleep(0.01)
        return None

    def set_param(self, name: str, value: float | int, timeout: float = 3.0) -> bool:
        """PARAM_SET (integers sent bytewise, as PX4 expects); True once PX4 reports the value."""
        is_int = isinstance(value, int)
        wire, kind = encode_param(value)
        end = time.monotonic() + timeout
        with self._lock:
            self._params.pop(name, None)
        while time.monotonic() < end:
            self.master.mav.param_set_send(self.system_id, 1, name.encode(), wire, kind)
            step = time.monotonic() + 0.5
            while time.monotonic() < min(step, end):
                with self._lock:
                    got = self._params.get(name)
                if got is not None and (got == value if is_int else abs(float(got) - float(value)) < 1e-6):
                    return True
                time.sleep(0.01)
        return False

    def close(self) -> None:
        self._stop.set()
        self._beat.join(2.0)
        self._reader.join(2.0)
        self.master.close()

    def __enter__(self) -> Px4Control:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
