"""Local frame <-> WGS-84: x north, y east, h up (metres, around the scenario origin) to latitude,
longitude (degrees) and altitude above mean sea level (metres), both ways, vectorized (pymap3d).

The local frame is the East-North-Up tangent plane at the origin (pymap3d `enu2geodetic` with
e = y, n = x, u = h); the origin's altitude is AMSL and is used as the height of the tangent
point, so altitudes come out AMSL. Note that "up" is the tangent-plane normal: a point at
constant h a distance d from the origin lies d^2 / (2 R) higher above the ellipsoid (0.6 m at
2.8 km, 2.5 m at 5.6 km); `geodetic_to_local` undoes it exactly, so the round trip is exact.

Home is the scenario origin: altitude relative to home = AMSL - home altitude. MAVLink stores
lat/lon as integers deg * 1e7 (`deg_to_e7`, `e7_to_deg`) and altitudes as float32.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pymap3d

Home = tuple[float, float, float]  # lat (deg), lon (deg), alt AMSL (m)


def home_of(origin: Any) -> Home:
    """(lat, lon, alt AMSL) of an `Origin`-like object (attributes lat/lon/alt) or a 3-sequence."""
    if hasattr(origin, "lat"):
        return float(origin.lat), float(origin.lon), float(origin.alt)
    lat, lon, alt = origin
    return float(lat), float(lon), float(alt)


def local_to_geodetic(x: Any, y: Any, h: Any, origin: Any
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local x north, y east, h up (m) -> lat, lon (deg), alt AMSL (m); arrays broadcast."""
    lat0, lon0, alt0 = home_of(origin)
    lat, lon, alt = pymap3d.enu2geodetic(np.asarray(y, dtype=float), np.asarray(x, dtype=float),
                                         np.asarray(h, dtype=float), lat0, lon0, alt0)
    return np.asarray(lat), np.asarray(lon), np.asarray(alt)


def geodetic_to_local(lat: Any, lon: Any, alt: Any, origin: Any
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """lat, lon (deg), alt AMSL (m) -> local x north, y east, h up (m); arrays broadcast."""
    lat0, lon0, alt0 = home_of(origin)
    e, n, u = pymap3d.geodetic2enu(np.asarray(lat, dtype=float), np.asarray(lon, dtype=float),
                                   np.asarray(alt, dtype=float), lat0, lon0, alt0)
    return np.asarray(n), np.asarray(e), np.asarray(u)


def local_points_to_geodetic(points: np.ndarray, origin: Any) -> np.ndarray:
    """(N, 3) local x, y, h -> (N, 3) lat, lon, alt AMSL."""
    p = np.asarray(points, dtype=float)
    return np.column_stack(local_to_geodetic(p[:, 0], p[:, 1], p[:, 2], origin))


def geodetic_points_to_local(points: np.ndarray, origin: Any) -> np.ndarray:
    """(N, 3) lat, lon, alt AMSL -> (N, 3) local x, y, h."""
    p = np.asarray(points, dtype=float)
    return np.column_stack(geodetic_to_local(p[:, 0], p[:, 1], p[:, 2], origin))


def deg_to_e7(deg: Any) -> np.ndarray:
    """Degrees -> MAVLink integer degrees * 1e7 (rounded to nearest)."""
    return np.rint(np.asarray(deg, dtype=float) * 1e7).astype(np.int64)


def e7_to_deg(e7: Any) -> np.ndarray:
    return np.asarray(e7, dtype=np.int64) / 1e7


def relative_altitude(alt_amsl: Any, home: Any) -> np.ndarray:
    """Altitude above home (m) = AMSL - home altitude."""
    return np.asarray(alt_amsl, dtype=float) - home_of(home)[2]


def horizontal_distances(lat: Any, lon: Any, alt: Any) -> np.ndarray:
    """Horizontal length (m) of each leg between consecutive points (N,) -> (N - 1,).

    The east/north components of each point in the tangent plane of the previous one: the
    distance a ground speed refers to. Both the mission builder and the schedule recovery use
    this, so a leg's time is exactly length / ground speed on both sides.
    """
    lat, lon, alt = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (lat, lon, alt))
    if len(lat) < 2:
        return np.zeros(0)
    e, n, _ = pymap3d.geodetic2enu(lat[1:], lon[1:], alt[1:], lat[:-1], lon[:-1], alt[:-1])
    return np.hypot(np.asarray(e), np.asarray(n))
