"""The SITL vehicle's geofence: the uploaded fence items as local shapes, and the breach test.

`Geofence.from_items(items, frame)` reads fence-type mission items (MAVLink's fence protocol):
circles (NAV_FENCE_CIRCLE_INCLUSION / _EXCLUSION, param1 = radius) and polygons (consecutive
NAV_FENCE_POLYGON_VERTEX_INCLUSION / _EXCLUSION items, param1 = the polygon's vertex count).
`breached(x, y)` is ArduPilot's rule: inside any exclusion zone, or outside any inclusion zone
(with several inclusion zones the vehicle has to be inside all of them). Horizontal only: the
altitude fences (FENCE_ALT_MAX / _MIN) are not modelled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rendezvous.mav.missions.items import MissionItem
from rendezvous.sim.localframe import LocalFrame

CIRCLES = {mavlink2.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION: True,
           mavlink2.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION: False}
VERTICES = {mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION: True,
            mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION: False}


def _inside_polygon(x: float, y: float, pts: list[tuple[float, float]]) -> bool:
    inside = False
    n = len(pts)
    for i in range(n):
        (x1, y1), (x2, y2) = pts[i], pts[(i + 1) % n]
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


@dataclass
class Geofence:
    circles: list[tuple[float, float, float, bool]] = field(default_factory=list)  # x, y, r, inclusion
    polygons: list[tuple[list[tuple[float, float]], bool]] = field(default_factory=list)

    @classmethod
    def from_items(cls, items: list[MissionItem], frame: LocalFrame) -> Geofence:
        fence = cls()
        ordered = sorted(items, key=lambda it: it.seq)
        i = 0
        while i < len(ordered):
            it = ordered[i]
            if it.command in CIRCLES:
                x, y, _ = frame.to_local(it.lat, it.lon, frame.alt0)
                fence.circles.append((x, y, abs(float(it.param1)), CIRCLES[it.command]))
                i += 1
            elif it.command in VERTICES:
                count = max(int(it.param1), 1)
                group = [v for v in ordered[i:i + count] if v.command == it.command]
                pts = []
                for v in group:
                    x, y, _ = frame.to_local(v.lat, v.lon, frame.alt0)
                    pts.append((x, y))
                if len(pts) >= 3:
                    fence.polygons.append((pts, VERTICES[it.command]))
                i += max(len(group), 1)
            else:
                i += 1
        return fence

    @property
    def empty(self) -> bool:
        return not self.circles and not self.polygons

    def breached(self, x: float, y: float) -> bool:
        for cx, cy, r, inclusion in self.circles:
            inside = math.hypot(x - cx, y - cy) <= r
            if inside != inclusion:
                return True
        for pts, inclusion in self.polygons:
            if _inside_polygon(x, y, pts) != inclusion:
                return True
        return False
