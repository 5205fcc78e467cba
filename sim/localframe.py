"""The scenario's local frame (x north, y east, h up, metres) around the origin, fast and exact.

The SITL converts every aircraft's geodetic position to local metres at every step, so the
conversion is written as plain scalar float arithmetic (WGS84 ellipsoid, geodetic -> ECEF ->
local NED tangent plane at the origin). It is the same transformation as pymap3d's
`geodetic2ned` / `ned2geodetic` with h = -down (the tests check it against pymap3d).
"""

from __future__ import annotations

import math

import pymap3d

A = 6378137.0  # WGS84 semi-major axis (m)
F = 1.0 / 298.257223563
E2 = F * (2.0 - F)


class LocalFrame:
    """Tangent-plane frame at (lat0, lon0, alt0): x north, y east, h up (m)."""

    def __init__(self, lat0: float, lon0: float, alt0: float) -> None:
        self.lat0, self.lon0, self.alt0 = float(lat0), float(lon0), float(alt0)
        self._x0, self._y0, self._z0 = _ecef(self.lat0, self.lon0, self.alt0)
        p, l0 = math.radians(self.lat0), math.radians(self.lon0)
        self._sp, self._cp = math.sin(p), math.cos(p)
        self._sl, self._cl = math.sin(l0), math.cos(l0)

    def to_local(self, lat: float, lon: float, alt: float) -> tuple[float, float, float]:
        """Geodetic (deg, deg, m above the ellipsoid) -> local (x north, y east, h up)."""
        x, y, z = _ecef(lat, lon, alt)
        dx, dy, dz = x - self._x0, y - self._y0, z - self._z0
        sp, cp, sl, cl = self._sp, self._cp, self._sl, self._cl
        t = cl * dx + sl * dy
        north = -sp * t + cp * dz
        east = -sl * dx + cl * dy
        up = cp * t + sp * dz
        return north, east, up

    def to_geodetic(self, x: float, y: float, h: float) -> tuple[float, float, float]:
        """Local (x north, y east, h up) -> geodetic (lat deg, lon deg, alt m)."""
        lat, lon, alt = pymap3d.ned2geodetic(x, y, -h, self.lat0, self.lon0, self.alt0)
        return float(lat), float(lon), float(alt)


def _ecef(lat: float, lon: float, alt: float) -> tuple[float, float, float]:
    p, lam = math.radians(lat), math.radians(lon)
    sp, cp = math.sin(p), math.cos(p)
    n = A / math.sqrt(1.0 - E2 * sp * sp)
    r = (n + alt) * cp
    return r * math.cos(lam), r * math.sin(lam), (n * (1.0 - E2) + alt) * sp
