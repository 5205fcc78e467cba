"""The plan file (`plan.json`, format "rendezvous.plan/1"): the contract between planning and the
mission, upload and SITL stages.

`Plan` holds the scenario, the status (`PlanStatus`), one `Trajectory` per UAV (one value per
node, SI units and radians) and the typed plan information (`PlanInfo`: how it was made, the fine
check's summary, the attempts). `plan_to_json`/`save_plan` write it; `load_plan` reads and
validates it, naming the file and the field on any problem; `limit_violations` lists where a
trajectory breaks the scenario's limits.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from rendezvous.planner.plan_info import PlanInfo
from rendezvous.planner.scenario import Scenario, scenario_from_dict
from rendezvous.planner.status import PlanStatus

from rendezvous.infra.errors import PlanError, ScenarioError, read_text
from rendezvous.infra.output import write_json
from rendezvous.infra.tomlreader import MAGNITUDE

if TYPE_CHECKING:
    from rendezvous.planner.fine_check import FineCheck

PLAN_FORMAT = "rendezvous.plan/1"
STATE_KEYS = ("x", "y", "h", "V", "chi", "gamma")
CONTROL_KEYS = ("u1", "u2", "u3")


@dataclass
class Trajectory:
    """One UAV's planned trajectory at the K + 1 nodes."""

    id: int  # UAV id as in the scenario
    point: int  # rendezvous point, 1-based
    t: np.ndarray  # (K+1,) s since the common start
    states: np.ndarray  # (K+1, 6): x north, y east, h up (m), V (m/s), chi, gamma (rad)
    controls: np.ndarray  # (K+1, 3): u1 tangential, u2 lateral, u3 normal (m/s^2)

    def __getattr__(self, name: str) -> np.ndarray:
        if name in STATE_KEYS:
            return self.states[:, STATE_KEYS.index(name)]
        if name in CONTROL_KEYS:
            return self.controls[:, CONTROL_KEYS.index(name)]
        raise AttributeError(name)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"id": self.id, "point": self.point, "t": self.t.tolist()}
        for k, key in enumerate(STATE_KEYS):
            out[key] = self.states[:, k].tolist()
        for k, key in enumerate(CONTROL_KEYS):
            out[key] = self.controls[:, k].tolist()
        return out


@dataclass(frozen=True)
class Plan:
    scenario: Scenario
    status: PlanStatus
    objective: float
    trajectories: list[Trajectory]
    iterations: list[dict[str, Any]] = field(default_factory=list)
    timing: dict[str, float] = field(default_factory=dict)
    info: PlanInfo = field(default_factory=PlanInfo)  # objective kind, solver, checks, attempts
    check: FineCheck | None = None  # the fine-grid check of a plan just made; not written to
    # plan.json, whose "fine_check" holds its summary (`info.fine_check`)

    def __post_init__(self) -> None:
        # a status given as its plan.json string becomes the enum (ValueError if unknown)
        object.__setattr__(self, "status", PlanStatus(self.status))

    @property
    def converged(self) -> bool:
        return self.status is PlanStatus.CONVERGED

    @property
    def assignment(self) -> list[dict[str, int]]:
        return [{"uav": tr.id, "point": tr.point} for tr in self.trajectories]

    def trajectory(self, uav_id: int) -> Trajectory:
        for tr in self.trajectories:
            if tr.id == uav_id:
                return tr
        raise KeyError(uav_id)


def plan_to_json(plan: Plan) -> dict[str, Any]:
    s = plan.scenario
    out: dict[str, Any] = {
        "format": PLAN_FORMAT,
        "scenario": s.to_dict(),
        "origin": {"lat": s.origin.lat, "lon": s.origin.lon, "alt": s.origin.alt},
        "rendezvous_time": s.rendezvous_time,
        "intervals": s.intervals,
        "status": plan.status,
        "objective": plan.objective,
        "assignment": plan.assignment,
        "iterations": plan.iterations,
        "timing": plan.timing,
        "uavs": [tr.to_json() for tr in plan.trajectories],
    }
    for k, v in plan.info.to_json().items():
        out.setdefault(k, v)
    return out


def save_plan(plan: Plan, path: str | Path) -> None:
    write_json(path, plan_to_json(plan), indent=None)


def _need(data: dict[str, Any], key: str, kind: type | tuple[type, ...], source: str) -> Any:
    if key not in data:
        raise PlanError(source, key, "missing")
    value = data[key]
    if not isinstance(value, kind) or isinstance(value, bool):
        names = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
        raise PlanError(source, key, f"expected {names}, got {type(value).__name__}")
    return value


def plan_from_json(data: Any, source: str = "<plan>") -> Plan:
    """Validate a parsed plan.json and build the `Plan`."""
    if not isinstance(data, dict):
        raise PlanError(source, None, "expected a JSON object (a rendezvous plan)")
    fmt = data.get("format")
    if fmt != PLAN_FORMAT:
        raise PlanError(source, "format", f"expected {PLAN_FORMAT!r}, got {fmt!r}")
    if "origin" not in data or not isinstance(data["origin"], dict):
        raise PlanError(source, "origin", "missing: the geodetic origin of the local frame is needed")
    for key in ("lat", "lon", "alt"):
        if not isinstance(data["origin"].get(key), (int, float)):
            raise PlanError(source, f"origin.{key}", "missing or not a number")
    scen = _need(data, "scenario", dict, source)
    try:
        scenario = scenario_from_dict(scen, f"{source} (scenario)")
    except ScenarioError as exc:
        raise PlanError(exc.source, exc.key, exc.message) from None
    raw_status = _need(data, "status", str, source)
    try:
        status = PlanStatus(raw_status)
    except ValueError:
        raise PlanError(source, "status", f"expected one of {', '.join(v.value for v in PlanStatus)}, "
                                          f"got {raw_status!r}") from None
    raw_objective = data.get("objective")
    if raw_objective is not None and (not isinstance(raw_objective, (int, float))
                                      or isinstance(raw_objective, bool)):
        raise PlanError(source, "objective", f"expected a number, got {type(raw_objective).__name__}")
    objective = float("nan") if raw_objective is None else float(raw_objective)
    k1 = scenario.intervals + 1
    trajectories = []
    ids = {u.id for u in scenario.uavs}
    for n, u in enumerate(_need(data, "uavs", list, source)):
        where = f"uavs[{n}]"
        if not isinstance(u, dict):
            raise PlanError(source, where, "expected an object")
        for key in ("id", "point", "t", *STATE_KEYS, *CONTROL_KEYS):
            if key not in u:
                raise PlanError(source, f"{where}.{key}", "missing")
        for key in ("id", "point"):
            if not isinstance(u[key], int) or isinstance(u[key], bool):
                raise PlanError(source, f"{where}.{key}", f"expected an integer, got {u[key]!r}")
        arrays = {}
        for key in ("t", *STATE_KEYS, *CONTROL_KEYS):
            try:
                arr = np.asarray(u[key], dtype=float) if isinstance(u[key], list) else None
            except (TypeError, ValueError):
                arr = None
            if (arr is None or arr.shape != (k1,) or not np.all(np.isfinite(arr))
                    or np.any(np.abs(arr) > MAGNITUDE)):
                raise PlanError(source, f"{where}.{key}", f"expected {k1} finite numbers within "
                                                          f"+-{MAGNITUDE:g} (intervals + 1)")
            arrays[key] = arr
        if u["id"] not in ids:
            raise PlanError(source, f"{where}.id", f"UAV {u['id']} is not in the scenario")
        trajectories.append(Trajectory(
            id=int(u["id"]), point=int(u["point"]), t=arrays["t"],
            states=np.column_stack([arrays[k] for k in STATE_KEYS]),
            controls=np.column_stack([arrays[k] for k in CONTROL_KEYS])))
    if len(trajectories) != scenario.n:
        raise PlanError(source, "uavs", f"expected {scenario.n} trajectories, got {len(trajectories)}")
    known = {"format", "scenario", "origin", "rendezvous_time", "intervals", "status", "objective",
             "assignment", "iterations", "timing", "uavs"}
    info = PlanInfo.from_json({k: v for k, v in data.items() if k not in known})
    iterations = data.get("iterations", [])
    if not isinstance(iterations, list):
        raise PlanError(source, "iterations", f"expected a list, got {type(iterations).__name__}")
    timing = data.get("timing", {})
    if not isinstance(timing, dict):
        raise PlanError(source, "timing", f"expected an object, got {type(timing).__name__}")
    return Plan(scenario=scenario, status=status, objective=objective, trajectories=trajectories,
                iterations=list(iterations), timing=dict(timing), info=info)


def load_plan(path: str | Path) -> Plan:
    """Read and validate a plan.json; a folder means the plan.json inside it."""
    p = Path(path)
    if p.is_dir():
        p = p / "plan.json"
    text = read_text(p, PlanError)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PlanError(p, None, f"not valid JSON: {exc}") from None
    return plan_from_json(data, str(p))


def limit_violations(plan: Plan, tol: float = 1e-3) -> list[str]:
    """Human-readable list of node values outside the scenario's limits (empty when none)."""
    lim = plan.scenario.limits
    out = []
    checks = [("h", 2, lim.altitude, "limits.altitude", 1.0), ("V", 3, lim.speed, "limits.speed", 1.0),
              ("gamma", 5, lim.flight_path_angle, "limits.flight_path_angle", 1.0),
              ("x", 0, lim.x, "limits.x", 1.0), ("y", 1, lim.y, "limits.y", 1.0)]
    for tr in plan.trajectories:
        for name, col, (lo, hi), key, _ in checks:
            v = tr.states[:, col]
            bad = np.nonzero((v < lo - tol * max(1.0, abs(lo))) | (v > hi + tol * max(1.0, abs(hi))))[0]
            if len(bad):
                k = int(bad[0])
                out.append(f"UAV {tr.id}: {name} = {v[k]:.4g} at node {k} (t = {tr.t[k]:.1f} s) "
                           f"is outside {key} = [{lo:.4g}, {hi:.4g}]")
        for c in range(3):
            v = tr.controls[:, c]
            lo, hi = lim.accel_min[c], lim.accel_max[c]
            bad = np.nonzero((v < lo - tol * max(1.0, abs(lo))) | (v > hi + tol * max(1.0, abs(hi))))[0]
            if len(bad):
                k = int(bad[0])
                out.append(f"UAV {tr.id}: u{c + 1} = {v[k]:.4g} at node {k} (t = {tr.t[k]:.1f} s) is "
                           f"outside [accel_min, accel_max] = [{lo:.4g}, {hi:.4g}]")
    return out
