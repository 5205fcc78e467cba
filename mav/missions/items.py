"""Mission items as plain data: the fields of MAVLink MISSION_ITEM_INT, and the constants we use.

Everything that builds, exports, uploads, downloads or flies a mission passes lists of
`MissionItem`. Coordinates follow MISSION_ITEM_INT: x = lat * 1e7, y = lon * 1e7 (integers) for
global frames, z altitude in metres (float). Params are float32 on the wire.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

# MAV_FRAME
FRAME_GLOBAL = 0
FRAME_MISSION = 2
FRAME_GLOBAL_RELATIVE_ALT = 3
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6

# MAV_CMD
CMD_NAV_WAYPOINT = 16
CMD_NAV_LOITER_UNLIM = 17
CMD_NAV_LOITER_TIME = 19
CMD_DO_CHANGE_SPEED = 178
CMD_NAV_FENCE_CIRCLE_INCLUSION = 5003
CMD_NAV_FENCE_CIRCLE_EXCLUSION = 5004

# The autopilot flavours missions are built for (`--autopilot`)
AUTOPILOTS = ("ardupilot", "px4", "generic")

# MAV_MISSION_TYPE
MISSION_TYPE_MISSION = 0
MISSION_TYPE_FENCE = 1
MISSION_TYPE_RALLY = 2

# DO_CHANGE_SPEED param1 (speed type)
SPEED_AIRSPEED = 0
SPEED_GROUNDSPEED = 1


@dataclass(frozen=True)
class MissionItem:
    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0  # lat * 1e7 (global frames)
    y: int = 0  # lon * 1e7
    z: float = 0.0  # altitude (m), meaning set by the frame
    mission_type: int = MISSION_TYPE_MISSION

    @property
    def lat(self) -> float:
        return self.x * 1e-7

    @property
    def lon(self) -> float:
        return self.y * 1e-7

    def with_seq(self, seq: int) -> MissionItem:
        return replace(self, seq=seq)
