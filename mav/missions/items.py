"""Mission items as plain data: the fields of MAVLink MISSION_ITEM_INT, and short names for the constants.

Everything that builds, exports, uploads, downloads or flies a mission passes lists of
`MissionItem`. Coordinates follow MISSION_ITEM_INT: x = lat * 1e7, y = lon * 1e7 (integers) for
global frames, z altitude in metres (float). Params are float32 on the wire.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from rendezvous.mav.dialect import (
    AUTOPILOTS,
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_MISSION,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    MAV_MISSION_TYPE_RALLY,
    SPEED_TYPE_AIRSPEED,
    SPEED_TYPE_GROUNDSPEED,
)

# Short names for the dialect's values (rendezvous.mav.dialect), as the mission code spells them.
FRAME_GLOBAL = MAV_FRAME_GLOBAL
FRAME_MISSION = MAV_FRAME_MISSION
FRAME_GLOBAL_RELATIVE_ALT = MAV_FRAME_GLOBAL_RELATIVE_ALT
FRAME_GLOBAL_INT = MAV_FRAME_GLOBAL_INT
FRAME_GLOBAL_RELATIVE_ALT_INT = MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
CMD_NAV_WAYPOINT = MAV_CMD_NAV_WAYPOINT
CMD_NAV_LOITER_UNLIM = MAV_CMD_NAV_LOITER_UNLIM
CMD_NAV_LOITER_TIME = MAV_CMD_NAV_LOITER_TIME
CMD_DO_CHANGE_SPEED = MAV_CMD_DO_CHANGE_SPEED
CMD_NAV_FENCE_CIRCLE_INCLUSION = MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
CMD_NAV_FENCE_CIRCLE_EXCLUSION = MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
MISSION_TYPE_MISSION = MAV_MISSION_TYPE_MISSION
MISSION_TYPE_FENCE = MAV_MISSION_TYPE_FENCE
MISSION_TYPE_RALLY = MAV_MISSION_TYPE_RALLY
SPEED_AIRSPEED = SPEED_TYPE_AIRSPEED  # DO_CHANGE_SPEED param1
SPEED_GROUNDSPEED = SPEED_TYPE_GROUNDSPEED

__all__ = ["AUTOPILOTS", "CMD_DO_CHANGE_SPEED", "CMD_NAV_FENCE_CIRCLE_EXCLUSION",
           "CMD_NAV_FENCE_CIRCLE_INCLUSION", "CMD_NAV_LOITER_TIME", "CMD_NAV_LOITER_UNLIM",
           "CMD_NAV_WAYPOINT", "FRAME_GLOBAL", "FRAME_GLOBAL_INT", "FRAME_GLOBAL_RELATIVE_ALT",
           "FRAME_GLOBAL_RELATIVE_ALT_INT", "FRAME_MISSION", "MISSION_TYPE_FENCE", "MISSION_TYPE_MISSION",
           "MISSION_TYPE_RALLY", "SPEED_AIRSPEED", "SPEED_GROUNDSPEED", "MissionItem"]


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
