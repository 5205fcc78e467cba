"""Mission items on the wire: `MissionItem` <-> MISSION_ITEM_INT / MISSION_ITEM messages, and the
names of MAVLink result codes.

Both sides of the mission protocol (the vehicle's `rendezvous.mav.vehicle.mission_server` and the ground
station's
`rendezvous.mav.gcs.protocol`) convert here, so that the float32 / integer rounding is the same everywhere.
MISSION_ITEM (the deprecated float form) carries lat/lon in degrees for global frames and metres
for local frames; MISSION_ITEM_INT carries deg * 1e7 and metres * 1e4.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from rendezvous.mav.dialect import (
    GLOBAL_FRAMES,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    MAV_FRAME_MISSION,
    MAV_MISSION_TYPE_ALL,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    MAV_MISSION_TYPE_RALLY,
    enum_entries,
)
from rendezvous.mav.links import mavlink_module
from rendezvous.mav.missions.items import MissionItem

# frames whose x/y are local metres: every other frame of the dialect but MAV_FRAME_MISSION
LOCAL_FRAMES = frozenset(set(enum_entries("MAV_FRAME")) - GLOBAL_FRAMES - {MAV_FRAME_MISSION})
# the same reference, float and integer flavours
FRAME_EQUIVALENT = {MAV_FRAME_GLOBAL: MAV_FRAME_GLOBAL_INT, MAV_FRAME_GLOBAL_INT: MAV_FRAME_GLOBAL_INT,
                    MAV_FRAME_GLOBAL_RELATIVE_ALT: MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                    MAV_FRAME_GLOBAL_TERRAIN_ALT: MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
                    MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: MAV_FRAME_GLOBAL_TERRAIN_ALT_INT}

MISSION_TYPE_NAMES = {MAV_MISSION_TYPE_MISSION: "mission", MAV_MISSION_TYPE_FENCE: "fence",
                      MAV_MISSION_TYPE_RALLY: "rally", MAV_MISSION_TYPE_ALL: "all"}


def f32(value: float) -> float:
    """A value as stored in a MAVLink float field."""
    return float(np.float32(value))


def _enum_name(enum: str, code: int) -> str:
    return enum_entries(enum).get(int(code), f"{enum} {int(code)}")


def mission_result_name(code: int) -> str:
    """`MAV_MISSION_RESULT` code -> its name, e.g. 4 -> 'MAV_MISSION_NO_SPACE'."""
    return _enum_name("MAV_MISSION_RESULT", code)


def command_result_name(code: int) -> str:
    """`MAV_RESULT` code -> its name, e.g. 2 -> 'MAV_RESULT_DENIED'."""
    return _enum_name("MAV_RESULT", code)


def command_name(command: int) -> str:
    return _enum_name("MAV_CMD", command)


def mission_type_name(mission_type: int) -> str:
    return MISSION_TYPE_NAMES.get(int(mission_type), f"mission type {int(mission_type)}")


def item_from_msg(msg: Any) -> MissionItem:
    """A MISSION_ITEM_INT or MISSION_ITEM message as a `MissionItem` (integer coordinates)."""
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM":
        if msg.frame in GLOBAL_FRAMES:
            x, y = round(x * 1e7), round(y * 1e7)
        elif msg.frame in LOCAL_FRAMES:
            x, y = round(x * 1e4), round(y * 1e4)
        else:
            x, y = (round(x), round(y)) if math.isfinite(x) and math.isfinite(y) else (0, 0)
    return MissionItem(seq=int(msg.seq), frame=int(msg.frame), command=int(msg.command),
                       current=int(msg.current), autocontinue=int(msg.autocontinue),
                       param1=float(msg.param1), param2=float(msg.param2), param3=float(msg.param3),
                       param4=float(msg.param4), x=int(x), y=int(y), z=float(msg.z),
                       mission_type=int(getattr(msg, "mission_type", 0)))


def item_int_msg(item: MissionItem, target_system: int, target_component: int,
                 mission_type: int | None = None) -> Any:
    """The MISSION_ITEM_INT message carrying `item`."""
    ml = mavlink_module()
    return ml.MAVLink_mission_item_int_message(
        target_system, target_component, item.seq, item.frame, item.command, item.current,
        item.autocontinue, item.param1, item.param2, item.param3, item.param4, int(item.x), int(item.y),
        item.z, item.mission_type if mission_type is None else mission_type)


def item_float_msg(item: MissionItem, target_system: int, target_component: int,
                   mission_type: int | None = None) -> Any:
    """The deprecated MISSION_ITEM message carrying `item` (answer to the older MISSION_REQUEST)."""
    ml = mavlink_module()
    if item.frame in GLOBAL_FRAMES:
        x, y = item.x * 1e-7, item.y * 1e-7
    elif item.frame in LOCAL_FRAMES:
        x, y = item.x * 1e-4, item.y * 1e-4
    else:
        x, y = float(item.x), float(item.y)
    return ml.MAVLink_mission_item_message(
        target_system, target_component, item.seq, item.frame, item.command, item.current,
        item.autocontinue, item.param1, item.param2, item.param3, item.param4, x, y, item.z,
        item.mission_type if mission_type is None else mission_type)


def on_wire(item: MissionItem) -> MissionItem:
    """`item` rounded as MISSION_ITEM_INT stores it (float32 params and z)."""
    return MissionItem(seq=item.seq, frame=item.frame, command=item.command, current=item.current,
                       autocontinue=item.autocontinue, param1=f32(item.param1), param2=f32(item.param2),
                       param3=f32(item.param3), param4=f32(item.param4), x=int(item.x), y=int(item.y),
                       z=f32(item.z), mission_type=item.mission_type)
