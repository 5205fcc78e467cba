"""`VehicleEndpoint`: what a ground station sees as a fixed-wing autopilot, on pymavlink over UDP.

The endpoint listens on UDP HOST:PORT (default 127.0.0.1, port 0 = any free port, see `.port`)
with one system id and answers whoever sends to it: a ground station reaches it with
`udpout:127.0.0.1:PORT` (MAVSDK `udpout://127.0.0.1:PORT`); `.connection` gives that string.
`outputs=[(host, port), ...]` also streams everything to ground stations that listen there
(ArduPilot SITL's `--out`), before they have sent anything; their answers come back to our port.
It is non-blocking: `service(now)` reads what has arrived, answers, runs the mission and
parameter protocols' timeouts and sends the telemetry that is due. Call it between simulation
steps; `now` is the owner's clock in seconds (simulated or real). The endpoint never reads the
wall clock for its protocol logic; it reads it once at creation as the UTC time of `now` = 0 for
SYSTEM_TIME and GPS_RAW_INT (MAVLink2 signing timestamps start from the wall clock, as they must).

Handled from the ground station (addressed to our system id; component ours or 0):
- the mission protocol (`rendezvous.mav.vehicle.mission_server.MissionServer`): MISSION_COUNT,
  MISSION_ITEM_INT, MISSION_ITEM, MISSION_REQUEST_LIST, MISSION_REQUEST_INT, MISSION_REQUEST,
  MISSION_ACK, MISSION_CLEAR_ALL for mission, fence and rally types; MISSION_SET_CURRENT; a
  MISSION_ITEM(_INT) with current = 2 outside an upload is a guided target (ArduPilot's "fly to"),
  answered by MISSION_ACK;
- the parameter protocol (`rendezvous.mav.vehicle.params.ParameterServer`) when the vehicle has
  parameters (`VehicleHooks.parameters()`): PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET;
- COMMAND_LONG and COMMAND_INT, each answered by COMMAND_ACK: MISSION_START (300), DO_SET_MODE
  (176), COMPONENT_ARM_DISARM (400), DO_SET_MISSION_CURRENT (224), REQUEST_MESSAGE (512:
  AUTOPILOT_VERSION, HOME_POSITION and every streamed message), REQUEST_AUTOPILOT_CAPABILITIES
  (520), SET_MESSAGE_INTERVAL (511), GET_HOME_POSITION (410), NAV_RETURN_TO_LAUNCH (20: RTL),
  NAV_LOITER_UNLIM (17: LOITER), DO_REPOSITION (192), DO_CHANGE_SPEED (178), DO_FENCE_ENABLE
  (207); others MAV_RESULT_UNSUPPORTED (REQUEST_PROTOCOL_VERSION too, as ArduPilot answers it).
  `add_command_handler` adds more;
- SET_MODE (the older message); REQUEST_DATA_STREAM (ArduPilot's stream groups, what MAVProxy and
  QGroundControl send to ArduPilot); PING requests are answered.

Sent: HEARTBEAT (MAV_TYPE_FIXED_WING, mode and armed state from the vehicle), SYS_STATUS (sensor
bits, the geofence bits from the vehicle's fence, battery), GPS_RAW_INT, GLOBAL_POSITION_INT,
ATTITUDE, VFR_HUD, MISSION_CURRENT (also at once when the current item changes), HOME_POSITION,
EXTENDED_SYS_STATE (in air / on ground), SYSTEM_TIME, BATTERY_STATUS, WIND (ArduPilot's wind
estimate message), NAV_CONTROLLER_OUTPUT (when the vehicle navigates), FENCE_STATUS (when it has
a fence) at the rates in `rates` (Hz); AUTOPILOT_VERSION on request; MISSION_ITEM_REACHED and
STATUSTEXT when the vehicle calls `item_reached(seq)` / `statustext(text)`.

Modes are names: MANUAL, STABILIZE, FBWA, CRUISE, AUTO, RTL, LOITER, TAKEOFF, GUIDED, CIRCLE. On
the wire they use ArduPlane's custom mode numbers (AUTO 10, LOITER 12, ...), or PX4's main/sub
modes when the endpoint announces MAV_AUTOPILOT_PX4.

Hooks for the vehicle behind it (keep these stable; the SITL vehicles implement them):
subclass `VehicleHooks` and override
- `vehicle_state(now) -> VehicleState` (required): position, velocity, attitude, airspeed,
  throttle, mode, armed, current mission item, mission state, home, wind, navigation, fence;
- `on_mission_changed(mission_type, items, now)`: a new list was accepted or cleared;
- `on_set_mode(mode, now) -> bool`, `on_arm(arm, force, now) -> MAV_RESULT`,
  `on_mission_start(first, last, now) -> MAV_RESULT`, `on_set_current(seq, now) -> bool`;
- `nav_output(now)`, `fence_state(now)`: what NAV_CONTROLLER_OUTPUT and the fence bits report,
  asked only when those are sent (or give them in `VehicleState.nav` / `.fence`);
  `current_item(now)`: the current mission item without building the whole state;
- `parameters() -> ParameterTable | None`; `on_reposition(target, now) -> MAV_RESULT`,
  `on_change_speed(speed_type, speed, now) -> MAV_RESULT`, `on_fence_enable(value, now) ->
  MAV_RESULT` (the defaults refuse, MAV_RESULT_UNSUPPORTED, as before these existed).
With `home_item=True` (ArduPilot) an uploaded mission's item 0 is stored as the vehicle's own
home (frame GLOBAL, altitude AMSL), as ArduPilot does.
The endpoint calls `vehicle.attach(endpoint)` once, so the vehicle can call
`endpoint.item_reached(seq)`, `endpoint.statustext(...)` and read `endpoint.missions.items()`.
`rendezvous.testing.standalone.PointVehicle` is a complete vehicle without physics built this way.
"""

from __future__ import annotations

import logging
import math
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rendezvous.mav.links import mavlink_module
from rendezvous.mav.missions.items import MISSION_TYPE_MISSION, MissionItem
from rendezvous.mav.vehicle.mission_server import MissionServer, Validator
from rendezvous.mav.vehicle.params import ParameterServer, ParameterTable

log = logging.getLogger(__name__)

MAV_TYPE_FIXED_WING = mavlink2.MAV_TYPE_FIXED_WING
MAV_AUTOPILOT_GENERIC = mavlink2.MAV_AUTOPILOT_GENERIC
MAV_AUTOPILOT_ARDUPILOTMEGA = mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
MAV_AUTOPILOT_PX4 = mavlink2.MAV_AUTOPILOT_PX4

MAV_RESULT_ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED
MAV_RESULT_TEMPORARILY_REJECTED = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
MAV_RESULT_DENIED = mavlink2.MAV_RESULT_DENIED
MAV_RESULT_UNSUPPORTED = mavlink2.MAV_RESULT_UNSUPPORTED
MAV_RESULT_FAILED = mavlink2.MAV_RESULT_FAILED

ARM_FORCE_MAGIC = 21196

MODE_FLAG_CUSTOM = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
MODE_FLAG_AUTO = mavlink2.MAV_MODE_FLAG_AUTO_ENABLED
MODE_FLAG_GUIDED = mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED
MODE_FLAG_STABILIZE = mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED
MODE_FLAG_MANUAL = mavlink2.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
MODE_FLAG_ARMED = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED

MISSION_STATE_NO_MISSION = mavlink2.MISSION_STATE_NO_MISSION
MISSION_STATE_NOT_STARTED = mavlink2.MISSION_STATE_NOT_STARTED
MISSION_STATE_ACTIVE = mavlink2.MISSION_STATE_ACTIVE
MISSION_STATE_PAUSED = mavlink2.MISSION_STATE_PAUSED
MISSION_STATE_COMPLETE = mavlink2.MISSION_STATE_COMPLETE

# ArduPlane custom mode numbers
PLANE_MODES = {"MANUAL": mavlink2.PLANE_MODE_MANUAL, "CIRCLE": mavlink2.PLANE_MODE_CIRCLE,
               "STABILIZE": mavlink2.PLANE_MODE_STABILIZE, "FBWA": mavlink2.PLANE_MODE_FLY_BY_WIRE_A,
               "FBWB": mavlink2.PLANE_MODE_FLY_BY_WIRE_B, "CRUISE": mavlink2.PLANE_MODE_CRUISE,
               "AUTO": mavlink2.PLANE_MODE_AUTO, "RTL": mavlink2.PLANE_MODE_RTL,
               "LOITER": mavlink2.PLANE_MODE_LOITER, "TAKEOFF": mavlink2.PLANE_MODE_TAKEOFF,
               "GUIDED": mavlink2.PLANE_MODE_GUIDED}
PLANE_MODE_NAMES = {v: k for k, v in PLANE_MODES.items()}
# PX4 (main mode, sub mode)
PX4_MODES = {"MANUAL": (1, 0), "STABILIZE": (7, 0), "FBWA": (2, 0), "CRUISE": (3, 0),
             "TAKEOFF": (4, 2), "LOITER": (4, 3), "AUTO": (4, 4), "RTL": (4, 5), "GUIDED": (6, 0)}
PX4_MODE_NAMES = {v: k for k, v in PX4_MODES.items()}

CAPABILITIES = (mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
PARAM_CAPABILITY = mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST  # values sent as floats
# AUTOPILOT_VERSION flight_sw_version: (major, minor, patch, FIRMWARE_VERSION_TYPE). An endpoint that
# announces ArduPilot reports the ArduPlane release whose parameter names and behaviour it follows.
OWN_VERSION = (0, 1, 0, mavlink2.FIRMWARE_VERSION_TYPE_OFFICIAL)
ARDUPLANE_VERSION = (4, 7, 0, mavlink2.FIRMWARE_VERSION_TYPE_DEV)

# Telemetry rates (Hz). HEARTBEAT .. HOME_POSITION as before; the others at ArduPlane's default
# stream rate on its first link (1 Hz, measured on ArduPlane 4.7 SITL).
DEFAULT_RATES = {"HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "GLOBAL_POSITION_INT": 4.0, "ATTITUDE": 4.0,
                 "VFR_HUD": 2.0, "MISSION_CURRENT": 1.0, "HOME_POSITION": 0.5, "GPS_RAW_INT": 1.0,
                 "EXTENDED_SYS_STATE": 1.0, "SYSTEM_TIME": 1.0, "BATTERY_STATUS": 1.0, "WIND": 1.0,
                 "NAV_CONTROLLER_OUTPUT": 1.0, "FENCE_STATUS": 1.0}
MESSAGE_IDS = {"HEARTBEAT": mavlink2.MAVLINK_MSG_ID_HEARTBEAT,
               "SYS_STATUS": mavlink2.MAVLINK_MSG_ID_SYS_STATUS,
               "SYSTEM_TIME": mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME,
               "GPS_RAW_INT": mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT,
               "ATTITUDE": mavlink2.MAVLINK_MSG_ID_ATTITUDE,
               "GLOBAL_POSITION_INT": mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
               "MISSION_CURRENT": mavlink2.MAVLINK_MSG_ID_MISSION_CURRENT,
               "NAV_CONTROLLER_OUTPUT": mavlink2.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT,
               "VFR_HUD": mavlink2.MAVLINK_MSG_ID_VFR_HUD,
               "AUTOPILOT_VERSION": mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
               "HOME_POSITION": mavlink2.MAVLINK_MSG_ID_HOME_POSITION,
               "EXTENDED_SYS_STATE": mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
               "BATTERY_STATUS": mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS,
               "WIND": mavlink2.MAVLINK_MSG_ID_WIND, "FENCE_STATUS": mavlink2.MAVLINK_MSG_ID_FENCE_STATUS}
MESSAGE_NAMES = {v: k for k, v in MESSAGE_IDS.items()}
# ArduPilot's stream groups (REQUEST_DATA_STREAM) for the messages we send
STREAMS = {mavlink2.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS", "GPS_RAW_INT", "MISSION_CURRENT",
                                                      "NAV_CONTROLLER_OUTPUT", "FENCE_STATUS",
                                                      "EXTENDED_SYS_STATE"),
           mavlink2.MAV_DATA_STREAM_POSITION: ("GLOBAL_POSITION_INT",),
           mavlink2.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE",),
           mavlink2.MAV_DATA_STREAM_EXTRA2: ("VFR_HUD",),
           mavlink2.MAV_DATA_STREAM_EXTRA3: ("WIND", "SYSTEM_TIME", "BATTERY_STATUS")}
MAX_REMOTES = 8
GPS_FIX_3D = mavlink2.GPS_FIX_TYPE_3D_FIX
SENSORS = (mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink2.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink2.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mavlink2.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE | mavlink2.MAV_SYS_STATUS_SENSOR_GPS
           | mavlink2.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | mavlink2.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | mavlink2.MAV_SYS_STATUS_SENSOR_YAW_POSITION | mavlink2.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | mavlink2.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
           | mavlink2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink2.MAV_SYS_STATUS_AHRS
           | mavlink2.MAV_SYS_STATUS_SENSOR_BATTERY
           | mavlink2.MAV_SYS_STATUS_PREARM_CHECK)  # ArduPilot: healthy = pre-arm checks pass (armable)
GEOFENCE = mavlink2.MAV_SYS_STATUS_GEOFENCE
# frames of DO_REPOSITION / guided targets whose altitude is above home
RELATIVE_ALT_FRAMES = frozenset({mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                 mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                 mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                                 mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})


@dataclass(frozen=True)
class NavOutput:
    """What NAV_CONTROLLER_OUTPUT reports: the navigation controller's targets and errors."""

    nav_roll: float = 0.0  # rad, commanded bank
    nav_pitch: float = 0.0  # rad, commanded pitch / flight path
    nav_bearing: float = 0.0  # rad, current desired course
    target_bearing: float = 0.0  # rad, bearing to the current target
    wp_dist: float = 0.0  # m to the current target
    alt_error: float = 0.0  # m
    aspd_error: float = 0.0  # m/s
    xtrack_error: float = 0.0  # m


@dataclass(frozen=True)
class FenceState:
    """The vehicle's geofence as SYS_STATUS and FENCE_STATUS report it."""

    present: bool = False  # fence items are loaded
    enabled: bool = False  # FENCE_ENABLE / DO_FENCE_ENABLE
    breached: bool = False
    breach_count: int = 0
    breach_time: float = 0.0  # endpoint clock (s) of the last breach
    breach_type: int = mavlink2.FENCE_BREACH_NONE


@dataclass(frozen=True)
class RepositionTarget:
    """A DO_REPOSITION or guided "fly to" target, altitude resolved to AMSL (None: keep)."""

    lat: float  # deg
    lon: float  # deg
    alt_amsl: float | None
    radius: float = 0.0  # m, 0: the default loiter radius; < 0 counter-clockwise
    speed: float = -1.0  # m/s ground speed, -1: unchanged
    change_mode: bool = True  # switch to GUIDED (MAV_DO_REPOSITION_FLAGS_CHANGE_MODE)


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
    battery_current: float = -1.0  # A, -1: not measured
    in_air: bool = True
    gps_fix: int = GPS_FIX_3D  # GPS_FIX_TYPE
    satellites: int = 10
    wind: tuple[float, float, float] | None = None  # estimated wind (north, east, up) m/s
    nav: NavOutput | None = None  # None: not navigating (no NAV_CONTROLLER_OUTPUT)
    fence: FenceState | None = None  # None: the vehicle has no geofence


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

    def parameters(self) -> ParameterTable | None:
        return None

    def on_reposition(self, target: RepositionTarget, now: float) -> int:
        return MAV_RESULT_UNSUPPORTED

    def on_change_speed(self, speed_type: int, speed: float, now: float) -> int:
        return MAV_RESULT_UNSUPPORTED

    def on_fence_enable(self, value: int, now: float) -> int:
        return MAV_RESULT_UNSUPPORTED

    def nav_output(self, now: float) -> NavOutput | None:
        """NAV_CONTROLLER_OUTPUT when `VehicleState.nav` is None (computed only when sent)."""
        return None

    def current_item(self, now: float) -> int | None:
        """The current mission item, cheaply (checked after every service to send MISSION_CURRENT
        at once when it changes); None: taken from `vehicle_state`."""
        return None

    def fence_state(self, now: float) -> FenceState | None:
        """The geofence when `VehicleState.fence` is None (computed only when sent)."""
        return None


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


def _version(v: tuple[int, int, int, int]) -> int:
    return (v[0] << 24) | (v[1] << 16) | (v[2] << 8) | v[3]


class VehicleEndpoint:
    """A vehicle's MAVLink endpoint (see the module docstring)."""

    def __init__(self, vehicle: VehicleHooks, system_id: int, port: int = 0, host: str = "127.0.0.1", *,
                 component_id: int = 1, autopilot: int = MAV_AUTOPILOT_GENERIC,
                 signing_key: Any = None, require_signing: bool = False,
                 rates: dict[str, float] | None = None, item_timeout: float = 0.25, retries: int = 5,
                 validate: Validator | None = None, legacy_requests: bool = False,
                 outputs: list[tuple[str, int]] | None = None, home_item: bool = False) -> None:
        self.vehicle = vehicle
        self.system_id = system_id
        self.component_id = component_id
        self.autopilot = autopilot
        self.rates = dict(DEFAULT_RATES)
        if rates:
            self.rates.update(rates)
        self._base_rates = dict(self.rates)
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
        self._outputs: list[tuple[str, int]] = [(h, int(p)) for h, p in (outputs or [])]
        self._remotes: list[tuple[str, int]] = []
        self.home_item = home_item
        self.missions = MissionServer(system_id, component_id, self.send, item_timeout=item_timeout,
                                      retries=retries, validate=validate, on_change=self._mission_changed,
                                      legacy_requests=legacy_requests,
                                      prepare=self._prepare_mission if home_item else None,
                                      on_guided=self._guided_item)
        self._handlers: dict[int, CommandHandler] = {
            mavlink2.MAV_CMD_MISSION_START: self._cmd_mission_start,
            mavlink2.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            mavlink2.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm,
            mavlink2.MAV_CMD_DO_SET_MISSION_CURRENT: self._cmd_set_current,
            mavlink2.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_capabilities,
            mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_message_interval,
            mavlink2.MAV_CMD_GET_HOME_POSITION: self._cmd_home,
            mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH: self._cmd_rtl,
            mavlink2.MAV_CMD_NAV_LOITER_UNLIM: self._cmd_loiter,
            mavlink2.MAV_CMD_DO_REPOSITION: self._cmd_reposition,
            mavlink2.MAV_CMD_DO_CHANGE_SPEED: self._cmd_change_speed,
            mavlink2.MAV_CMD_DO_FENCE_ENABLE: self._cmd_fence_enable,
        }
        table = vehicle.parameters()
        self.params = None if table is None else ParameterServer(
            table, system_id, component_id, self.send, on_reject=lambda text: self.statustext(text, 4))
        self._utc0 = time.time()  # UTC time of now = 0 (SYSTEM_TIME, GPS_RAW_INT)
        self._t0: float | None = None
        self._now = 0.0
        self._due: dict[str, float] = {}
        self._next_due = -math.inf  # earliest due telemetry (-inf: look now)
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

    @property
    def outputs(self) -> list[tuple[str, int]]:
        """Ground stations streamed to whether or not they have talked to us (`--gcs`)."""
        return list(self._outputs)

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
        if self.params is not None:
            self.params.tick(now)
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
        """Send one message to the `outputs` and every remote that has talked to us."""
        if self._closed or not (self._remotes or self._outputs):
            return
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        kind = msg.get_type()
        self.stats.sent[kind] = self.stats.sent.get(kind, 0) + 1
        for addr in self._targets():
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
    def _targets(self) -> list[tuple[str, int]]:
        if not self._outputs:
            return self._remotes
        return self._outputs + [a for a in self._remotes if a not in self._outputs]

    def _remember(self, addr: tuple[str, int]) -> None:
        if addr in self._outputs:
            return
        if self._remotes and self._remotes[-1] == addr:
            return
        if addr in self._remotes:
            self._remotes.remove(addr)
        else:
            self._due.pop("HEARTBEAT", None)  # a new ground station hears from us at once
            self._next_due = -math.inf
        self._remotes.append(addr)
        del self._remotes[:-MAX_REMOTES]

    def _state_at(self, now: float) -> VehicleState:
        if self._state is None:
            self._state = self.vehicle.vehicle_state(now)
        return self._state

    def _boot_ms(self, now: float) -> int:
        return int(max(0.0, now - (self._t0 or 0.0)) * 1000) & 0xFFFFFFFF

    def _unix_us(self, now: float) -> int:
        return int((self._utc0 + max(now, 0.0)) * 1e6)

    def _mission_changed(self, mission_type: int, items: list[MissionItem], now: float) -> None:
        self.vehicle.on_mission_changed(mission_type, items, now)
        self._state = None

    def _prepare_mission(self, mission_type: int, items: list[MissionItem]) -> list[MissionItem]:
        """ArduPilot keeps its own home as item 0 of a mission, whatever was uploaded there."""
        if mission_type != MISSION_TYPE_MISSION or not items:
            return items
        home = self._state_at(self._now).home
        if home is None:
            return items
        lat, lon, alt = home
        first = replace(items[0], frame=mavlink2.MAV_FRAME_GLOBAL, command=mavlink2.MAV_CMD_NAV_WAYPOINT,
                        current=0, autocontinue=1, param1=0.0, param2=0.0, param3=0.0, param4=0.0,
                        x=int(round(lat * 1e7)), y=int(round(lon * 1e7)), z=float(alt))
        return [first, *items[1:]]

    def _guided_item(self, item: MissionItem, now: float) -> int:
        """A MISSION_ITEM(_INT) with current = 2: ArduPilot's guided "fly to" (accepted in GUIDED)."""
        if self._state_at(now).mode != "GUIDED":
            return mavlink2.MAV_MISSION_ERROR
        target = self._target(item.frame, item.x * 1e-7, item.y * 1e-7, item.z, now, radius=0.0,
                              speed=-1.0, change_mode=False)
        result = self.vehicle.on_reposition(target, now)
        self._state = None
        return mavlink2.MAV_MISSION_ACCEPTED if result == MAV_RESULT_ACCEPTED else mavlink2.MAV_MISSION_ERROR

    def _target(self, frame: int, lat: float, lon: float, z: float, now: float, *, radius: float,
                speed: float, change_mode: bool) -> RepositionTarget:
        alt: float | None = None
        if math.isfinite(z) and not (z == 0.0 and frame in RELATIVE_ALT_FRAMES):
            home = self._state_at(now).home
            alt = z + (home[2] if home is not None and frame in RELATIVE_ALT_FRAMES else 0.0)
        return RepositionTarget(lat, lon, alt, radius=radius if math.isfinite(radius) else 0.0,
                                speed=speed if math.isfinite(speed) else -1.0, change_mode=change_mode)

    def _dispatch(self, msg: Any, now: float) -> None:
        if self.missions.handle(msg, now):
            return
        if self.params is not None and self.params.handle(msg, now):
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
        elif kind == "REQUEST_DATA_STREAM":
            if msg.target_system == self.system_id and msg.target_component in (0, self.component_id):
                self._on_data_stream(int(msg.req_stream_id), float(msg.req_message_rate),
                                     int(msg.start_stop))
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

    def _on_data_stream(self, stream: int, rate: float, start: int) -> None:
        """REQUEST_DATA_STREAM: set the rate of an ArduPilot stream group (0 = all); stop = rate 0."""
        groups = list(STREAMS) if stream == mavlink2.MAV_DATA_STREAM_ALL else [stream]
        for g in groups:
            for name in STREAMS.get(g, ()):
                self.rates[name] = rate if start and rate > 0 else 0.0
                self._due.pop(name, None)
        self._next_due = -math.inf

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

    def _cmd_rtl(self, cmd: Command, now: float) -> int:
        return MAV_RESULT_ACCEPTED if self.vehicle.on_set_mode("RTL", now) else MAV_RESULT_DENIED

    def _cmd_loiter(self, cmd: Command, now: float) -> int:
        return MAV_RESULT_ACCEPTED if self.vehicle.on_set_mode("LOITER", now) else MAV_RESULT_DENIED

    def _cmd_arm(self, cmd: Command, now: float) -> int:
        return int(self.vehicle.on_arm(cmd.params[0] >= 0.5, _int(cmd.params[1]) == ARM_FORCE_MAGIC, now))

    def _cmd_set_current(self, cmd: Command, now: float) -> int | tuple[int, Callable[[], None]]:
        seq = _int(cmd.params[0], -1)
        if not 0 <= seq < len(self.missions.items()):
            return MAV_RESULT_DENIED
        if not self.vehicle.on_set_current(seq, now):
            return MAV_RESULT_DENIED
        return MAV_RESULT_ACCEPTED, lambda: self.send_mission_current(now)

    def _cmd_reposition(self, cmd: Command, now: float) -> int:
        p = cmd.params
        if cmd.is_int:
            lat, lon = p[4] * 1e-7, p[5] * 1e-7
            frame = cmd.frame
        else:  # COMMAND_LONG: degrees, altitude above home (ArduPilot converts it so)
            lat, lon = p[4], p[5]
            frame = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT
        if not (math.isfinite(lat) and math.isfinite(lon)) or abs(lat) > 90 or abs(lon) > 180 or (
                lat == 0.0 and lon == 0.0):
            return MAV_RESULT_DENIED
        change = bool(_int(p[1]) & mavlink2.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE)
        target = self._target(frame, lat, lon, p[6], now, radius=p[2], speed=p[0], change_mode=change)
        return int(self.vehicle.on_reposition(target, now))

    def _cmd_change_speed(self, cmd: Command, now: float) -> int:
        speed = cmd.params[1]
        if not math.isfinite(speed):
            return MAV_RESULT_DENIED
        return int(self.vehicle.on_change_speed(_int(cmd.params[0]), float(speed), now))

    def _cmd_fence_enable(self, cmd: Command, now: float) -> int:
        value = _int(cmd.params[0], -1)
        if value not in (0, 1, 2):
            return MAV_RESULT_DENIED
        return int(self.vehicle.on_fence_enable(value, now))

    def _cmd_request_message(self, cmd: Command, now: float) -> int | tuple[int, Callable[[], None]]:
        name = MESSAGE_NAMES.get(_int(cmd.params[0], -1))
        if name is None:
            return MAV_RESULT_UNSUPPORTED
        if name == "HOME_POSITION" and self._state_at(now).home is None:
            return MAV_RESULT_FAILED
        if name in ("NAV_CONTROLLER_OUTPUT", "FENCE_STATUS") and self._build(name, self._state_at(now),
                                                                              now) is None:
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
            self.rates[name] = self._base_rates.get(name, 0.0)
        elif interval_us < 0:
            self.rates[name] = 0.0
        else:
            self.rates[name] = 1e6 / interval_us
        self._due.pop(name, None)
        self._next_due = -math.inf
        return MAV_RESULT_ACCEPTED

    # -- telemetry -------------------------------------------------------------------------------
    def _telemetry(self, now: float) -> None:
        if not (self._remotes or self._outputs):
            return
        current = self.vehicle.current_item(now)
        if current is None:
            current = self._state_at(now).mission_current
        if self._last_current is not None and current != self._last_current:
            self.send(self._mission_current_msg(self._state_at(now)))
            self._due["MISSION_CURRENT"] = now + 1.0 / max(self.rates.get("MISSION_CURRENT", 1.0), 1e-9)
        self._last_current = current
        if now < self._next_due:
            return
        for name, rate in self.rates.items():
            if rate <= 0:
                continue
            due = self._due.get(name)
            if due is not None and now < due:
                continue
            self._send_named(name, now)
            period = 1.0 / rate
            self._due[name] = due + period if due is not None and now - due < period else now + period
        self._next_due = min((self._due.get(n, now) for n, r in self.rates.items() if r > 0),
                             default=math.inf)

    def _send_named(self, name: str, now: float) -> None:
        msg = self._build(name, self._state_at(now), now)
        if msg is not None:
            self.send(msg)

    def _build(self, name: str, s: VehicleState, now: float) -> Any:
        ml = self._ml
        ms = self._boot_ms(now)
        if name == "HEARTBEAT":
            status = mavlink2.MAV_STATE_ACTIVE if s.armed else mavlink2.MAV_STATE_STANDBY
            return ml.MAVLink_heartbeat_message(MAV_TYPE_FIXED_WING, self.autopilot,
                                                base_mode_of(s.mode, s.armed),
                                                custom_mode_of(s.mode, self.autopilot), status, 3)
        if name == "SYS_STATUS":
            present = enabled = SENSORS
            health = SENSORS | GEOFENCE  # ArduPilot: the fence is healthy unless breached
            fence = s.fence if s.fence is not None else self.vehicle.fence_state(now)
            if fence is not None:
                if fence.present or fence.enabled:
                    present |= GEOFENCE
                if fence.enabled:
                    enabled |= GEOFENCE
                if fence.breached:
                    health &= ~GEOFENCE
            current = -1 if s.battery_current < 0 else int(round(s.battery_current * 100))
            return ml.MAVLink_sys_status_message(present, enabled, health, 100,
                                                 int(s.battery_voltage * 1000), current,
                                                 int(s.battery_remaining), 0, 0, 0, 0, 0, 0)
        if name == "GLOBAL_POSITION_INT":
            rel = s.alt_amsl - (s.home[2] if s.home else 0.0)
            hdg = int(round(math.degrees(s.yaw) % 360.0 * 100)) % 36000
            return ml.MAVLink_global_position_int_message(
                ms, _e7(s.lat), _e7(s.lon), int(round(s.alt_amsl * 1000)), int(round(rel * 1000)),
                _i16(s.vn * 100), _i16(s.ve * 100), _i16(s.vd * 100), hdg)
        if name == "GPS_RAW_INT":
            fix = int(s.gps_fix)
            cog = int(round(math.degrees(math.atan2(s.ve, s.vn)) % 360.0 * 100)) % 36000
            return ml.MAVLink_gps_raw_int_message(
                self._unix_us(now) if fix >= GPS_FIX_3D else 0, fix, _e7(s.lat), _e7(s.lon),
                int(round(s.alt_amsl * 1000)), 121, 200, int(round(math.hypot(s.vn, s.ve) * 100)) & 0xFFFF,
                cog, int(s.satellites), int(round(s.alt_amsl * 1000)), 300, 500, 40, 0, 0)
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
        if name == "EXTENDED_SYS_STATE":
            landed = mavlink2.MAV_LANDED_STATE_IN_AIR if s.in_air else mavlink2.MAV_LANDED_STATE_ON_GROUND
            return ml.MAVLink_extended_sys_state_message(mavlink2.MAV_VTOL_STATE_UNDEFINED, landed)
        if name == "SYSTEM_TIME":
            return ml.MAVLink_system_time_message(self._unix_us(now), ms)
        if name == "BATTERY_STATUS":
            cells = [int(s.battery_voltage * 1000)] + [0xFFFF] * 9
            current = -1 if s.battery_current < 0 else int(round(s.battery_current * 100))
            return ml.MAVLink_battery_status_message(0, mavlink2.MAV_BATTERY_FUNCTION_ALL,
                                                     mavlink2.MAV_BATTERY_TYPE_LIPO, 0x7FFF, cells, current,
                                                     -1, -1, int(s.battery_remaining))
        if name == "WIND":
            if s.wind is None:
                return None
            wn, we, wu = s.wind
            # ArduPilot: the direction the wind blows from (deg), horizontal speed, vertical speed
            direction = math.degrees(math.atan2(-we, -wn)) if math.hypot(wn, we) > 1e-6 else 0.0
            return ml.MAVLink_wind_message(direction, math.hypot(wn, we), wu)
        if name == "NAV_CONTROLLER_OUTPUT":
            n = s.nav if s.nav is not None else self.vehicle.nav_output(now)
            if n is None:
                return None
            return ml.MAVLink_nav_controller_output_message(
                math.degrees(n.nav_roll), math.degrees(n.nav_pitch), _deg16(n.nav_bearing),
                _deg16(n.target_bearing), int(min(max(n.wp_dist, 0.0), 65535.0)), n.alt_error, n.aspd_error,
                n.xtrack_error)
        if name == "FENCE_STATUS":
            f = s.fence if s.fence is not None else self.vehicle.fence_state(now)
            if f is None or not (f.present or f.enabled):
                return None
            kind = f.breach_type if f.breached else mavlink2.FENCE_BREACH_NONE
            return ml.MAVLink_fence_status_message(1 if f.breached else 0, f.breach_count & 0xFFFF, kind,
                                                   self._boot_ms(f.breach_time) if f.breach_count else 0, 0)
        if name == "AUTOPILOT_VERSION":
            ardupilot = self.autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA
            version = _version(ARDUPLANE_VERSION if ardupilot else OWN_VERSION)
            caps = CAPABILITIES | (PARAM_CAPABILITY if self.params is not None else 0)
            return ml.MAVLink_autopilot_version_message(caps, version, 0, 0, 0, [0] * 8, [0] * 8,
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


def _deg16(rad: float) -> int:
    d = int(round(math.degrees(rad)))
    return ((d + 180) % 360) - 180


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi
