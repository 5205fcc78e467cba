"""The verification report of a closed-loop flight (`report.json`, "rendezvous.report/1"), computed
from the flight log and the plan alone.

`flight_report(plan, log, verify=..., ...)` measures what the rendezvous promised:
- arrival time of each UAV: when it passes its rendezvous point (the plan's final node), as the
  closest approach of the flown full-rate track to that point, interpolated on the segments on
  either side of the closest sample; the spread is the latest minus the earliest;
- formation error: the flown positions at the planned arrival time against the desired offsets
  of the points the plan assigned, after the best common 3D translation (the mean difference),
  as the rms and the max of the residual distances;
- separation: the smallest distance between two UAVs over the full-rate positions (the
  simulation rate), with the pair and the time;
- obstacle clearance: the smallest horizontal distance to an obstacle's edge (obstacles are
  vertical cylinders) over the same positions, negative inside one;
- tracking error per UAV: distance between the flown position and the plan's continuous
  trajectory (its controls re-integrated, `rendezvous.planner.dynamics.integrate_foh`) from t = 0 to the
  rendezvous time, rms and max;
- when given the rendezvous items of the missions, whether each UAV reported reaching its own
  (MISSION_ITEM_REACHED, what a ground station sees).
Thresholds come from the scenario's [verify] section (`rendezvous.planner.scenario.VerifyConfig`; the
separation limit defaults to the scenario's R). Every check is {"value", "limit", "pass"}; the
report passes when every check does. The functions below take plain arrays so that a test can
recompute each figure from flight.csv on its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from rendezvous.planner.plan_io import Plan
from rendezvous.planner.scenario import Scenario, VerifyConfig
from rendezvous.sim.flightlog import FlightLog

REPORT_FORMAT = "rendezvous.report/1"
# check name -> (which way it passes, unit, what it measures)
CHECKS = {
    "arrival_spread": ("max", "s", "latest minus earliest arrival at the rendezvous points"),
    "formation_error": ("max", "m", "largest distance from the desired formation at the rendezvous "
                                    "time, after the best common translation"),
    "separation": ("min", "m", "closest approach of two UAVs over the whole flight"),
    "obstacle_clearance": ("min", "m", "closest approach to an obstacle's edge over the whole flight"),
    "rendezvous_reached": ("min", "UAVs", "UAVs that reported reaching their rendezvous item"),
}


# ------------------------------------------------------------------------------------------------
# measurements on plain arrays


def closest_approach(t: np.ndarray, p: np.ndarray, goal: np.ndarray) -> tuple[float, float]:
    """(time, distance) of the closest approach of the track p (M, 3) at times t (M,) to `goal`
    (3,): the closest sample, refined on the segments before and after it."""
    goal = np.asarray(goal, dtype=float)
    d = np.linalg.norm(p - goal, axis=1)
    k = int(np.argmin(d))
    best_t, best_d = float(t[k]), float(d[k])
    for a, b in ((k - 1, k), (k, k + 1)):
        if a < 0 or b >= len(t):
            continue
        seg = p[b] - p[a]
        ll = float(seg @ seg)
        if ll <= 0.0:
            continue
        s = float(np.clip((goal - p[a]) @ seg / ll, 0.0, 1.0))
        dist = float(np.linalg.norm(p[a] + s * seg - goal))
        if dist < best_d:
            best_t, best_d = float(t[a] + s * (t[b] - t[a])), dist
    return best_t, best_d


def positions_at(t: np.ndarray, p: np.ndarray, when: float) -> np.ndarray:
    """(..., 3) positions of tracks p (M, ..., 3) at time `when`, linearly interpolated."""
    k = int(np.clip(np.searchsorted(t, when), 1, len(t) - 1))
    w = 0.0 if t[k] == t[k - 1] else float(np.clip((when - t[k - 1]) / (t[k] - t[k - 1]), 0.0, 1.0))
    return (1.0 - w) * p[k - 1] + w * p[k]


def formation_residuals(positions: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(N,) distances of positions (N, 3) from offsets (N, 3) after the best common translation."""
    diff = np.asarray(positions, dtype=float) - np.asarray(offsets, dtype=float)
    return np.linalg.norm(diff - diff.mean(axis=0), axis=1)


def pair_distances(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distances (M, P) between every pair of tracks p (M, N, 3), and the pairs' indices i, j."""
    n = p.shape[1]
    ii, jj = np.triu_indices(n, 1)
    return np.linalg.norm(p[:, ii] - p[:, jj], axis=-1), ii, jj


def min_separation(t: np.ndarray, p: np.ndarray) -> tuple[float, int, int, float]:
    """(distance, i, j, time) of the closest pair over tracks p (M, N, 3); inf for one UAV."""
    if p.shape[1] < 2:
        return math.inf, 0, 0, 0.0
    d, ii, jj = pair_distances(p)
    m, q = np.unravel_index(int(np.argmin(d)), d.shape)
    return float(d[m, q]), int(ii[q]), int(jj[q]), float(t[m])


def min_clearance(t: np.ndarray, p: np.ndarray, scenario: Scenario) -> tuple[float, int, int, float]:
    """(clearance, uav index, obstacle index, time): the smallest horizontal distance of tracks
    p (M, N, 3) to an obstacle's edge; inf without obstacles."""
    if not scenario.obstacles:
        return math.inf, 0, 0, 0.0
    c = np.array([o.center for o in scenario.obstacles], dtype=float)
    r = np.array([o.radius for o in scenario.obstacles], dtype=float)
    clr = np.linalg.norm(p[:, :, None, :2] - c[None, None], axis=-1) - r  # (M, N, O)
    m, i, o = np.unravel_index(int(np.argmin(clr)), clr.shape)
    return float(clr[m, i, o]), int(i), int(o), float(t[m])


def planned_track(plan: Plan, dt: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """The plan's continuous trajectories: (times (M,), states (N, M, 6)) from its controls
    re-integrated with the planned wind, UAVs in the plan's order."""
    from rendezvous.planner.dynamics import integrate_foh

    s0 = np.array([tr.states[0] for tr in plan.trajectories])
    u = np.array([tr.controls for tr in plan.trajectories])
    wind = np.array(plan.scenario.wind, dtype=float) if any(plan.scenario.wind) else None
    return integrate_foh(s0, u, plan.trajectories[0].t, dt, wind)


def tracking_errors(t: np.ndarray, p: np.ndarray, t_plan: np.ndarray, s_plan: np.ndarray,
                    until: float) -> np.ndarray:
    """(N, M') distances between flown p (M, N, 3) and planned states (N, M_plan, 6) at the
    flown times up to `until`."""
    sel = t <= until + 1e-9
    out = np.empty((p.shape[1], int(sel.sum())))
    for i in range(p.shape[1]):
        ref = np.column_stack([np.interp(t[sel], t_plan, s_plan[i, :, c]) for c in range(3)])
        out[i] = np.linalg.norm(p[sel, i] - ref, axis=1)
    return out


# ------------------------------------------------------------------------------------------------
# the report


def _check(name: str, value: float | None, limit: float) -> dict[str, Any]:
    way = CHECKS[name][0]
    if value is None or math.isnan(value):
        ok = False
    else:  # an infinite minimum (one UAV, no obstacles) has nothing to come close to: it passes
        ok = value >= limit if way == "min" else value <= limit
    return {"value": value, "limit": limit, "pass": bool(ok)}


def _num(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def flight_report(plan: Plan, log: FlightLog, verify: VerifyConfig | None = None,
                  separation: float | None = None, rendezvous_seqs: dict[int, int] | None = None,
                  wall_time: dict[str, float] | None = None, flight: dict[str, Any] | None = None,
                  planned: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, Any]:
    """report.json as a dict (see the module docstring).

    verify: thresholds (default: the plan's scenario's); separation: R when verify.separation is
    None (default: the plan's scenario's R); rendezvous_seqs: UAV id -> seq of its rendezvous item
    (adds the `rendezvous_reached` check from the log's reached events); wall_time and flight: put
    into the report as they are; planned: `planned_track(plan)` if already computed.
    """
    sc = plan.scenario
    ver = verify or sc.verify
    sep_limit = ver.separation if ver.separation is not None else (
        separation if separation is not None else sc.separation)
    tf = sc.rendezvous_time
    ids = [tr.id for tr in plan.trajectories]
    order = [log.uavs.index(u) for u in ids]
    p = log.positions[:, order, :]
    t = log.t
    goals = np.array([tr.states[-1, :3] for tr in plan.trajectories])

    arrival, miss = {}, {}
    for i, u in enumerate(ids):
        arrival[u], miss[u] = closest_approach(t, p[:, i], goals[i])
    times = np.array(list(arrival.values()))
    spread = float(times.max() - times.min())

    at_tf = positions_at(t, p, tf)
    offsets = sc.formation.offsets[[tr.point - 1 for tr in plan.trajectories]]
    resid = formation_residuals(at_tf, offsets)
    sep, si, sj, st = min_separation(t, p)
    clr, ci, co, ct = min_clearance(t, p, sc)
    t_plan, s_plan = planned if planned is not None else planned_track(plan, 1.0 / log.rate)
    track = tracking_errors(t, p, t_plan, s_plan, tf)

    checks = {
        "arrival_spread": _check("arrival_spread", spread, ver.arrival_spread),
        "formation_error": _check("formation_error", float(resid.max()), ver.formation_error),
        "separation": _check("separation", sep, sep_limit),
        "obstacle_clearance": _check("obstacle_clearance", clr, ver.obstacle_clearance),
    }
    reached_at: dict[int, float | None] = {}
    if rendezvous_seqs is not None:
        for u in ids:
            ev = [e[0] for e in log.reached.get(u, []) if e[1] == rendezvous_seqs[u]]
            reached_at[u] = float(ev[0]) if ev else None
        count = sum(v is not None for v in reached_at.values())
        checks["rendezvous_reached"] = _check("rendezvous_reached", float(count), float(len(ids)))

    per_uav = {}
    for i, u in enumerate(ids):
        per_uav[str(u)] = {
            "point": plan.trajectories[i].point,
            "arrival_delay_s": arrival[u] - tf,
            "arrival_distance_m": miss[u],
            "formation_error_m": float(resid[i]),
            "position_at_rendezvous_time_m": at_tf[i].tolist(),
            "rendezvous_point_m": goals[i].tolist(),
        }
        if rendezvous_seqs is not None:
            per_uav[str(u)]["rendezvous_seq"] = rendezvous_seqs[u]
            per_uav[str(u)]["rendezvous_reached_s"] = reached_at[u]
    report: dict[str, Any] = {
        "format": REPORT_FORMAT,
        "pass": all(c["pass"] for c in checks.values()),
        "checks": checks,
        "arrival_time_s": {str(u): arrival[u] for u in ids},
        "arrival_spread_s": spread,
        "formation_error_m": {"rms": float(np.sqrt(np.mean(resid**2))), "max": float(resid.max())},
        "min_separation_m": {"value": _num(sep), "uavs": [ids[si], ids[sj]] if sc.n >= 2 else [],
                             "t_s": st if sc.n >= 2 else None},
        "min_obstacle_clearance_m": _num(clr),
        "tracking_error_m": {str(u): {"rms": float(np.sqrt(np.mean(track[i]**2))),
                                      "max": float(track[i].max())} for i, u in enumerate(ids)},
        "wall_time_s": dict(wall_time or {}),
        # extensions
        "scenario": sc.name,
        "rendezvous_time_s": tf,
        "failed": [name for name, c in checks.items() if not c["pass"]],
        "obstacle_clearance_at": ({"uav": ids[ci], "obstacle": co + 1, "t_s": ct} if sc.obstacles
                                  else None),
        "uavs": per_uav,
        "plan": {"status": plan.status, "objective": plan.objective,
                 "assignment": plan.assignment},
        "flight": {"duration_s": float(t[-1]), "rate_hz": log.rate, "sample_rate_hz": log.sample_rate,
                   **(flight or {})},
    }
    return report


def check_lines(report: dict[str, Any]) -> list[str]:
    """One line per check: name, value, limit, PASS / FAIL."""
    lines = []
    for name, c in report["checks"].items():
        way, unit, _ = CHECKS.get(name, ("max", "", ""))
        if c["value"] is None or not math.isfinite(c["value"]):
            value = "none"
        else:
            value = f"{c['value']:.0f}" if unit == "UAVs" else f"{c['value']:.3f}"
        rel = ">=" if way == "min" else "<="
        lines.append(f"  {name:<20} {value:>9} {unit:<4} (limit {rel} {c['limit']:g} {unit})  "
                     + ("pass" if c["pass"] else "FAIL"))
    return lines


def failure_lines(report: dict[str, Any]) -> list[str]:
    """A sentence for every failed check, with its figure."""
    out = []
    ch = report["checks"]
    for name in report.get("failed", [n for n, c in ch.items() if not c["pass"]]):
        c = ch[name]
        if name == "arrival_spread":
            at = report["arrival_time_s"]
            first, last = min(at, key=at.get), max(at, key=at.get)
            out.append(f"arrival spread {c['value']:.2f} s > {c['limit']:g} s (UAV {first} at "
                       f"{at[first]:.2f} s, UAV {last} at {at[last]:.2f} s)")
        elif name == "formation_error":
            per = report["uavs"]
            worst = max(per, key=lambda u: per[u]["formation_error_m"])
            out.append(f"formation error {c['value']:.1f} m > {c['limit']:g} m (worst UAV {worst}, "
                       f"rms {report['formation_error_m']['rms']:.1f} m)")
        elif name == "separation":
            ms = report["min_separation_m"]
            out.append(f"separation {c['value']:.1f} m < {c['limit']:g} m (UAVs {ms['uavs'][0]} and "
                       f"{ms['uavs'][1]} at t = {ms['t_s']:.2f} s)")
        elif name == "obstacle_clearance":
            at = report.get("obstacle_clearance_at") or {}
            out.append(f"obstacle clearance {c['value']:.1f} m < {c['limit']:g} m (UAV {at.get('uav')} "
                       f"at obstacle {at.get('obstacle')}, t = {at.get('t_s', 0.0):.2f} s)")
        elif name == "rendezvous_reached":
            missing = [u for u, d in report["uavs"].items() if d.get("rendezvous_reached_s") is None]
            out.append(f"rendezvous reached by {c['value']:.0f} of {c['limit']:.0f} UAVs (not: "
                       + ", ".join(f"UAV {u}" for u in missing) + ")")
        else:
            out.append(f"{name} {c['value']} (limit {c['limit']})")
    return out


def uav_table(report: dict[str, Any]) -> str:
    """Per-UAV figures: arrival (vs the planned time), distance at closest approach, formation
    and tracking errors."""
    rows = [f"{'UAV':>4} {'point':>5} {'arrival s':>10} {'late s':>7} {'miss m':>7} {'formation m':>11} "
            f"{'track rms m':>11} {'track max m':>11}"]
    for u, d in report["uavs"].items():
        tr = report["tracking_error_m"][u]
        rows.append(f"{u:>4} {d['point']:>5} {report['arrival_time_s'][u]:>10.2f} "
                    f"{d['arrival_delay_s']:>+7.2f} {d['arrival_distance_m']:>7.1f} "
                    f"{d['formation_error_m']:>11.1f} {tr['rms']:>11.1f} {tr['max']:>11.1f}")
    return "\n".join(rows)


def summary_figures(report: dict[str, Any]) -> dict[str, Any]:
    """The headline figures of a report (for benchmark tables)."""
    return {"pass": report["pass"], "arrival_spread_s": report["arrival_spread_s"],
            "formation_error_max_m": report["formation_error_m"]["max"],
            "formation_error_rms_m": report["formation_error_m"]["rms"],
            "min_separation_m": report["min_separation_m"]["value"],
            "min_obstacle_clearance_m": report["min_obstacle_clearance_m"],
            "failed": list(report.get("failed", []))}



# ------------------------------------------------------------------------------------------------
# the typed report


@dataclass(frozen=True)
class Check:
    """One verdict of a report: the measured value against its limit (`CHECKS` says which way)."""

    name: str
    value: float | None
    limit: float
    passed: bool

    def to_json(self) -> dict[str, Any]:
        return {"value": self.value, "limit": self.limit, "pass": self.passed}


@dataclass(frozen=True)
class UavFigures:
    """One UAV's figures in a report (keys of `report.json`'s `uavs` entry)."""

    point: int
    arrival_time_s: float
    arrival_delay_s: float
    arrival_distance_m: float
    formation_error_m: float
    tracking_rms_m: float
    tracking_max_m: float
    position_at_rendezvous_time_m: tuple[float, float, float]
    rendezvous_point_m: tuple[float, float, float]
    rendezvous_seq: int | None = None
    rendezvous_reached_s: float | None = None


@dataclass(frozen=True)
class Report:
    """A closed-loop flight's verdict: `report.json` as a typed object.

    `Report.from_json(d)` reads the JSON form (as `flight_report` makes it and `report.json` holds
    it); `to_json()` gives it back key for key, so a report read and written again is unchanged.
    Keys that this class does not type (later extensions) are kept in `more`.
    """

    passed: bool
    checks: dict[str, Check]
    uavs: dict[int, UavFigures]
    arrival_spread_s: float
    formation_error_rms_m: float
    formation_error_max_m: float
    min_separation_m: float | None
    min_separation_uavs: tuple[int, ...]
    min_separation_t_s: float | None
    min_obstacle_clearance_m: float | None
    scenario: str
    rendezvous_time_s: float
    failed: tuple[str, ...]
    wall_time_s: dict[str, float] = field(default_factory=dict)
    obstacle_clearance_at: dict[str, Any] | None = None
    plan: dict[str, Any] = field(default_factory=dict)
    flight: dict[str, Any] = field(default_factory=dict)
    more: dict[str, Any] = field(default_factory=dict)
    format: str = REPORT_FORMAT

    _KEYS = ("format", "pass", "checks", "arrival_time_s", "arrival_spread_s", "formation_error_m",
             "min_separation_m", "min_obstacle_clearance_m", "tracking_error_m", "wall_time_s",
             "scenario", "rendezvous_time_s", "failed", "obstacle_clearance_at", "uavs", "plan",
             "flight")

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Report:
        uavs = {}
        for key, u in d["uavs"].items():
            tr = d["tracking_error_m"][key]
            uavs[int(key)] = UavFigures(
                point=int(u["point"]), arrival_time_s=float(d["arrival_time_s"][key]),
                arrival_delay_s=float(u["arrival_delay_s"]),
                arrival_distance_m=float(u["arrival_distance_m"]),
                formation_error_m=float(u["formation_error_m"]), tracking_rms_m=float(tr["rms"]),
                tracking_max_m=float(tr["max"]),
                position_at_rendezvous_time_m=tuple(u["position_at_rendezvous_time_m"]),
                rendezvous_point_m=tuple(u["rendezvous_point_m"]),
                rendezvous_seq=u.get("rendezvous_seq"), rendezvous_reached_s=u.get("rendezvous_reached_s"))
        ms = d["min_separation_m"]
        return cls(
            passed=bool(d["pass"]),
            checks={n: Check(n, c["value"], c["limit"], bool(c["pass"])) for n, c in d["checks"].items()},
            uavs=uavs, arrival_spread_s=float(d["arrival_spread_s"]),
            formation_error_rms_m=float(d["formation_error_m"]["rms"]),
            formation_error_max_m=float(d["formation_error_m"]["max"]),
            min_separation_m=ms["value"], min_separation_uavs=tuple(ms["uavs"]), min_separation_t_s=ms["t_s"],
            min_obstacle_clearance_m=d["min_obstacle_clearance_m"], scenario=d["scenario"],
            rendezvous_time_s=float(d["rendezvous_time_s"]), failed=tuple(d["failed"]),
            wall_time_s=dict(d.get("wall_time_s", {})), obstacle_clearance_at=d.get("obstacle_clearance_at"),
            plan=dict(d.get("plan", {})), flight=dict(d.get("flight", {})),
            more={k: v for k, v in d.items() if k not in cls._KEYS}, format=d.get("format", REPORT_FORMAT))

    def to_json(self) -> dict[str, Any]:
        per_uav = {}
        for u, f in self.uavs.items():
            entry: dict[str, Any] = {
                "point": f.point, "arrival_delay_s": f.arrival_delay_s,
                "arrival_distance_m": f.arrival_distance_m,
                "formation_error_m": f.formation_error_m,
                "position_at_rendezvous_time_m": list(f.position_at_rendezvous_time_m),
                "rendezvous_point_m": list(f.rendezvous_point_m)}
            if f.rendezvous_seq is not None or "rendezvous_reached" in self.checks:
                entry["rendezvous_seq"] = f.rendezvous_seq
                entry["rendezvous_reached_s"] = f.rendezvous_reached_s
            per_uav[str(u)] = entry
        return {
            "format": self.format, "pass": self.passed,
            "checks": {n: c.to_json() for n, c in self.checks.items()},
            "arrival_time_s": {str(u): f.arrival_time_s for u, f in self.uavs.items()},
            "arrival_spread_s": self.arrival_spread_s,
            "formation_error_m": {"rms": self.formation_error_rms_m, "max": self.formation_error_max_m},
            "min_separation_m": {"value": self.min_separation_m, "uavs": list(self.min_separation_uavs),
                                 "t_s": self.min_separation_t_s},
            "min_obstacle_clearance_m": self.min_obstacle_clearance_m,
            "tracking_error_m": {str(u): {"rms": f.tracking_rms_m, "max": f.tracking_max_m}
                                 for u, f in self.uavs.items()},
            "wall_time_s": dict(self.wall_time_s), "scenario": self.scenario,
            "rendezvous_time_s": self.rendezvous_time_s, "failed": list(self.failed),
            "obstacle_clearance_at": self.obstacle_clearance_at, "uavs": per_uav, "plan": dict(self.plan),
            "flight": dict(self.flight), **self.more}
