"""The SITL's fast local-frame conversion agrees with the mission code's (rendezvous.mav.missions.geodesy,
pymap3d)."""

from __future__ import annotations

import numpy as np
from rendezvous.mav.missions.geodesy import geodetic_to_local, local_to_geodetic
from rendezvous.sim.localframe import LocalFrame

ORIGIN = (47.397742, 8.545594, 488.0)


def test_to_local_matches_mav_geodesy_to_a_millimetre():
    rng = np.random.default_rng(1)
    frame = LocalFrame(*ORIGIN)
    pts = np.column_stack([rng.uniform(-8000, 8000, 50), rng.uniform(-8000, 8000, 50),
                           rng.uniform(-300, 800, 50)])
    lat, lon, alt = local_to_geodetic(pts[:, 0], pts[:, 1], pts[:, 2], ORIGIN)
    ours = np.array([frame.to_local(a, b, c) for a, b, c in zip(lat, lon, alt, strict=True)])
    assert np.max(np.abs(ours - pts)) < 1e-3
    x, y, h = geodetic_to_local(lat, lon, alt, ORIGIN)
    assert np.max(np.abs(ours - np.column_stack([x, y, h]))) < 1e-3


def test_round_trip_and_curvature():
    frame = LocalFrame(*ORIGIN)
    lat, lon, alt = frame.to_geodetic(5600.0, -300.0, 12.0)
    assert np.allclose(frame.to_local(lat, lon, alt), (5600.0, -300.0, 12.0), atol=1e-6)
    # constant h far from the origin lies higher above the ellipsoid (tangent plane)
    assert 2.0 < alt - (ORIGIN[2] + 12.0) < 3.0
