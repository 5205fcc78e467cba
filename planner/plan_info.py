"""Typed plan information: what plan.json holds beside the trajectories, as frozen dataclasses.

`PlanInfo` replaces the loose dictionary of earlier versions; its `to_json` writes exactly the
keys and values plan.json always had, in the same order ("objective_kind", "solver",
"discretization", "trust_rule", "initial_guess", "formation_reference", "course_turns",
"planning_separation_m", "fine_check", "violations", "attempts", "diagnosis"), and `from_json`
reads them back. A key this version does not know, or a value of a shape it does not recognise
(a plan written by another version), is kept as read in `other` and written back unchanged.
`FineCheckSummary` is the fine check's "fine_check" object, `Attempt` one entry of "attempts".
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from rendezvous.planner.status import PlanStatus


@dataclass(frozen=True)
class FineCheckSummary:
    """The fine-grid check in plan.json (lengths in m; None where JSON has no number: inf)."""

    dt: float  # s, the fine grid's step
    node_error_m: float
    formation_error_m: float
    zone_excess_m: float
    min_separation_m: float | None  # None with one UAV
    separation_at: tuple[Any, ...]  # (uav index i, uav index j, t)
    separation_shortfall_m: float
    min_clearance_m: float | None  # None without obstacles
    clearance_at: tuple[Any, ...]  # (uav index, obstacle index, t)
    bound_excess: Mapping[str, float]  # "altitude", "speed", "flight_path_angle"
    energy_excess: float  # m/s^2

    def to_json(self) -> dict[str, Any]:
        return {"dt": self.dt, "node_error_m": self.node_error_m,
                "formation_error_m": self.formation_error_m, "zone_excess_m": self.zone_excess_m,
                "min_separation_m": self.min_separation_m, "separation_at": list(self.separation_at),
                "separation_shortfall_m": self.separation_shortfall_m,
                "min_clearance_m": self.min_clearance_m, "clearance_at": list(self.clearance_at),
                "bound_excess": dict(self.bound_excess), "energy_excess": self.energy_excess}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> FineCheckSummary:
        """KeyError, TypeError or ValueError when `data` is not this shape."""
        if set(data) != _FINE_CHECK_KEYS:
            raise KeyError(sorted(set(data) ^ _FINE_CHECK_KEYS))
        return cls(dt=data["dt"], node_error_m=data["node_error_m"],
                   formation_error_m=data["formation_error_m"], zone_excess_m=data["zone_excess_m"],
                   min_separation_m=data["min_separation_m"],
                   separation_at=tuple(data["separation_at"]),
                   separation_shortfall_m=data["separation_shortfall_m"],
                   min_clearance_m=data["min_clearance_m"], clearance_at=tuple(data["clearance_at"]),
                   bound_excess=dict(data["bound_excess"]), energy_excess=data["energy_excess"])


_FINE_CHECK_KEYS = {"dt", "node_error_m", "formation_error_m", "zone_excess_m", "min_separation_m",
                    "separation_at", "separation_shortfall_m", "min_clearance_m", "clearance_at",
                    "bound_excess", "energy_excess"}


@dataclass(frozen=True)
class Attempt:
    """One assignment the planner tried, best first."""

    rank: int
    assignment: tuple[Mapping[str, int], ...]  # {"uav": id, "point": 1-based point}
    dubins_total_m: float
    status: PlanStatus
    objective: float
    iterations: int
    repairs: int
    time_s: float
    violations: Mapping[str, float]  # the largest violation of each kind at the result
    fine_check: FineCheckSummary
    messages: tuple[str, ...]
    diagnosis: tuple[str, ...] | None = None  # what was wrong, when it did not converge
    guess: str | None = None  # the initial guess it started from (None: not recorded)

    def to_json(self) -> dict[str, Any]:
        out = {"rank": self.rank, "assignment": [dict(a) for a in self.assignment],
               "dubins_total_m": self.dubins_total_m, "status": self.status,
               "objective": self.objective, "iterations": self.iterations,
               "repairs": self.repairs, "time_s": self.time_s, "violations": dict(self.violations),
               "fine_check": self.fine_check.to_json(), "messages": list(self.messages)}
        if self.diagnosis is not None:
            out["diagnosis"] = list(self.diagnosis)
        if self.guess is not None:
            out["guess"] = self.guess
        return out

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Attempt:
        """KeyError, TypeError or ValueError when `data` is not this shape."""
        if not set(data) <= _ATTEMPT_KEYS or not set(data) >= _ATTEMPT_KEYS - {"diagnosis", "guess"}:
            raise KeyError(sorted(set(data) ^ _ATTEMPT_KEYS))
        diagnosis = data.get("diagnosis")
        return cls(rank=data["rank"], assignment=tuple(dict(a) for a in data["assignment"]),
                   dubins_total_m=data["dubins_total_m"], status=PlanStatus(data["status"]),
                   objective=data["objective"], iterations=data["iterations"],
                   repairs=data["repairs"], time_s=data["time_s"],
                   violations=dict(data["violations"]),
                   fine_check=FineCheckSummary.from_json(data["fine_check"]),
                   messages=tuple(_strings(data["messages"])),
                   diagnosis=None if diagnosis is None else tuple(_strings(diagnosis)),
                   guess=_optional_string(data.get("guess")))


def _optional_string(value: Any) -> str | None:
    if value is not None and not isinstance(value, str):
        raise TypeError("expected a string")
    return value


_ATTEMPT_KEYS = {"rank", "assignment", "dubins_total_m", "status", "objective", "iterations",
                 "repairs", "time_s", "violations", "fine_check", "messages", "diagnosis",
                 "guess"}


def _strings(values: Any) -> list[str]:
    if not isinstance(values, list) or not all(isinstance(v, str) for v in values):
        raise TypeError("expected a list of strings")
    return values


@dataclass(frozen=True)
class PlanInfo:
    """How a plan was made and what its checks found; None: not recorded in this plan."""

    objective_kind: str | None = None  # "l2" or "energy"
    solver: str | None = None  # the convex solver backend
    discretization: str | None = None  # "foh" or "trapezoid"
    trust_rule: str | None = None  # "paper" or "ratio"
    initial_guess: str | None = None  # "dubins" or "straight"
    formation_reference: tuple[float, ...] | None = None  # (2,) the formation's location (m)
    course_turns: tuple[float, ...] | None = None  # multiple of 2 pi of each terminal course
    planning_separation_m: float | None = None  # the separation planned with (m)
    fine_check: FineCheckSummary | None = None
    violations: Mapping[str, float] | None = None  # the largest violation of each kind (nodes)
    attempts: tuple[Attempt, ...] | None = None
    diagnosis: tuple[str, ...] | None = None  # what is wrong, in a plan that did not converge
    other: Mapping[str, Any] = field(default_factory=dict)  # keys kept as read (see the module)

    def to_json(self) -> dict[str, Any]:
        """The plan.json keys, in plan.json's order; keys without a value are left out."""
        typed = {"objective_kind": self.objective_kind, "solver": self.solver,
                 "discretization": self.discretization, "trust_rule": self.trust_rule,
                 "initial_guess": self.initial_guess,
                 "formation_reference": _list(self.formation_reference),
                 "course_turns": _list(self.course_turns),
                 "planning_separation_m": self.planning_separation_m,
                 "fine_check": None if self.fine_check is None else self.fine_check.to_json(),
                 "violations": None if self.violations is None else dict(self.violations),
                 "attempts": (None if self.attempts is None
                              else [a.to_json() for a in self.attempts]),
                 "diagnosis": _list(self.diagnosis)}
        out: dict[str, Any] = {}
        for key in INFO_KEYS:
            if typed[key] is not None:
                out[key] = typed[key]
            elif key in self.other:
                out[key] = self.other[key]
        out.update((k, v) for k, v in self.other.items() if k not in out)
        return out

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> PlanInfo:
        """The plan information among plan.json's top-level keys (`data` holds only those)."""
        values: dict[str, Any] = {}
        other: dict[str, Any] = {}
        for key, raw in data.items():
            parse = _PARSERS.get(key)
            try:
                if parse is None:
                    raise KeyError(key)
                values[key] = parse(raw)
            except (KeyError, TypeError, ValueError, AttributeError):
                other[key] = raw
        return cls(**values, other=other)


INFO_KEYS = ("objective_kind", "solver", "discretization", "trust_rule", "initial_guess",
             "formation_reference", "course_turns", "planning_separation_m", "fine_check",
             "violations", "attempts", "diagnosis")


def _list(values: tuple[Any, ...] | None) -> list[Any] | None:
    return None if values is None else list(values)


def _string(raw: Any) -> str:
    if not isinstance(raw, str):
        raise TypeError("expected a string")
    return raw


def _numbers(raw: Any) -> tuple[float, ...]:
    if not isinstance(raw, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                            for v in raw):
        raise TypeError("expected a list of numbers")
    return tuple(raw)


def _number(raw: Any) -> float:
    if not isinstance(raw, (int, float)) or isinstance(raw, bool):
        raise TypeError("expected a number")
    return raw


def _mapping(raw: Any) -> dict[str, Any]:
    if not isinstance(raw, dict):
        raise TypeError("expected an object")
    return dict(raw)


def _attempts(raw: Any) -> tuple[Attempt, ...]:
    if not isinstance(raw, list):
        raise TypeError("expected a list")
    return tuple(Attempt.from_json(a) for a in raw)


_PARSERS = {"objective_kind": _string, "solver": _string, "discretization": _string,
            "trust_rule": _string, "initial_guess": _string, "formation_reference": _numbers,
            "course_turns": _numbers, "planning_separation_m": _number,
            "fine_check": lambda raw: FineCheckSummary.from_json(_mapping(raw)),
            "violations": _mapping, "attempts": _attempts,
            "diagnosis": lambda raw: tuple(_strings(raw))}
