"""`VehicleEndpoint`: what a ground station sees as a fixed-wing autopilot, on pymavlink over UDP.

The endpoint listens on UDP HOST:PORT (default 127.0.0.1, port 0 = any free port, see `.port`)
with one system id and answers whoever sends to it: a ground station reaches it with
`udpout:127.0.0.1:PORT` (MAVSDK `udpout://127.0.0.1:PORT`); `.connection` gives that string.
It is non-blocking: `service(now)` reads what has arrived, answers, runs the mission protocol's
timeouts and sends the telemetry that is due. Call it between simulation steps; `now` is the
owner's clock in seconds (simulated or real), the endpoint never reads the wall clock for its
protocol logic (MAVLink2 signing timestamps alone start from the wall clock, as they must).

Handled from the ground station (addressed to our system id; component ours or 0):
- the mission protocol (`rendezvous.mav.vehicle.mission_server.MissionServer`): MISSION_COUNT,
MISSION_ITEM_INT,
  MISSION_ITEM, MISSION_REQUEST_LIST, MISSION_REQUEST_INT, MISSION_REQUEST, MISSION_ACK,
  MISSION_CLEAR_ALL for mission, fence and rally types; MISSION_SET_CURRENT;
- COMMAND_LONG and COMMAND_INT, each answered by COMMAND_ACK: MAV_CMD_MISSION_START (300),
  MAV_CMD_DO_SET_MODE (176), MAV_CMD_COMPONENT_ARM_DISARM (400), MAV_CMD_DO_SET_MISSION_CURRENT
  (224), MAV_CMD_REQUEST_MESSAGE (512: AUTOPILOT_VERSION, HOME_POSITION and every streamed
  message), MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES (520), MAV_CMD_SET_MESSAGE_INTERVAL (511),
  MAV_CMD_GET_HOME_POSITION (410); others MAV_RESULT_UNSUPPORTED. `add_command_handler` adds more;
- SET_MODE (the older message); PING requests are answered.

Sent: HEARTBEAT (MAV_TYPE_FIXED_WING, mode and armed state from the vehicle), SYS_STATUS,
GLOBAL_POSITION_INT, ATTITUDE, VFR_HUD, MISSION_CURRENT (also at once when the current item
changes), HOME_POSITION at the rates in `rates` (Hz); AUTOPILOT_VERSION with
MAV_PROTOCOL_CAPABILITY_MISSION_INT on request; MISSION_ITEM_REACHED and STATUSTEXT when the
vehicle calls `item_reached(seq)` / `statustext(text)`.

Modes are names: MANUAL, STABILIZE, FBWA, CRUISE, AUTO, RTL, LOITER, TAKEOFF, GUIDED. On the
wire they use ArduPlane's custom mode numbers (AUTO 10, LOITER 12, ...), or PX4's main/sub modes
when the endpoint announces MAV_AUTOPILOT_PX4.

Hooks for the vehicle behind it (keep these stable; the SITL vehicles implement them):
subclass `VehicleHooks` and override
- `vehicle_state(now) -> VehicleState` (required): position, velocity, attitude, airspeed,
  throttle, mode, armed, current mission item, mission state, home;
- `on_mission_changed(mission_type, items, now)`: a new list was accepted or cleared;
- `on_set_mode(mode, now) -> bool`, `on_arm(arm, force, now) -> MAV_RESULT`,
  `on_mission_start(first, last, now) -> MAV_RESULT`, `on_set_current(seq, now) -> bool`.
The endpoint calls `vehicle.attach(endpoint)` once, so the vehicle can call
`endpoint.item_reached(seq)`, `endpoint.statustext(...)` and read `endpoint.missions.items()`.
`rendezvous.testing.standalone.PointVehicle` is a complete vehicle without physics built this way.
"""

from __future__ import annotations

import logging
import math
import socket
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from rendezvous.mav.links import mavlink_module
from rendezvous.mav.missions.items import MISSION_TYPE_MISSION, MissionItem
from rendezvous.mav.vehicle.mission_server import MissionServer, Validator

log = logging.getLogger(__name__)

MAV_TYPE_FIXED_WING = 1
MAV_AUTOPILOT_GENERIC = 0
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12

MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4

MAV_CMD_DO_SET_MODE = 176
MAV_CMD_DO_SET_MISSION_CURRENT = 224
MAV_CMD_MISSION_START = 300
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_GET_HOME_POSITION = 410
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
ARM_FORCE_MAGIC = 21196

MODE_FLAG_CUSTOM = 1
MODE_FLAG_AUTO = 4
MODE_FLAG_GUIDED = 8
MODE_FLAG_STABILIZE = 16
MODE_FLAG_MANUAL = 64
MODE_FLAG_ARMED = 128

MISSION_STATE_NO_MISSION = 1
MISSION_STATE_NOT_STARTED = 2
MISSION_STATE_ACTIVE = 3
MISSION_STATE_PAUSED = 4
MISSION_STATE_COMPLETE = 5

# ArduPlane custom mode numbers
PLANE_MODES = {"MANUAL": 0, "CIRCLE": 1, "STABILIZE": 2, "FBWA": 5, "FBWB": 6, "CRUISE": 7,
               "AUTO": 10, "RTL": 11, "LOITER": 12, "TAKEOFF": 13, "GUIDED": 15}
PLANE_MODE_NAMES = {v: k for k, v in PLANE_MODES.items()}
# PX4 (main mode, sub mode)
PX4_MODES = {"MANUAL": (1, 0), "STABILIZE": (7, 0), "FBWA": (2, 0), "CRUISE": (3, 0),
             "TAKEOFF": (4, 2), "LOITER": (4, 3), "AUTO": (4, 4), "RTL": (4, 5), "GUIDED": (6, 0)}
PX4_MODE_NAMES = {v: k for k, v in PX4_MODES.items()}

CAPABILITIES = (4 | 8 | 8192 | 16384 | 32768)  # MISSION_INT, COMMAND_INT, MAVLINK2, FENCE, RALLY

DEFAULT_RATES = {"HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "GLOBAL_POSITION_INT": 4.0, "ATTITUDE": 4.0,
                 "VFR_HUD": 2.0, "MISSION_CURRENT": 1.0, "HOME_POSITION": 0.5}
MESSAGE_IDS = {"HEARTBEAT": 0, "SYS_STATUS": 1, "ATTITUDE": 30, "GLOBAL_POSITION_INT": 33,
               "MISSION_CURRENT": 42, "VFR_HUD": 74, "AUTOPILOT_VERSION": 148, "HOME_POSITION": 242}
MESSAGE_NAMES = {v: k for k, v in MESSAGE_IDS.items()}
MAX_REMOTES = 8


@dataclass
class VehicleState:
    """What the vehicle tells the endpoint, in SI units, radians inside, degrees for lat/lon."""

    lat: float = 0.0  # deg
    lon: float = 0.0  # deg
    alt_amsl: float = 0.0  # m
    vn: float = 0.0  # m/s north
    ve: float = 0.0  # m/s east
    vd: float = 0.0  # m/s down
    roll: float = 0.0  # rad
    pitch: float = 0.0  # rad
    yaw: float = 0.0  # rad, clockwise from north
    rollspeed: float = 0.0  # rad/s
    pitchspeed: float = 0.0
    yawspeed: float = 0.0
    airspeed: float = 0.0  # m/s
    throttle: float = 0.0  # 0..1
    mode: str = "LOITER"
    armed: bool = True
    mission_current: int = 0  # seq of the current mission item
    mission_state: int = 0  # MISSION_STATE_*; 0: derived (no mission / active in AUTO / not started)
    home: tuple[float, float, float] | None = None  # lat, lon (deg), alt AMSL (m)
    battery_voltage: float = 12.6  # V
    battery_remaining: int = 100  # %


class VehicleHooks:
    """Base class of vehicles behind a `VehicleEndpoint`; the defaults refuse what they cannot do."""

    endpoint: VehicleEndpoint | None = None

    def attach(self, endpoint: VehicleEndpoint) -> None:
        self.endpoint = endpoint

    def vehicle_state(self, now: float) -> VehicleState:
        raise NotImplementedError

    def on_mission_changed(self, mission_type: int, items: list[MissionItem], now: float) -> None:
        pass

    def on_set_mode(self, mode: str, now: float) -> bool:
        return False

    def on_arm(self, arm: bool, force: bool, now: float) -> int:
        return MAV_RESULT_UNSUPPORTED

    def on_mission_start(self, first: int, last: int, now: float) -> int:
        return MAV_RESULT_UNSUPPORTED

    def on_set_current(self, seq: int, now: float) -> bool:
        return False


@dataclass(frozen=True)
class Command:
    """A COMMAND_LONG or COMMAND_INT as the handlers see it."""

    command: int
    params: tuple[float, float, float, float, float, float, float]  # p5/p6 are x/y of COMMAND_INT
    source: tuple[int, int]
    frame: int = 0
    is_int: bool = False
    confirmation: int = 0


CommandHandler = Callable[[Command, float], "int | tuple[int, int]"]


@dataclass
class EndpointStats:
    received: dict[str, int] = field(default_factory=dict)
    sent: dict[str, int] = field(default_factory=dict)
    rejected: int = 0  # messages dropped by signing or parse errors
    commands: list[tuple[float, int, int, tuple[float, ...]]] = field(default_factory=list)
    # (now, command, result, params) of every COMMAND_LONG / COMMAND_INT answered


def _int(value: float, default: int = 0) -> int:
    """A command parameter as an integer (NaN, "unused", gives `default`)."""
    return int(value) if math.isfinite(value) else default


def mode_from_command(base_mode: float, p2: float, p3: float, autopilot: int) -> str | None:
    """The mode name a MAV_CMD_DO_SET_MODE asks for (None if unknown).

    PX4 puts its main and sub mode in param2/param3, ArduPilot its custom mode number in param2.
    A generic endpoint takes the PX4 reading when param3 is set (MAVSDK talks PX4 to generic
    autopilots: mission mode is (4, 4)), ArduPlane's otherwise.
    """
    base, main, sub = _int(base_mode), _int(p2), _int(p3)
    if autopilot == MAV_AUTOPILOT_PX4 and base & MODE_FLAG_CUSTOM:
        return PX4_MODE_NAMES.get((main, sub))
    if base & MODE_FLAG_CUSTOM:
        if autopilot == MAV_AUTOPILOT_GENERIC and sub and (main, sub) in PX4_MODE_NAMES:
            return PX4_MODE_NAMES[(main, sub)]
        return PLANE_MODE_NAMES.get(main)
    if base & MODE_FLAG_AUTO:
        return "AUTO"
    if base & MODE_FLAG_GUIDED:
        return "GUIDED"
    return None


def mode_from_custom(base_mode: int, custom_mode: int, autopilot: int) -> str | None:
    """The mode name of a SET_MODE / HEARTBEAT (base_mode, custom_mode) pair."""
    if autopilot == MAV_AUTOPILOT_PX4:
        return PX4_MODE_NAMES.get(((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF))
    if base_mode & MODE_FLAG_CUSTOM:
        return PLANE_MODE_NAMES.get(custom_mode)
    return "AUTO" if base_mode & MODE_FLAG_AUTO else None


def custom_mode_of(mode: str, autopilot: int) -> int:
    if autopilot == MAV_AUTOPILOT_PX4:
        main, sub = PX4_MODES.get(mode, (0, 0))
        return (main << 16) | (sub << 24)
    return PLANE_MODES.get(mode, 0)


def base_mode_of(mode: str, armed: bool) -> int:
    flags = MODE_FLAG_CUSTOM
    if mode == "AUTO":
        flags |= MODE_FLAG_AUTO | MODE_FLAG_GUIDED | MODE_FLAG_STABILIZE
    elif mode in ("LOITER", "RTL", "GUIDED", "TAKEOFF", "CIRCLE"):
        flags |= MODE_FLAG_GUIDED | MODE_FLAG_STABILIZE
    elif mode == "MANUAL":
        flags |= MODE_FLAG_MANUAL
    else:
        flags |= MODE_FLAG_STABILIZE
    if armed:
        flags |= MODE_FLAG_ARMED
    return flags


class VehicleEndpoint:
    """A vehicle's MAVLink endpoint (see the module docstring)."""

    def __init__(self, vehicle: VehicleHooks, system_id: int, port: int = 0, host: str = "127.0.0.1", *,
                 component_id: int = 1, autopilot: int = MAV_AUTOPILOT_GENERIC,
                 signing_key: Any = None, require_signing: bool = False,
                 rates: dict[str, float] | None = None, item_timeout: float = 0.25, retries: int = 5,
                 validate: Validator | None = None, legacy_requests: bool = False) -> None:
        self.vehicle = vehicle
        self.system_id = system_id
        self.component_id = component_id
        self.autopilot = autopilot
        self.rates = dict(DEFAULT_RATES)
        if rates:
            self.rates.update(rates)
        self.stats = EndpointStats()
        self._ml = mavlink_module()
        self.mav = self._ml.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        if signing_key is not None:
            from rendezvous.mav.signing import configure_signing

            configure_signing(self.mav, signing_key, require=require_signing, link_id=0)
        elif require_signing:
            raise ValueError("require_signing needs a signing_key")
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError:
            self.sock.close()
            raise
        self.sock.setblocking(False)
        self.host = host
        self.port = self.sock.getsockname()[1]
        self._remotes: list[tuple[str, int]] = []
        self.missions = MissionServer(system_id, component_id, self.send, item_timeout=item_timeout,
                                      retries=retries, validate=validate, on_change=self._mission_changed,
                                      legacy_requests=legacy_requests)
        self._handlers: dict[int, CommandHandler] = {
            MAV_CMD_MISSION_START: self._cmd_mission_start,
            MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm,
            MAV_CMD_DO_SET_MISSION_CURRENT: self._cmd_set_current,
            MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_capabilities,
            MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_message_interval,
            MAV_CMD_GET_HOME_POSITION: self._cmd_home,
        }
        self._t0: float | None = None
        self._now = 0.0
        self._due: dict[str, float] = {}
        self._last_current: int | None = None
        self._state: VehicleState | None = None
        self._closed = False
        vehicle.attach(self)

    # -- public ----------------------------------------------------------------------------------
    @property
    def connection(self) -> str:
        """How a ground station reaches this endpoint (pymavlink style)."""
        return f"udpout:{self.host}:{self.port}"

    @property
    def mavsdk_url(self) -> str:
        return f"udpout://{self.host}:{self.port}"

    @property
    def remotes(self) -> list[tuple[str, int]]:
        return list(self._remotes)

    def add_command_handler(self, command: int, handler: CommandHandler) -> None:
        """Handle MAV_CMD `command` with `handler(cmd, now) -> MAV_RESULT` (replaces a built-in one)."""
        self._handlers[command] = handler

    def service(self, now: float) -> int:
        """Read and answer everything that has arrived, run timeouts, send due telemetry.

        Returns the number of messages handled. Never blocks.
        """
        if self._closed:
            return 0
        if self._t0 is None:
            self._t0 = now
        self._now = now
        self._state = None
        handled = 0
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionError:
                continue
            self._remember(addr)
            try:
                msgs = self.mav.parse_buffer(data) or []
            except Exception:  # a malformed datagram must not stop the vehicle
                self.stats.rejected += 1
                continue
            for msg in msgs:
                kind = msg.get_type()
                if kind == "BAD_DATA":
                    self.stats.rejected += 1
                    continue
                self.stats.received[kind] = self.stats.received.get(kind, 0) + 1
                self._dispatch(msg, now)
                handled += 1
        self.missions.tick(now)
        self._telemetry(now)
        return handled

    def item_reached(self, seq: int) -> None:
        """Send MISSION_ITEM_REACHED(seq) now."""
        self.send(self._ml.MAVLink_mission_item_reached_message(seq))

    def statustext(self, text: str, severity: int = 6) -> None:
        """Send a STATUSTEXT (severity 6 = MAV_SEVERITY_INFO), at most 50 characters."""
        self.send(self._ml.MAVLink_statustext_message(severity, text[:50].encode("utf-8")))

    def send_mission_current(self, now: float | None = None) -> None:
        self.send(self._mission_current_msg(self._state_at(self._now if now is None else now)))

    def send(self, msg: Any) -> None:
        """Send one message to every remote that has talked to us."""
        if self._closed or not self._remotes:
            return
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        kind = msg.get_type()
        self.stats.sent[kind] = self.stats.sent.get(kind, 0) + 1
        for addr in self._remotes:
            try:
                self.sock.sendto(buf, addr)
            except OSError:
                pass

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.sock.close()

    def __enter__(self) -> VehicleEndpoint:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals -------------------------------------------------------------------------------
    def _remember(self, addr: tuple[str, int]) -> None:
        if self._remotes and self._remotes[-1] == addr:
            return
        if addr in self._remotes:
            self._remotes.remove(addr)
        else:
            self._due.pop("HEARTBEAT", None)  # a new ground station hears from us at once
        self._remotes.append(addr)
        del self._remotes[:-MAX_REMOTES]

    def _state_at(self, now: float) -> VehicleState:
        if self._state is None:
            self._state = self.vehicle.vehicle_state(now)
        return self._state

    def _boot_ms(self, now: float) -> int:
        return int(max(0.0, now - (self._t0 or 0.0)) * 1000) & 0xFFFFFFFF

    def _mission_changed(self, mission_type: int, items: list[MissionItem], now: float) -> None:
        self.vehicle.on_mission_changed(mission_type, items, now)
        self._state = None

    def _dispatch(self, msg: Any, now: float) -> None:
        if self.missions.handle(msg, now):
            return
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._on_command(msg, now)
        elif kind == "SET_MODE":
            if msg.target_system == self.system_id:
                mode = mode_from_custom(int(msg.base_mode), int(msg.custom_mode), self.autopilot)
                if mode is not None:
                    self.vehicle.on_set_mode(mode, now)
                    self._state = None
        elif kind == "PING":
            if msg.target_system == 0:  # a ping request: answer it, addressed to the sender
                self.send(self._ml.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                                        msg.get_srcComponent()))
        elif kind == "MISSION_SET_CURRENT":
            if msg.target_system == self.system_id and msg.target_component in (0, self.component_id):
                seq = int(msg.seq)
                if 0 <= seq < len(self.missions.items()) and self.vehicle.on_set_current(seq, now):
                    self._state = None
                    self.send_mission_current(now)

    def _on_command(self, msg: Any, now: float) -> None:
        if msg.target_system != self.system_id or msg.target_component not in (0, self.component_id):
            return
        if msg.get_type() == "COMMAND_INT":
            params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
            cmd = Command(int(msg.command), params, (msg.get_srcSystem(), msg.get_srcComponent()),
                          frame=int(msg.frame), is_int=True)
        else:
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            cmd = Command(int(msg.command), params, (msg.get_srcSystem(), msg.get_srcComponent()),
                          confirmation=int(msg.confirmation))
        handler = self._handlers.get(cmd.command)
        after: Callable[[], None] | None = None
        result_param2 = 0
        if handler is None:
            result = MAV_RESULT_UNSUPPORTED
        else:
            try:
                out = handler(cmd, now)
            except Exception:
                log.exception("command %d failed", cmd.command)
                out = MAV_RESULT_FAILED
            if isinstance(out, tuple):
                result, extra = out[0], out[1]
                if callable(extra):
                    after = extra
                else:
                    result_param2 = int(extra)
            else:
                result = int(out)
        self._state = None
        self.stats.commands.append((now, cmd.command, int(result), cmd.params))
        self.send(self._ml.MAVLink_command_ack_message(cmd.command, int(result), 0, result_param2,
                                                       cmd.source[0], cmd.source[1]))
        if after is not None:
            after()

    # -- built-in command handlers ---------------------------------------------------------------
    def _cmd_mission_start(self, cmd: Command, now: float) -> int:
        if not self.missions.items():
            return MAV_RESULT_DENIED
        return int(self.vehicle.on_mission_start(_int(cmd.params[0]), _int(cmd.params[1]), now))

    def _cmd_set_mode(self, cmd: Command, now: float) -> int:
        mode = mode_from_command(cmd.params[0], cmd.params[1], cmd.params[2], self.autopilot)
        if mode is None:
            return MAV_RESULT_DENIED
        return MAV_RESULT_ACCEPTED if self.vehicle.on_set_mode(mode, now) else MAV_RESULT_DENIED

    def _cmd_arm(self, cmd: Command, now: float) -> int:
        return int(self.vehicle.on_arm(cmd.params[0] >= 0.5, _int(cmd.params[1]) == ARM_FORCE_MAGIC, now))

    def _cmd_set_current(self, cmd: Command, now: float) -> int | tuple[int, Callable[[], None]]:
        seq = _int(cmd.params[0], -1)
        if not 0 <= seq < len(self.missions.items()):
            return MAV_RESULT_DENIED
        if not self.vehicle.on_set_current(seq, now):
            return MAV_RESULT_DENIED
        return MAV_RESULT_ACCEPTED, lambda: self.send_mission_current(now)

    def _cmd_request_message(self, cmd: Command, now: float) -> int | tuple[int, Callable[[], None]]:
        name = MESSAGE_NAMES.get(_int(cmd.params[0], -1))
        if name is None:
            return MAV_RESULT_UNSUPPORTED
        if name == "HOME_POSITION" and self._state_at(now).home is None:
            return MAV_RESULT_FAILED
        return MAV_RESULT_ACCEPTED, lambda: self._send_named(name, now)

    def _cmd_capabilities(self, cmd: Command, now: float) -> tuple[int, Callable[[], None]]:
        return MAV_RESULT_ACCEPTED, lambda: self._send_named("AUTOPILOT_VERSION", now)

    def _cmd_home(self, cmd: Command, now: float) -> int | tuple[int, Callable[[], None]]:
        if self._state_at(now).home is None:
            return MAV_RESULT_FAILED
        return MAV_RESULT_ACCEPTED, lambda: self._send_named("HOME_POSITION", now)

    def _cmd_message_interval(self, cmd: Command, now: float) -> int:
        name = MESSAGE_NAMES.get(_int(cmd.params[0], -1))
        if name is None or name == "AUTOPILOT_VERSION":
            return MAV_RESULT_UNSUPPORTED
        interval_us = cmd.params[1] if math.isfinite(cmd.params[1]) else 0.0
        if interval_us == 0:
            self.rates[name] = DEFAULT_RATES.get(name, 0.0)
        elif interval_us < 0:
            self.rates[name] = 0.0
        else:
            self.rates[name] = 1e6 / interval_us
        self._due.pop(name, None)
        return MAV_RESULT_ACCEPTED

    # -- telemetry -------------------------------------------------------------------------------
    def _telemetry(self, now: float) -> None:
        if not self._remotes:
            return
        state = self._state_at(now)
        if self._last_current is not None and state.mission_current != self._last_current:
            self.send(self._mission_current_msg(state))
            self._due["MISSION_CURRENT"] = now + 1.0 / max(self.rates.get("MISSION_CURRENT", 1.0), 1e-9)
        self._last_current = state.mission_current
        for name, rate in self.rates.items():
            if rate <= 0:
                continue
            due = self._due.get(name)
            if due is not None and now < due:
                continue
            if name == "HOME_POSITION" and state.home is None:
                continue
            self._send_named(name, now)
            period = 1.0 / rate
            self._due[name] = due + period if due is not None and now - due < period else now + period

    def _send_named(self, name: str, now: float) -> None:
        msg = self._build(name, self._state_at(now), now)
        if msg is not None:
            self.send(msg)

    def _build(self, name: str, s: VehicleState, now: float) -> Any:
        ml = self._ml
        ms = self._boot_ms(now)
        if name == "HEARTBEAT":
            return ml.MAVLink_heartbeat_message(MAV_TYPE_FIXED_WING, self.autopilot,
                                                base_mode_of(s.mode, s.armed),
                                                custom_mode_of(s.mode, self.autopilot),
                                                4 if s.armed else 3, 3)
        if name == "SYS_STATUS":
            sensors = 0x3F | 0x200000
            return ml.MAVLink_sys_status_message(sensors, sensors, sensors, 100,
                                                 int(s.battery_voltage * 1000), -1,
                                                 int(s.battery_remaining), 0, 0, 0, 0, 0, 0)
        if name == "GLOBAL_POSITION_INT":
            rel = s.alt_amsl - (s.home[2] if s.home else 0.0)
            hdg = int(round(math.degrees(s.yaw) % 360.0 * 100)) % 36000
            return ml.MAVLink_global_position_int_message(
                ms, _e7(s.lat), _e7(s.lon), int(round(s.alt_amsl * 1000)), int(round(rel * 1000)),
                _i16(s.vn * 100), _i16(s.ve * 100), _i16(s.vd * 100), hdg)
        if name == "ATTITUDE":
            return ml.MAVLink_attitude_message(ms, s.roll, s.pitch, _wrap_pi(s.yaw), s.rollspeed,
                                               s.pitchspeed, s.yawspeed)
        if name == "VFR_HUD":
            throttle = int(round(100 * min(max(s.throttle, 0.0), 1.0)))
            return ml.MAVLink_vfr_hud_message(s.airspeed, math.hypot(s.vn, s.ve),
                                              int(math.degrees(s.yaw) % 360.0), throttle, s.alt_amsl, -s.vd)
        if name == "MISSION_CURRENT":
            return self._mission_current_msg(s)
        if name == "HOME_POSITION":
            if s.home is None:
                return None
            lat, lon, alt = s.home
            return ml.MAVLink_home_position_message(_e7(lat), _e7(lon), int(round(alt * 1000)), 0.0, 0.0, 0.0,
                                                    [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                                    int(max(now, 0.0) * 1e6))
        if name == "AUTOPILOT_VERSION":
            version = (0 << 24) | (1 << 16) | (0 << 8) | 255  # 0.1.0 official
            return ml.MAVLink_autopilot_version_message(CAPABILITIES, version, 0, 0, 0, [0] * 8, [0] * 8,
                                                        [0] * 8, 0, 0, self.system_id, [0] * 18)
        return None

    def _mission_current_msg(self, s: VehicleState) -> Any:
        total = len(self.missions.items(MISSION_TYPE_MISSION))
        state = s.mission_state
        if not state:
            if total == 0:
                state = MISSION_STATE_NO_MISSION
            elif s.mode == "AUTO":
                state = MISSION_STATE_ACTIVE
            else:
                state = MISSION_STATE_NOT_STARTED
        return self._ml.MAVLink_mission_current_message(int(s.mission_current), total, state,
                                                        1 if s.mode == "AUTO" else 0)


def _e7(deg: float) -> int:
    return int(round(deg * 1e7))


def _i16(v: float) -> int:
    return int(max(-32768, min(32767, round(v))))


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi
