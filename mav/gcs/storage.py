"""How autopilots store mission items: the item a download gives back for an item uploaded.

A verification by download compares what was uploaded with what the vehicle returns; autopilots
store items in their own formats and give back something else. `stored_item(item, autopilot)`
predicts the returned item (None when no rule applies: compare as uploaded). The rules, measured on
a real ArduPlane 4.7 SITL (see docs/arduplane.md) and taken from PX4's mission storage:

ArduPilot (mission items, mission_type 0; fence and rally items are returned as uploaded):
- item 0 is its own home (not predicted here: `compare` skips it);
- positional commands (waypoint, loiters, takeoff, land, spline waypoint): frame 6 -> 3,
  5 -> 0, 11 -> 10 (the integer frames are returned as their float twins), altitude z kept in
  whole centimetres (float32 product truncated toward zero, as a C cast does);
- every other command (DO_*, CONDITION_*) comes back with frame 0 (MAV_FRAME_GLOBAL);
- NAV_WAYPOINT: param1 0, acceptance radius (param2) and pass distance (param3) as whole metres
  rounded down (at most 255), param4 0;
- NAV_LOITER_UNLIM: radius (param3) a whole number of metres with its sign (the direction bit);
- NAV_LOITER_TIME: param3 only its sign (+-1: the direction);
- DO_CHANGE_SPEED: param1 (speed type) a whole number.
PX4: item 0 comes back with `current` 1 (not compared), NAV_WAYPOINT param3 as 0.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from pymavlink.dialects.v20 import common as mavlink
from rendezvous.mav.missions.items import MISSION_TYPE_MISSION, MissionItem

POSITIONAL = frozenset({
    mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_UNLIM, mavlink.MAV_CMD_NAV_LOITER_TURNS,
    mavlink.MAV_CMD_NAV_LOITER_TIME, mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_CMD_NAV_TAKEOFF,
    mavlink.MAV_CMD_NAV_LOITER_TO_ALT, mavlink.MAV_CMD_NAV_SPLINE_WAYPOINT,
})
ARDUPILOT_FRAMES = {
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_INT: mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
}
BYTE_MAX = 255


def _f32(v: float) -> float:
    return float(np.float32(v))


def _whole_byte(v: float) -> float | None:
    """A non-negative value as ArduPilot's one-byte whole metres (None: not predictable)."""
    v = _f32(v)
    if not math.isfinite(v) or v < 0:
        return None
    return float(min(BYTE_MAX, math.floor(v)))


def _centimetres(z: float) -> float:
    cm = math.trunc(float(np.float32(z) * np.float32(100.0)))
    return _f32(np.float32(cm) / np.float32(100.0))


def ardupilot_stored(item: MissionItem) -> MissionItem | None:
    """The item an ArduPilot vehicle gives back for `item` (None: no rule for it)."""
    if item.mission_type != MISSION_TYPE_MISSION:
        return None
    cmd = item.command
    if cmd not in POSITIONAL:
        out = replace(item, frame=mavlink.MAV_FRAME_GLOBAL)
        if cmd == mavlink.MAV_CMD_DO_CHANGE_SPEED and math.isfinite(item.param1):
            out = replace(out, param1=float(math.trunc(item.param1)))
        return out
    out = replace(item, frame=ARDUPILOT_FRAMES.get(item.frame, item.frame), z=_centimetres(item.z))
    if cmd == mavlink.MAV_CMD_NAV_WAYPOINT:
        p2, p3 = _whole_byte(item.param2), _whole_byte(item.param3)
        if p2 is None or p3 is None:
            return None
        return replace(out, param1=0.0, param2=p2, param3=p3, param4=0.0)
    if cmd == mavlink.MAV_CMD_NAV_LOITER_UNLIM:
        r = _f32(item.param3)
        if not math.isfinite(r):
            return None
        return replace(out, param3=float(math.copysign(math.floor(abs(r)), r)) if r else 0.0)
    if cmd == mavlink.MAV_CMD_NAV_LOITER_TIME:
        r = _f32(item.param3)
        return replace(out, param3=-1.0 if r < 0 else 1.0 if r > 0 else 0.0)
    return out


def px4_stored(item: MissionItem) -> MissionItem | None:
    """The item a PX4 vehicle gives back for `item` (None: no rule for it)."""
    if item.mission_type == MISSION_TYPE_MISSION and item.command == mavlink.MAV_CMD_NAV_WAYPOINT:
        return replace(item, param3=0.0)
    return None


def stored_item(item: MissionItem, autopilot: str) -> MissionItem | None:
    """What `autopilot` ('ardupilot', 'px4', 'generic') returns for `item` (None: as uploaded)."""
    if autopilot == "ardupilot":
        return ardupilot_stored(item)
    if autopilot == "px4":
        return px4_stored(item)
    return None
