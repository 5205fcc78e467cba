"""Geofence items from a scenario: obstacles as exclusion circles, optionally the rendezvous zone as
an inclusion circle (mission_type fence).

Each circle is one MISSION_ITEM_INT: MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION (5004) or _INCLUSION
(5003), frame MAV_FRAME_GLOBAL, param1 the radius (m), x/y the centre (deg * 1e7), z = 0,
autocontinue 0; seqs from 0 with the first item current, exactly as MAVSDK's QGroundControl
importer produces them.
Note that an inclusion circle means "stay inside": the UAVs start outside the zone, so the zone
circle is for display and planning tools, not for a vehicle that flies the approach.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from rendezvous.mav.missions.geodesy import deg_to_e7, home_of, local_to_geodetic
from rendezvous.mav.missions.items import (
    CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    CMD_NAV_FENCE_CIRCLE_INCLUSION,
    FRAME_GLOBAL,
    MISSION_TYPE_FENCE,
    MissionItem,
)
from rendezvous.planner.scenario import Scenario


@dataclass(frozen=True)
class FenceCircle:
    lat: float  # deg
    lon: float  # deg
    radius: float  # m
    inclusion: bool


def fence_circles(scenario: Scenario, zone: bool = False) -> list[FenceCircle]:
    """Obstacles (exclusion), then the zone (inclusion) when `zone`, as geodetic circles."""
    centres = [(o.center, o.radius, False) for o in scenario.obstacles]
    if zone:
        centres.append((scenario.zone.center, scenario.zone.radius, True))
    out = []
    for (cx, cy), r, inclusion in centres:
        lat, lon, _ = local_to_geodetic(cx, cy, 0.0, home_of(scenario.origin))
        out.append(FenceCircle(float(lat), float(lon), float(r), inclusion))
    return out


def circle_items(circles: list[FenceCircle]) -> list[MissionItem]:
    items = []
    for k, c in enumerate(circles):
        cmd = CMD_NAV_FENCE_CIRCLE_INCLUSION if c.inclusion else CMD_NAV_FENCE_CIRCLE_EXCLUSION
        items.append(MissionItem(seq=k, frame=FRAME_GLOBAL, command=cmd, current=1 if k == 0 else 0,
                                 autocontinue=0,
                                 param1=float(np.float32(c.radius)), x=int(deg_to_e7(c.lat)),
                                 y=int(deg_to_e7(c.lon)), mission_type=MISSION_TYPE_FENCE))
    return items


def fence_items(scenario: Scenario, zone: bool = False) -> list[MissionItem]:
    """The scenario's geofence as fence-type mission items."""
    return circle_items(fence_circles(scenario, zone))


def items_circles(items: list[MissionItem]) -> list[FenceCircle]:
    """Circle fence items back to circles (other fence items are not circles and are skipped)."""
    out = []
    for it in items:
        if it.command in (CMD_NAV_FENCE_CIRCLE_EXCLUSION, CMD_NAV_FENCE_CIRCLE_INCLUSION):
            out.append(FenceCircle(it.lat, it.lon, float(it.param1),
                                   it.command == CMD_NAV_FENCE_CIRCLE_INCLUSION))
    return out
