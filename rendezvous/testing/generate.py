"""Generated scenarios for benchmarks and tests: N UAVs on a ring around a zone, a grid formation,
and optionally a ring of obstacles between the UAVs and the zone; and the seeded families of the
benchmark suite (`suite_case(index, seed)`: V / line / column / custom formations, spacing equal to
the separation, tight to loose time, obstacles across the direct paths, paper and J3Cub limits,
planned wind, 2 to 20 UAVs). Built in the file form and validated by `scenario_from_dict`, so a
generated scenario is as checked as a loaded one."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from rendezvous.planner.formation import enclosing_circle, named_offsets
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


# ------------------------------------------------------------------------------------------------
# seeded scenario families for `rendezvous bench suite`

PAPER_LIMITS: dict[str, Any] = {
    "altitude": [200.0, 800.0], "speed": [20.0, 40.0], "flight_path_angle": [-30.0, 30.0],
    "accel_min": [-5.0, -5.0, -10.0], "accel_max": [10.0, 5.0, 5.0],
    "separation_margin": 0.0, "obstacle_margin": 0.0,
}
# configs/paper-v-j3cub.toml's [limits]: what the JSBSim J3Cub flies, with its energy-rate table
J3CUB_LIMITS: dict[str, Any] = {
    "altitude": [200.0, 800.0], "speed": [20.0, 40.0], "flight_path_angle": [-5.0, 5.0],
    "accel_min": [-0.5, -5.0, -2.0], "accel_max": [0.5, 5.0, 2.0], "speed_headroom": 3.0,
    "energy_rate": {"speed": [20.0, 25.0, 30.0, 35.0, 40.0], "lateral": [0.0, 5.0],
                    "min": [[-0.66, -0.59, -0.73, -1.06, -1.3], [-0.28, -0.74, -0.83, -1.09, -1.31]],
                    "max": [[0.76, 0.96, 0.94, 0.76, 0.48], [0.58, 0.84, 0.88, 0.74, 0.47]]},
}
# the family each case stresses; every other property is drawn at random
FAMILIES = ("V", "line", "column", "custom", "spacing=R", "tight", "loose", "obstacles", "wind",
            "large")
SEPARATION = 100.0


@dataclass(frozen=True)
class SuiteCase:
    """One generated case: its index, family, the drawn properties and the scenario."""

    index: int
    family: str
    tags: dict[str, Any]
    scenario: Scenario


def _formation(rng: np.random.Generator, shape: str, n: int, at_separation: bool
               ) -> dict[str, Any]:
    R = SEPARATION
    if shape == "V":
        sp = [80.0, 60.0] if at_separation else [round(float(rng.uniform(70, 110)), 0),
                                                   round(float(rng.uniform(55, 80)), 0)]
        if math.hypot(*sp) < R:
            sp = [sp[0], round(math.sqrt(R * R - sp[0] ** 2) + 1.0, 0)]
        return {"shape": "V", "spacing": sp}
    if shape in ("line", "column"):
        return {"shape": shape, "spacing": R if at_separation
                else round(float(rng.uniform(1.05, 1.5)) * R, 0)}
    spacing = R if at_separation else round(float(rng.uniform(1.05, 1.4)) * R, 0)
    if rng.uniform() < 0.5 or at_separation:
        return {"shape": "custom", "offsets": grid_offsets(n, spacing)}
    pts = [[0.0, 0.0]]  # scattered points at least the spacing apart
    radius = spacing * (0.8 * math.sqrt(n) + 0.5)
    while len(pts) < n:
        p = rng.uniform(-radius, radius, 2)
        if all(math.hypot(p[0] - q[0], p[1] - q[1]) >= spacing for q in pts):
            pts.append([round(float(p[0]), 1), round(float(p[1]), 1)])
        radius *= 1.002
    return {"shape": "custom", "offsets": pts}


def _starts(rng: np.random.Generator, n: int, center: np.ndarray, limits: str
            ) -> list[dict[str, Any]]:
    bearing = rng.uniform(0.0, 2 * math.pi)
    spread = math.radians(float(rng.uniform(40, 140)))
    uavs: list[dict[str, Any]] = []
    pts: list[np.ndarray] = []
    dist = float(rng.uniform(1500.0, 3000.0)) + 40.0 * n
    vlo, vhi = (23.0, 37.0) if limits == "j3cub" else (20.0, 40.0)
    while len(uavs) < n:
        ang = bearing + spread * float(rng.uniform(-0.5, 0.5))
        rad = dist * float(rng.uniform(0.8, 1.2))
        p = center + rad * np.array([math.cos(ang), math.sin(ang)])
        if any(np.hypot(*(p - q)) < 2.0 * SEPARATION for q in pts):
            spread = min(2 * math.pi, spread * 1.01)
            continue
        pts.append(p)
        inward = math.degrees(math.atan2(center[1] - p[1], center[0] - p[0]))
        uavs.append({"id": len(uavs) + 1,
                     "position": [round(float(p[0]), 1), round(float(p[1]), 1),
                                  round(float(rng.uniform(450, 550)), 1)],
                     "speed": round(float(rng.uniform(vlo + 3.0, vhi - 3.0)), 1),
                     "course": round((inward + float(rng.uniform(-90, 90))) % 360.0, 1),
                     "flight_path_angle": 0.0})
    return uavs


def _obstacles(rng: np.random.Generator, count: int, uavs: list[dict[str, Any]],
               center: np.ndarray, zone_r: float) -> list[dict[str, Any]]:
    """Obstacles across the direct paths, clear of every start and of the zone."""
    out: list[dict[str, Any]] = []
    for _ in range(200 * count):
        if len(out) >= count:
            break
        u = uavs[int(rng.integers(len(uavs)))]
        p = np.array(u["position"][:2])
        c = p + (center - p) * float(rng.uniform(0.3, 0.7))
        c = c + rng.normal(0.0, 60.0, 2)
        r = float(rng.uniform(100.0, 250.0))
        if np.hypot(*(c - center)) < zone_r + r + 100.0:
            continue
        if any(np.hypot(*(c - np.array(v["position"][:2]))) < r + 150.0 for v in uavs):
            continue
        if any(np.hypot(*(c - np.array(o["center"]))) < r + o["radius"] + 50.0 for o in out):
            continue
        out.append({"center": [round(float(c[0]), 1), round(float(c[1]), 1)],
                    "radius": round(r, 1)})
    return out


def suite_case_dict(index: int, seed: int = 0) -> tuple[str, dict[str, Any], dict[str, Any]]:
    """Case `index` of suite `seed`: (family, drawn properties, scenario in the file form).

    The same (index, seed) always gives the same case, whatever the other cases are.
    """
    rng = np.random.default_rng([seed, index])
    family = FAMILIES[index % len(FAMILIES)]
    limits = "j3cub" if rng.uniform() < 0.5 else "paper"
    shape = {"V": "V", "line": "line", "column": "column", "custom": "custom"}.get(
        family, ("V", "line", "column", "custom")[int(rng.integers(4))])
    n = int(rng.integers(12, 21)) if family == "large" else int(rng.integers(2, 11))
    at_sep = family == "spacing=R" or rng.uniform() < 0.15
    form = _formation(rng, shape, n, at_sep)
    center = np.array([4000.0, 2500.0]) + rng.uniform(-1000.0, 1000.0, 2)
    offs = (np.array(form["offsets"], dtype=float) if shape == "custom"
            else named_offsets(shape, n, tuple(form["spacing"]) if shape == "V" else form["spacing"]))
    fc, frad = enclosing_circle(offs[:, :2])
    zone_r = round(float(np.linalg.norm(fc)) + frad + float(rng.uniform(50.0, 400.0)), 0)
    uavs = _starts(rng, n, center, limits)
    n_obs = int(rng.integers(2, 5)) if family == "obstacles" else int(rng.integers(0, 3))
    obstacles = _obstacles(rng, n_obs, uavs, center, zone_r)
    wind = [0.0, 0.0]
    if family == "wind" or rng.uniform() < 0.2:
        w, a = float(rng.uniform(3.0, 8.0)), float(rng.uniform(0, 2 * math.pi))
        wind = [round(w * math.cos(a), 2), round(w * math.sin(a), 2)]
    if family == "tight":
        slack = float(rng.uniform(0.0, 0.1))
    elif family == "loose":
        slack = float(rng.uniform(0.9, 1.0))
    else:
        slack = float(rng.uniform(0.0, 1.0))
    data: dict[str, Any] = {
        "name": f"suite-{seed}-{index:03d}-{family}", "rendezvous_time": 100.0, "intervals": 40,
        "separation": SEPARATION, "origin": {"lat": 47.397742, "lon": 8.545594, "alt": 488.0},
        "zone": {"center": [round(float(center[0]), 1), round(float(center[1]), 1)],
                 "radius": zone_r},
        "formation": form,
        "final": {"altitude": 500.0, "speed": 30.0,
                  "course": round(float(rng.uniform(0.0, 360.0)), 0), "flight_path_angle": 0.0},
        "limits": dict(J3CUB_LIMITS if limits == "j3cub" else PAPER_LIMITS),
        "obstacles": obstacles, "uavs": uavs, "wind": {"velocity": wind},
    }
    tf = _rendezvous_time(data, slack)
    data["rendezvous_time"] = tf
    data["intervals"] = int(np.clip(round(tf / 2.5), 32, 60))
    tags = {"n": n, "shape": shape, "limits": limits, "spacing_at_separation": at_sep,
            "obstacles": len(obstacles), "wind": bool(any(wind)), "slack": round(slack, 3),
            "zone_radius": zone_r, "final_course": data["final"]["course"]}
    return family, tags, data


def _rendezvous_time(data: dict[str, Any], slack: float) -> float:
    """From tight (the longest assigned Dubins path needs 90 % of the top speed) to loose (40 %
    more time than the longest one needs at the minimum speed)."""
    from rendezvous.planner.assignment import assign

    s = scenario_from_dict(data, "<generated>")
    a = assign(s)
    longest = max(p.length for p in a.paths)
    vlo, vhi = s.limits.planning_speed
    wind = math.hypot(*s.wind)
    tight = longest / (0.9 * vhi - wind)
    loose = 1.4 * longest / vlo
    return round(tight + slack * max(0.0, loose - tight), 1)


def suite_case(index: int, seed: int = 0) -> SuiteCase:
    family, tags, data = suite_case_dict(index, seed)
    return SuiteCase(index=index, family=family, tags=tags,
                     scenario=scenario_from_dict(data, f"<suite seed {seed} case {index}>"))


def suite_cases(count: int, seed: int = 0) -> list[SuiteCase]:
    """The first `count` cases of suite `seed` (the families in turn)."""
    return [suite_case(i, seed) for i in range(count)]
