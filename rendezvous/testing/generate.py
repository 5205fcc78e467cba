"""Generated scenarios for benchmarks and tests: N UAVs on a ring around a zone, a grid formation,
and optionally a ring of obstacles between the UAVs and the zone. Built in the file form and
validated by `scenario_from_dict`, so a generated scenario is as checked as a loaded one."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rendezvous.planner.scenario import Scenario, scenario_from_dict


def grid_offsets(n: int, spacing: float) -> list[list[float]]:
    """n points on a near-square grid (rows along north), point 1 at (0, 0)."""
    cols = math.ceil(math.sqrt(n))
    pts = [[-(k // cols) * spacing, (k % cols) * spacing] for k in range(n)]
    return pts


def ring_scenario_dict(n: int, seed: int = 0, obstacles: int = 0, ring_radius: float | None = None,
                       spacing: float = 130.0, rendezvous_time: float | None = None,
                       intervals: int = 40) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    offsets = grid_offsets(n, spacing)
    arr = np.array(offsets)
    extent = float(np.max(np.linalg.norm(arr - arr.mean(axis=0), axis=1)))
    zone_r = max(400.0, extent + 250.0)
    ring = ring_radius if ring_radius is not None else max(2000.0, zone_r * 3.0)
    center = (4000.0, 2500.0)
    uavs = []
    for i in range(n):
        ang = 2 * math.pi * i / n + rng.uniform(-0.2, 0.2) * (2 * math.pi / n)
        rad = ring * rng.uniform(0.9, 1.1)
        x = center[0] + rad * math.cos(ang)
        y = center[1] + rad * math.sin(ang)
        inward = math.degrees(math.atan2(center[1] - y, center[0] - x))
        uavs.append({"id": i + 1, "position": [round(x, 1), round(y, 1),
                                               round(float(rng.uniform(400, 600)), 1)],
                     "speed": 30.0, "course": round(inward + float(rng.uniform(-90, 90)), 1),
                     "flight_path_angle": 0.0})
    obs = []
    for k in range(obstacles):
        ang = 2 * math.pi * (k + 0.5) / obstacles
        rad = 0.5 * (ring + zone_r)
        obs.append({"center": [round(center[0] + rad * math.cos(ang), 1),
                               round(center[1] + rad * math.sin(ang), 1)],
                    "radius": round(min(250.0, 0.25 * 2 * math.pi * rad / obstacles), 1)})
    tf = rendezvous_time if rendezvous_time is not None else round(1.35 * ring / 30.0, 0)
    return {
        "name": f"ring-{n}", "rendezvous_time": tf, "intervals": intervals, "separation": 100.0,
        "origin": {"lat": 47.397742, "lon": 8.545594, "alt": 488.0},
        "zone": {"center": list(center), "radius": round(zone_r, 1)},
        "formation": {"shape": "custom", "offsets": offsets},
        "final": {"altitude": 500.0, "speed": 30.0, "course": 0.0, "flight_path_angle": 0.0},
        "limits": {"altitude": [200.0, 800.0], "speed": [20.0, 40.0],
                   "flight_path_angle": [-30.0, 30.0], "accel_min": [-5.0, -5.0, -10.0],
                   "accel_max": [10.0, 5.0, 5.0], "separation_margin": 0.0,
                   "obstacle_margin": 0.0},
        "obstacles": obs, "uavs": uavs,
    }


def ring_scenario(n: int, seed: int = 0, **kwargs: Any) -> Scenario:
    return scenario_from_dict(ring_scenario_dict(n, seed, **kwargs), f"<generated ring-{n}>")
