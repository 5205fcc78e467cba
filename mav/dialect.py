"""The MAVLink constants this project uses, taken from pymavlink's dialect, and the one autopilot map.

Every `MAV_*` value comes from pymavlink's generated MAVLink 2 `ardupilotmega` dialect (which
includes `common`), never written by hand. The modules that build, transfer or serve missions
import the names from here (`rendezvous.mav.missions.items` re-exports the short names its
callers already use, such as `CMD_NAV_WAYPOINT`).

`Autopilot` is the single map between the mission flavours of `--autopilot` ("ardupilot", "px4",
"generic"), the HEARTBEAT's `MAV_AUTOPILOT` value, and the `firmwareType` of a QGroundControl
`.plan` (which is the same `MAV_AUTOPILOT` number).
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as _d

# MAV_FRAME
MAV_FRAME_GLOBAL: int = _d.MAV_FRAME_GLOBAL
MAV_FRAME_LOCAL_NED: int = _d.MAV_FRAME_LOCAL_NED
MAV_FRAME_MISSION: int = _d.MAV_FRAME_MISSION
MAV_FRAME_GLOBAL_RELATIVE_ALT: int = _d.MAV_FRAME_GLOBAL_RELATIVE_ALT
MAV_FRAME_GLOBAL_INT: int = _d.MAV_FRAME_GLOBAL_INT
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: int = _d.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
MAV_FRAME_GLOBAL_TERRAIN_ALT: int = _d.MAV_FRAME_GLOBAL_TERRAIN_ALT
MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: int = _d.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT

# MAV_CMD: mission items
MAV_CMD_NAV_WAYPOINT: int = _d.MAV_CMD_NAV_WAYPOINT
MAV_CMD_NAV_LOITER_UNLIM: int = _d.MAV_CMD_NAV_LOITER_UNLIM
MAV_CMD_NAV_LOITER_TURNS: int = _d.MAV_CMD_NAV_LOITER_TURNS
MAV_CMD_NAV_LOITER_TIME: int = _d.MAV_CMD_NAV_LOITER_TIME
MAV_CMD_NAV_LAND: int = _d.MAV_CMD_NAV_LAND
MAV_CMD_NAV_TAKEOFF: int = _d.MAV_CMD_NAV_TAKEOFF
MAV_CMD_NAV_LOITER_TO_ALT: int = _d.MAV_CMD_NAV_LOITER_TO_ALT
MAV_CMD_NAV_SPLINE_WAYPOINT: int = _d.MAV_CMD_NAV_SPLINE_WAYPOINT
MAV_CMD_NAV_LAST: int = _d.MAV_CMD_NAV_LAST  # commands below it are NAV items
MAV_CMD_DO_CHANGE_SPEED: int = _d.MAV_CMD_DO_CHANGE_SPEED
MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION: int = _d.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION: int = _d.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION

# MAV_CMD: commands
MAV_CMD_DO_SET_MODE: int = _d.MAV_CMD_DO_SET_MODE
MAV_CMD_DO_SET_MISSION_CURRENT: int = _d.MAV_CMD_DO_SET_MISSION_CURRENT
MAV_CMD_MISSION_START: int = _d.MAV_CMD_MISSION_START
MAV_CMD_COMPONENT_ARM_DISARM: int = _d.MAV_CMD_COMPONENT_ARM_DISARM
MAV_CMD_REQUEST_MESSAGE: int = _d.MAV_CMD_REQUEST_MESSAGE
MAV_CMD_GET_HOME_POSITION: int = _d.MAV_CMD_GET_HOME_POSITION
MAV_CMD_SET_MESSAGE_INTERVAL: int = _d.MAV_CMD_SET_MESSAGE_INTERVAL
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: int = _d.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES

# SPEED_TYPE (DO_CHANGE_SPEED param1)
SPEED_TYPE_AIRSPEED: int = _d.SPEED_TYPE_AIRSPEED
SPEED_TYPE_GROUNDSPEED: int = _d.SPEED_TYPE_GROUNDSPEED

# MAV_MISSION_TYPE
MAV_MISSION_TYPE_MISSION: int = _d.MAV_MISSION_TYPE_MISSION
MAV_MISSION_TYPE_FENCE: int = _d.MAV_MISSION_TYPE_FENCE
MAV_MISSION_TYPE_RALLY: int = _d.MAV_MISSION_TYPE_RALLY
MAV_MISSION_TYPE_ALL: int = _d.MAV_MISSION_TYPE_ALL

# MAV_MISSION_RESULT
MAV_MISSION_ACCEPTED: int = _d.MAV_MISSION_ACCEPTED
MAV_MISSION_ERROR: int = _d.MAV_MISSION_ERROR
MAV_MISSION_INVALID_SEQUENCE: int = _d.MAV_MISSION_INVALID_SEQUENCE
MAV_MISSION_OPERATION_CANCELLED: int = _d.MAV_MISSION_OPERATION_CANCELLED
MAV_MISSION_UNSUPPORTED_FRAME: int = _d.MAV_MISSION_UNSUPPORTED_FRAME
MAV_MISSION_UNSUPPORTED: int = _d.MAV_MISSION_UNSUPPORTED
MAV_MISSION_NO_SPACE: int = _d.MAV_MISSION_NO_SPACE
MAV_MISSION_INVALID: int = _d.MAV_MISSION_INVALID
MAV_MISSION_DENIED: int = _d.MAV_MISSION_DENIED

# MAV_RESULT
MAV_RESULT_ACCEPTED: int = _d.MAV_RESULT_ACCEPTED
MAV_RESULT_TEMPORARILY_REJECTED: int = _d.MAV_RESULT_TEMPORARILY_REJECTED
MAV_RESULT_DENIED: int = _d.MAV_RESULT_DENIED
MAV_RESULT_UNSUPPORTED: int = _d.MAV_RESULT_UNSUPPORTED
MAV_RESULT_FAILED: int = _d.MAV_RESULT_FAILED
MAV_RESULT_IN_PROGRESS: int = _d.MAV_RESULT_IN_PROGRESS

# HEARTBEAT
MAV_TYPE_FIXED_WING: int = _d.MAV_TYPE_FIXED_WING
MAV_TYPE_GCS: int = _d.MAV_TYPE_GCS
MAV_AUTOPILOT_GENERIC: int = _d.MAV_AUTOPILOT_GENERIC
MAV_AUTOPILOT_ARDUPILOTMEGA: int = _d.MAV_AUTOPILOT_ARDUPILOTMEGA
MAV_AUTOPILOT_PX4: int = _d.MAV_AUTOPILOT_PX4
MAV_AUTOPILOT_INVALID: int = _d.MAV_AUTOPILOT_INVALID
MAV_STATE_ACTIVE: int = _d.MAV_STATE_ACTIVE
MAV_MODE_FLAG_SAFETY_ARMED: int = _d.MAV_MODE_FLAG_SAFETY_ARMED
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: int = _d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
MAV_MODE_FLAG_AUTO_ENABLED: int = _d.MAV_MODE_FLAG_AUTO_ENABLED
MAV_MODE_FLAG_GUIDED_ENABLED: int = _d.MAV_MODE_FLAG_GUIDED_ENABLED
MAV_MODE_FLAG_STABILIZE_ENABLED: int = _d.MAV_MODE_FLAG_STABILIZE_ENABLED
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED: int = _d.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
MAV_PROTOCOL_CAPABILITY_MISSION_INT: int = _d.MAV_PROTOCOL_CAPABILITY_MISSION_INT

# MISSION_STATE (MISSION_CURRENT.mission_state)
MISSION_STATE_NO_MISSION: int = _d.MISSION_STATE_NO_MISSION
MISSION_STATE_NOT_STARTED: int = _d.MISSION_STATE_NOT_STARTED
MISSION_STATE_ACTIVE: int = _d.MISSION_STATE_ACTIVE
MISSION_STATE_PAUSED: int = _d.MISSION_STATE_PAUSED
MISSION_STATE_COMPLETE: int = _d.MISSION_STATE_COMPLETE
PLANE_MODE_AUTO: int = _d.PLANE_MODE_AUTO

# messages requested by id (MAV_CMD_REQUEST_MESSAGE param1)
MAVLINK_MSG_ID_HEARTBEAT: int = _d.MAVLINK_MSG_ID_HEARTBEAT
MAVLINK_MSG_ID_HOME_POSITION: int = _d.MAVLINK_MSG_ID_HOME_POSITION
MAVLINK_MSG_ID_GLOBAL_POSITION_INT: int = _d.MAVLINK_MSG_ID_GLOBAL_POSITION_INT

# frames whose x / y are latitude / longitude (deg * 1e7 in the _INT messages)
GLOBAL_FRAMES = frozenset({MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_INT,
                           MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV_FRAME_GLOBAL_TERRAIN_ALT,
                           MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})
# frames whose altitude is above home
RELATIVE_FRAMES = frozenset({MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
# frames whose altitude is above mean sea level
AMSL_FRAMES = frozenset({MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT})


def enum_entries(enum: str) -> dict[int, str]:
    """Value -> name of one of the dialect's enums (e.g. 'MAV_FRAME'), without its _ENUM_END."""
    return {int(k): v.name for k, v in _d.enums.get(enum, {}).items() if not v.name.endswith("_ENUM_END")}


@dataclass(frozen=True)
class Autopilot:
    """One mission flavour: its `--autopilot` name, HEARTBEAT `MAV_AUTOPILOT` and .plan firmwareType."""

    name: str
    mav_autopilot: int
    home_at_seq0: bool  # the vehicle keeps its home position as mission item 0

    @property
    def firmware_type(self) -> int:
        """QGroundControl's `firmwareType` in a .plan: the MAV_AUTOPILOT value."""
        return self.mav_autopilot


ARDUPILOT = Autopilot("ardupilot", MAV_AUTOPILOT_ARDUPILOTMEGA, home_at_seq0=True)
PX4 = Autopilot("px4", MAV_AUTOPILOT_PX4, home_at_seq0=False)
GENERIC = Autopilot("generic", MAV_AUTOPILOT_GENERIC, home_at_seq0=False)
AUTOPILOT_TABLE: tuple[Autopilot, ...] = (ARDUPILOT, PX4, GENERIC)
AUTOPILOTS: tuple[str, ...] = tuple(a.name for a in AUTOPILOT_TABLE)  # the choices of --autopilot


def autopilot(name: str | None) -> Autopilot:
    """The flavour called `name` (None: generic); `ValueError` naming the choices otherwise."""
    for a in AUTOPILOT_TABLE:
        if a.name == (name or "generic"):
            return a
    raise ValueError(f"unknown autopilot {name!r}; expected one of {AUTOPILOTS}")


def autopilot_of(mav_autopilot: int) -> Autopilot:
    """The flavour of a HEARTBEAT's `MAV_AUTOPILOT` (or a .plan firmwareType); generic when unknown."""
    for a in AUTOPILOT_TABLE:
        if a.mav_autopilot == int(mav_autopilot):
            return a
    return GENERIC
