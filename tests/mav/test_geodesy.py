"""Local frame <-> WGS-84: round trips, directions and scale against the WGS-84 radii, e7 rounding,
relative altitude and leg lengths."""

from __future__ import annotations

import math

import numpy as np
from rendezvous.mav.missions.geodesy import (
    deg_to_e7,
    e7_to_deg,
    geodetic_points_to_local,
    geodetic_to_local,
    home_of,
    horizontal_distances,
    local_points_to_geodetic,
    local_to_geodetic,
    relative_altitude,
)
from rendezvous.planner.scenario import Origin

ORIGIN = Origin(47.397742, 8.545594, 488.0)
A, F = 6378137.0, 1 / 298.257223563
E2 = F * (2 - F)


def radii(lat_deg: float) -> tuple[float, float]:
    """Meridian (M) and prime-vertical (N) radii of curvature of WGS-84."""
    s = math.sin(math.radians(lat_deg))
    w = 1 - E2 * s * s
    return A * (1 - E2) / w**1.5, A / math.sqrt(w)


def test_origin_maps_to_itself():
    lat, lon, alt = local_to_geodetic(0.0, 0.0, 0.0, ORIGIN)
    assert abs(lat - ORIGIN.lat) < 1e-12 and abs(lon - ORIGIN.lon) < 1e-12
    assert abs(alt - ORIGIN.alt) < 1e-6


def test_north_and_east_scale_match_wgs84_radii():
    m, n = radii(ORIGIN.lat)
    m, n = m + ORIGIN.alt, n + ORIGIN.alt  # the tangent point is ORIGIN.alt above the ellipsoid
    lat, lon, _ = local_to_geodetic(np.array([100.0, 0.0]), np.array([0.0, 100.0]), 0.0, ORIGIN)
    # 100 m north moves the latitude by 100 / M, 100 m east the longitude by 100 / (N cos(lat))
    assert abs(math.radians(lat[0] - ORIGIN.lat) * m - 100.0) < 1e-3
    assert abs(lon[0] - ORIGIN.lon) < 1e-12
    assert abs(math.radians(lon[1] - ORIGIN.lon) * n * math.cos(math.radians(ORIGIN.lat)) - 100.0) < 1e-3
    assert abs(lat[1] - ORIGIN.lat) < 1e-7  # east stays at the same latitude (to 1 cm)


def test_round_trip_vectorized():
    rng = np.random.default_rng(3)
    p = rng.uniform([-8000, -8000, 0], [8000, 8000, 1500], size=(500, 3))
    g = local_points_to_geodetic(p, ORIGIN)
    assert g.shape == (500, 3)
    back = geodetic_points_to_local(g, ORIGIN)
    assert np.max(np.abs(back - p)) < 1e-6
    x, y, h = geodetic_to_local(g[:, 0], g[:, 1], g[:, 2], (ORIGIN.lat, ORIGIN.lon, ORIGIN.alt))
    assert np.max(np.abs(np.column_stack([x, y, h]) - p)) < 1e-6


def test_up_is_the_tangent_normal():
    # a point at h = 0 five kilometres away lies d^2 / 2R above the origin's altitude
    _, _, alt = local_to_geodetic(5000.0, 0.0, 0.0, ORIGIN)
    r = math.sqrt(radii(ORIGIN.lat)[0] * radii(ORIGIN.lat)[1])
    assert abs((alt - ORIGIN.alt) - 5000.0**2 / (2 * r)) < 0.01


def test_e7_rounding_and_relative_altitude():
    assert deg_to_e7(47.12345675).tolist() == 471234568
    assert deg_to_e7([-8.00000004, 8.00000006]).tolist() == [-80000000, 80000001]
    assert e7_to_deg(471234567) == 47.1234567
    assert relative_altitude(600.0, ORIGIN) == 112.0
    assert home_of(ORIGIN) == (47.397742, 8.545594, 488.0)
    assert home_of([1, 2, 3]) == (1.0, 2.0, 3.0)


def test_horizontal_distances():
    p = np.array([[1000.0, 500.0, 150.0], [0.0, 0.0, 100.0], [0.0, 0.0, 300.0], [1000.0, 500.0, 150.0]])
    lat, lon, alt = local_to_geodetic(p[:, 0], p[:, 1], p[:, 2], ORIGIN)
    d = horizontal_distances(lat, lon, alt)
    assert d.shape == (3,)
    assert abs(d[0] - math.hypot(1000, 500)) < 0.02
    assert d[1] < 1e-6  # a climb (at the origin, where up is local vertical) has no length
    assert abs(d[2] - d[0]) < 0.02
    assert horizontal_distances([1.0], [2.0], [3.0]).shape == (0,)
