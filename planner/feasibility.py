"""Feasibility analysis before solving: what no trajectory can satisfy, found in milliseconds.

`analyse(scenario)` returns a `FeasibilityReport`: for each UAV a proven lower bound on its arrival
time in the zone (straight-line distance to the zone at the top planning speed plus the wind, the
acceleration from its initial speed, and the climb at the top flight-path angle), the Dubins estimate
of its earliest arrival at the nearest point, how much path it must stretch to absorb the time at
the minimum speed, and every fatal finding:

- a rendezvous time shorter than some UAV needs to reach the zone;
- a rendezvous time shorter than some UAV needs to turn to the final course, either way round, at
  its largest course rate (each side's lateral acceleration limit over the lowest airspeed);
- two UAVs starting closer than the separation (coincident starts included);
- no placement of the formation inside the zone that keeps every point out of every obstacle;
- a planned wind at or above the minimum planning airspeed;
- a separation of 0;
- a problem whose fine-grid check or convex program would not fit in memory;
- an x/y box too small for the loiter that absorbs extra time.

Refusals use only bounds that hold for every trajectory (so a case the NLP baseline solves is never
refused); estimates (the Dubins arrival, the stretch) are reported, not refused on.
`require_feasible(scenario)` raises `InfeasibleScenario` (an `InputError`: one line, exit 2) naming
the key and the numbers of the first fatal finding.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from rendezvous.planner.assignment import cost_matrix
from rendezvous.planner.formation import enclosing_circle
from rendezvous.planner.scenario import Scenario

from rendezvous.infra.errors import ScenarioError

FINE_DT = 0.05  # s, the fine-grid check's step (rendezvous.planner.fine_check)
MEMORY_FRACTION = 0.5  # of the physical memory a plan may take
PROGRAM_BYTES = 4600.0  # peak bytes per variable and row of the convex program (measured)
ZONE_GRID = 64  # placements per zone diameter searched for a formation clear of obstacles


class InfeasibleScenario(ScenarioError):
    """A scenario no trajectory can satisfy; `report` holds every finding."""

    def __init__(self, source: str | None, key: str, message: str,
                 report: FeasibilityReport) -> None:
        super().__init__(source, key, message)
        self.report = report


@dataclass(frozen=True)
class Finding:
    key: str  # the scenario key at fault, dotted as in the file
    message: str  # one line with the numbers
    fatal: bool = True


@dataclass
class FeasibilityReport:
    findings: list[Finding]
    lower_bound_s: np.ndarray  # (N,) proven lower bound on each UAV's arrival time in the zone
    dubins_arrival_s: np.ndarray  # (N,) Dubins estimate of the earliest arrival at a point
    stretch_m: np.ndarray  # (N,) extra path beyond the shortest Dubins one at the minimum speed
    memory_bytes: float  # estimated peak memory of the plan
    seconds: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def feasible(self) -> bool:
        return not any(f.fatal for f in self.findings)

    @property
    def reasons(self) -> list[str]:
        return [f"{f.key}: {f.message}" for f in self.findings if f.fatal]

    @property
    def warnings(self) -> list[str]:
        return [f"{f.key}: {f.message}" for f in self.findings if not f.fatal]

    def summary(self) -> dict[str, Any]:
        return {"feasible": self.feasible, "reasons": self.reasons, "warnings": self.warnings,
                "lower_bound_s": self.lower_bound_s.tolist(),
                "dubins_arrival_s": self.dubins_arrival_s.tolist(),
                "stretch_m": self.stretch_m.tolist(), "memory_bytes": self.memory_bytes,
                "time_s": self.seconds}


def _min_time(distance: np.ndarray, v0: np.ndarray, vmax: float, accel: float) -> np.ndarray:
    """Least time to cover `distance` from speed v0 with speed <= vmax and dV/dt <= accel."""
    v0 = np.minimum(v0, vmax)
    t_acc = (vmax - v0) / accel
    d_acc = v0 * t_acc + 0.5 * accel * t_acc ** 2
    short = distance <= d_acc
    t_short = (-v0 + np.sqrt(v0 ** 2 + 2.0 * accel * distance)) / accel
    return np.where(short, t_short, t_acc + (distance - d_acc) / np.maximum(vmax, 1e-9))


def lower_bounds(scenario: Scenario) -> np.ndarray:
    """(N,) s: no trajectory brings UAV i into the zone sooner (each bound holds for every plan)."""
    s = scenario
    lim = s.limits
    vhi = lim.planning_speed[1]
    wind = math.hypot(*s.wind)
    p0 = np.array([u.position for u in s.uavs])
    v0 = np.array([u.speed for u in s.uavs])
    to_zone = np.maximum(0.0, np.hypot(p0[:, 0] - s.zone.center[0], p0[:, 1] - s.zone.center[1])
                         - s.zone.radius)
    accel = max(lim.accel_max[0], 1e-6)
    if lim.energy_rate is not None:  # level flight: dV/dt <= the energy-rate maximum
        accel = min(accel, max(float(np.max(lim.energy_rate.maximum)), 1e-6))
    # ground speed <= airspeed + wind; the airspeed ramps from v0 at most at `accel`
    horizontal = _min_time(to_zone, v0 + wind, vhi + wind, accel)
    h_goal = s.final.altitude + s.formation.offsets[:, 2]
    dh = np.min(np.abs(p0[:, 2:3] - h_goal[None, :]), axis=1)
    climb = vhi * math.sin(max(abs(lim.flight_path_angle[0]), abs(lim.flight_path_angle[1])))
    vertical = dh / max(climb, 1e-9)
    return np.maximum(horizontal, vertical)


def turn_times(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """(N,), (N,) s: no trajectory turns UAV i from its start course to the final course sooner
    to the right (chi increasing), and to the left. The course rate is u2 / (V cos gamma): to the
    right at most accel_max[1] / (V_min cos gamma_max), to the left at most -accel_min[1] /
    (V_min cos gamma_max). V_min is the airframe's lowest speed (`limits.speed`, below any
    planning band) or the UAV's start speed if lower, less 1 m/s, and gamma_max is 0.02 rad
    beyond its band: what plans may overshoot between the nodes."""
    s = scenario
    lim = s.limits
    gmax = min(max(abs(lim.flight_path_angle[0]), abs(lim.flight_path_angle[1])) + 0.02, 1.5)
    v0 = np.array([u.speed for u in s.uavs])
    v_low = np.maximum(np.minimum(lim.speed[0], v0) - 1.0, 1.0) * math.cos(gmax)
    chi0 = np.array([u.course for u in s.uavs])
    right = np.mod(s.final.course - chi0, 2.0 * np.pi)  # the turn to the right, in [0, 2 pi)
    with np.errstate(divide="ignore"):
        t_right = np.where(right > 0.0, right * v_low / max(lim.accel_max[1], 0.0), 0.0)
        t_left = np.where(right > 0.0, (2.0 * np.pi - right) * v_low / max(-lim.accel_min[1], 0.0), 0.0)
    return t_right, t_left


def turn_bounds(scenario: Scenario) -> np.ndarray:
    """(N,) s: the least time to turn to the final course, either way round (`turn_times`)."""
    return np.minimum(*turn_times(scenario))


def _formation_clear_of_obstacles(s: Scenario) -> tuple[bool, float]:
    """Whether some placement of the formation in the zone keeps every point out of every obstacle.

    F(p) = max(zone excess, obstacle penetration) over the points is 1-Lipschitz in the placement
    p, so a grid of spacing g proves infeasibility when F > g / sqrt(2) at every grid placement.
    Returns (maybe feasible, the least F found).
    """
    if not s.obstacles:
        return True, -math.inf
    offs = s.formation.offsets[:, :2]
    c = np.array([o.center for o in s.obstacles])
    r = np.array([o.radius for o in s.obstacles])
    zc = np.array(s.zone.center)
    centre, rad = enclosing_circle(offs)
    reach = s.zone.radius + float(np.linalg.norm(centre)) + rad  # placements of point 1 that matter
    g = 2.0 * reach / ZONE_GRID
    ax = np.linspace(-reach, reach, ZONE_GRID + 1)
    px, py = np.meshgrid(ax, ax, indexing="ij")
    p = zc + np.column_stack([px.ravel(), py.ravel()])  # (P, 2) placements of point 1
    pts = p[:, None, :] + offs[None, :, :]  # (P, N, 2)
    zone_excess = np.max(np.linalg.norm(pts - zc, axis=-1), axis=1) - s.zone.radius
    inside = r[None, None, :] - np.linalg.norm(pts[:, :, None, :] - c[None, None], axis=-1)
    f = np.maximum(zone_excess, np.max(inside.reshape(len(p), -1), axis=1))
    best = float(np.min(f))
    return best <= g / math.sqrt(2.0) + 1e-9, best


def memory_estimate(scenario: Scenario) -> float:
    """Bytes the largest arrays of a plan take: the fine-grid re-integration and the program."""
    s = scenario
    n, k, m = s.n, s.intervals, len(s.obstacles)
    pairs = n * (n - 1) // 2
    samples = s.rendezvous_time / FINE_DT + k + 1
    # fine grid: states, controls, derivatives and stage values per UAV, pair distances, clearances
    fine = 8.0 * samples * (n * 24 + 2 * pairs + n * m)
    # the program: dynamics with their sensitivities, avoidance rows, and the solver's factors;
    # PROGRAM_BYTES per variable and row is the measured peak (docs/feasibility.md)
    nv = n * (k + 1) * 9
    rows = n * k * 6 + (pairs + n * m) * (k + 1)
    return fine + PROGRAM_BYTES * (nv + rows)


def physical_memory() -> float:
    try:
        return float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 8.0 * 2 ** 30


def _gib(b: float) -> str:
    return f"{b / 2 ** 30:.3g} GiB"


def analyse(scenario: Scenario, memory_limit: float | None = None) -> FeasibilityReport:
    """Every finding on `scenario` (see the module docstring); no solver is run."""
    t0 = time.perf_counter()
    s = scenario
    lim = s.limits
    vlo, vhi = lim.planning_speed
    findings: list[Finding] = []
    n = s.n
    if not s.separation > 0.0:
        findings.append(Finding("separation", f"expected a positive distance, got "
                                              f"{s.separation:g} m (the UAVs must keep apart)"))
    wind = math.hypot(*s.wind)
    if wind >= vlo:
        findings.append(Finding("wind.velocity", f"the planned wind of {wind:.1f} m/s is at or above "
                                                 f"the minimum planning airspeed {vlo:g} m/s "
                                                 "(limits.speed less limits.speed_headroom): the "
                                                 "UAVs could not turn into it or hold a loiter"))
    mem = memory_estimate(s)
    budget = memory_limit if memory_limit is not None else MEMORY_FRACTION * physical_memory()
    if mem > budget:
        samples = s.rendezvous_time / FINE_DT
        key = "rendezvous_time" if samples * n * 24 * 8 > 0.5 * mem else "intervals"
        findings.append(Finding(key, f"the problem needs about {_gib(mem)} of memory, more than the "
                                     f"{_gib(budget)} available (rendezvous_time = "
                                     f"{s.rendezvous_time:g} s on a {FINE_DT:g} s check grid, "
                                     f"intervals = {s.intervals}, {n} UAVs)"))
    # starts too close: the separation is broken at t = 0, before any control acts
    if n >= 2 and s.separation > 0.0:
        p0 = np.array([u.position for u in s.uavs])
        d = np.linalg.norm(p0[:, None] - p0[None, :], axis=-1)
        d[np.diag_indices(n)] = np.inf
        i, j = np.unravel_index(np.argmin(d), d.shape)
        i, j = min(i, j), max(i, j)
        if d[i, j] < s.separation:
            what = "at the same point" if d[i, j] < 1e-6 else f"{d[i, j]:.1f} m apart"
            findings.append(Finding(f"uavs[{j}].position",
                                    f"UAVs {s.uavs[i].id} and {s.uavs[j].id} start {what}; "
                                    f"separation is {s.separation:g} m"))
    ok, worst = _formation_clear_of_obstacles(s)
    if not ok:
        findings.append(Finding("zone", f"no placement of the formation inside the zone (centre "
                                        f"{list(s.zone.center)}, radius {s.zone.radius:g} m) keeps "
                                        f"every point out of the obstacles (at least {worst:.1f} m "
                                        "inside one)"))
    lb = lower_bounds(s)
    late = int(np.argmax(lb))
    if lb[late] > s.rendezvous_time + 1e-9:
        u = s.uavs[late]
        findings.append(Finding("rendezvous_time",
                                f"UAV {u.id} needs at least {lb[late]:.1f} s to reach the zone at "
                                f"{vhi:g} m/s" + (f" with {wind:.1f} m/s of wind" if wind else "")
                                + f"; rendezvous_time is {s.rendezvous_time:g} s"))
    t_right, t_left = turn_times(s)
    tb = np.minimum(t_right, t_left)
    slow = int(np.argmax(tb))
    if tb[slow] > s.rendezvous_time + 1e-9:
        u = s.uavs[slow]
        # the limit of the shorter way round
        key = "limits.accel_max" if t_right[slow] <= t_left[slow] else "limits.accel_min"
        findings.append(Finding(key, f"UAV {u.id} needs at least {tb[slow]:.3g} s to "
                                f"turn from its course {math.degrees(u.course):.0f} deg to the final "
                                f"course {math.degrees(s.final.course):.0f} deg with lateral "
                                f"accelerations of {lim.accel_min[1]:g}..{lim.accel_max[1]:g} m/s^2 "
                                f"(limits.accel_min[1]..limits.accel_max[1]); rendezvous_time is "
                                f"{s.rendezvous_time:g} s"))
        return FeasibilityReport(findings=findings, lower_bound_s=np.maximum(lb, tb),
                                 dubins_arrival_s=np.maximum(lb, tb), stretch_m=np.zeros(n),
                                 memory_bytes=mem, seconds=time.perf_counter() - t0)
    # estimates: the Dubins arrival at the nearest point, the path to absorb at the minimum speed
    dub = cost_matrix(s).lengths
    ground_hi = vhi + wind
    dubins_arrival = np.min(dub, axis=1) / ground_hi
    stretch = np.maximum(0.0, s.rendezvous_time * vlo - np.max(dub, axis=1))
    late_d = int(np.argmax(dubins_arrival))
    if dubins_arrival[late_d] > s.rendezvous_time and lb[late_d] <= s.rendezvous_time:
        findings.append(Finding("rendezvous_time",
                                f"UAV {s.uavs[late_d].id}'s shortest Dubins path needs "
                                f"{dubins_arrival[late_d]:.1f} s at {ground_hi:g} m/s; "
                                f"rendezvous_time is {s.rendezvous_time:g} s (likely too short)",
                                fatal=False))
    u2 = min(abs(lim.accel_min[1]), abs(lim.accel_max[1]))
    loiter = 2.0 * (vlo + wind) ** 2 / max(u2, 1e-9)
    if np.any(stretch > 0.0):
        for key, (lo, hi) in (("limits.x", lim.x), ("limits.y", lim.y)):
            if hi - lo < loiter:
                findings.append(Finding(key, f"the box is {hi - lo:g} m wide, less than the "
                                             f"{loiter:.0f} m loiter circle that absorbs the "
                                             f"{float(np.max(stretch)):.0f} m of extra path at "
                                             f"{vlo:g} m/s"))
    return FeasibilityReport(findings=findings, lower_bound_s=lb, dubins_arrival_s=dubins_arrival,
                             stretch_m=stretch, memory_bytes=mem,
                             seconds=time.perf_counter() - t0)


def require_feasible(scenario: Scenario, memory_limit: float | None = None) -> FeasibilityReport:
    """The report, or `InfeasibleScenario` naming the first fatal finding's key and numbers."""
    report = analyse(scenario, memory_limit)
    for f in report.findings:
        if f.fatal:
            raise InfeasibleScenario(scenario.source, f.key, f.message, report)
    return report
