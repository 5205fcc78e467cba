"""Writing an `Envelope`: the TOML snippet for a scenario's [limits], the JSON record, merging.

`envelope_toml(env)` is the snippet (keys that go into [limits], then the [limits.energy_rate]
table, the schema `rendezvous.planner.scenario` reads; table values rounded to 0.01 m/s^2 towards the inside
of the envelope). `envelope_record(env)` is every measurement and its conditions as a JSON-ready
dict (degrees for angles, as in every human-facing file). `merge_limits(scenario_text, snippet)`
puts the snippet into a scenario's TOML text, replacing the keys it sets. `write_envelope` writes
FILE, FILE.json and FILE.png together (all or nothing).
"""

from __future__ import annotations

import math
import re
import shutil
import tempfile
import textwrap
import tomllib
from dataclasses import asdict
from pathlib import Path
from typing import Any

from rendezvous.infra.output import write_json, write_text_atomic
from rendezvous.sim.envelope import Cell, Envelope
from rendezvous.sim.envelope_flight import EnergyRun, TrimPoint

FORMAT = "rendezvous.envelope/1"
LIMIT_KEYS = ("speed", "flight_path_angle", "accel_min", "accel_max", "energy_rate")


def _num(x: float, digits: int = 2) -> str:
    v = round(float(x), digits)
    return repr(v + 0.0)  # no "-0.0"


def _inward(x: float, which: str) -> float:
    """Round a bound to 0.01 towards the inside of the envelope (max down, min up)."""
    return (math.floor if which == "max" else math.ceil)(round(x * 100.0, 6)) / 100.0


def rounded_table(env: Envelope, which: str) -> list[list[float]]:
    table = env.e_max if which == "max" else env.e_min
    return [[_inward(v, which) + 0.0 for v in row] for row in table]


def _row(values: list[float]) -> str:
    return "[" + ", ".join(_num(v) for v in values) + "]"


def envelope_toml(env: Envelope) -> str:
    s = env.suggestion
    c = env.climb
    b = env.bank_limit(env.planning_speed)
    lines = [
        f"# rendezvous envelope {env.airframe}: measured on its JSBSim model at {env.altitude:g} m above "
        "sea level, calm air",
        f"# level trim band {env.band.low:g}..{env.band.high:g} m/s; bank limit at {b.speed:g} m/s "
        f"{math.degrees(b.bank):.1f} deg ({b.limited_by}), {b.lateral:.1f} m/s^2 lateral",
        f"# at {c.speed:g} m/s: full-throttle climb {math.degrees(c.climb_gamma):.2f} deg "
        f"({c.climb_rate:.2f} m/s), idle descent {math.degrees(-c.sink_gamma):.2f} deg "
        f"({c.sink_rate:.2f} m/s)",
        f"# |u2| <= {s.safe_lateral:g} m/s^2 is a {s.safe_bank_deg:.1f} deg bank",
    ]
    notes = [f"left out {v:g} m/s: {why}" for v, why in env.dropped]
    notes += [f"{cell.which} at {cell.speed:g} m/s, lateral {cell.lateral:g}: {cell.note}"
              for cell in env.cells if cell.note and cell.run is not None and cell.speed in env.speeds]
    for note in notes:
        lines += ["# " + part for part in textwrap.wrap(note, 96, subsequent_indent="  ")]
    lines += [
        "# Paste into the scenario's [limits] in place of its speed, flight_path_angle, accel_min and",
        "# accel_max; the [limits.energy_rate] table goes after the [limits] keys.",
        f"speed = [{_num(s.speed[0], 1)}, {_num(s.speed[1], 1)}]",
        f"flight_path_angle = [{_num(s.flight_path_angle_deg[0], 1)}, {_num(s.flight_path_angle_deg[1], 1)}]"
        f"  # deg: idle descent, full-throttle climb at {env.planning_speed:g} m/s",
        f"accel_min = {_row(list(s.accel_min))}  # u1 tangential, u2 lateral, u3 normal (m/s^2)",
        f"accel_max = {_row(list(s.accel_max))}",
        "",
        "[limits.energy_rate]  # sustained g sin(gamma) + dV/dt (m/s^2): idle (min), full throttle (max)",
        f"speed = {_row(list(env.speeds))}  # m/s",
        f"lateral = {_row(list(env.lateral))}  # |u2| (m/s^2)",
    ]
    for which in ("min", "max"):
        lines.append(f"{which} = [")
        for a, row in zip(env.lateral, rounded_table(env, which), strict=True):
            lines.append(f"    {_row(row)},  # lateral {a:g}")
        lines.append("]")
    return "\n".join(lines) + "\n"


# -- merging into a scenario -------------------------------------------------------------------

_HEADER = re.compile(r"^\s*\[\[?\s*([A-Za-z0-9_.\"' -]+?)\s*\]\]?\s*(#.*)?$")


def _header(line: str) -> str | None:
    m = _HEADER.match(line)
    return m.group(1).replace(" ", "") if m else None


def _key(line: str) -> str | None:
    m = re.match(r"^\s*([A-Za-z0-9_-]+)\s*=", line)
    return m.group(1) if m else None


def _value_lines(lines: list[str], i: int) -> int:
    """Number of lines the key/value starting at lines[i] spans (multi-line arrays)."""
    depth, n = 0, 0
    for line in lines[i:]:
        n += 1
        text = line.split("#", 1)[0]
        depth += text.count("[") - text.count("]")
        if depth <= 0:
            return n
    return n


def merge_limits(scenario_text: str, snippet: str, source: str | Path | None = None) -> str:
    """The scenario's TOML text with the snippet's [limits] keys and [limits.energy_rate] table in
    place of its own (the other keys, comments and tables are kept)."""
    from rendezvous.infra.errors import ScenarioError

    lines = scenario_text.splitlines()
    start = next((i for i, ln in enumerate(lines) if _header(ln) == "limits"), None)
    if start is None:
        raise ScenarioError(source, "limits", "expected a [limits] table to merge the envelope into")
    out: list[str] = lines[: start + 1]
    i = start + 1
    while i < len(lines) and _header(lines[i]) is None:
        key = _key(lines[i])
        n = _value_lines(lines, i) if key else 1
        if key not in LIMIT_KEYS:
            out.extend(lines[i: i + n])
        i += n
    while out and not out[-1].strip():
        out.pop()
    rest = lines[i:]
    kept_rest: list[str] = []
    skipping = False
    for line in rest:
        h = _header(line)
        if h is not None:
            skipping = h == "limits.energy_rate"
        if not skipping:
            kept_rest.append(line)
    snippet_lines = snippet.rstrip("\n").splitlines()
    merged = out + snippet_lines + ([""] if kept_rest else []) + kept_rest
    text = "\n".join(merged) + "\n"
    tomllib.loads(text)  # a broken merge is a bug here, not the user's input
    return text


# -- JSON record -------------------------------------------------------------------------------

def _trim(p: TrimPoint) -> dict[str, Any]:
    return {"speed_mps": p.speed, "bank_deg": math.degrees(p.bank), "gamma_deg": math.degrees(p.gamma),
            "throttle": p.throttle, "elevator": p.elevator, "aileron": p.aileron, "rudder": p.rudder,
            "alpha_deg": math.degrees(p.alpha), "theta_deg": math.degrees(p.theta)}


def _run(r: EnergyRun) -> dict[str, Any]:
    return {"throttle": r.throttle, "ok": r.ok, "note": r.note, "energy_rate_mps2": r.energy_rate,
            "onset_mps2": r.onset, "rise_time_s": r.rise_time, "drift_mps2": r.drift,
            "window_s": list(r.window), "start_altitude_m": r.altitude, "mean_speed_mps": r.mean_speed,
            "max_speed_error_mps": r.speed_error, "mean_altitude_m": r.mean_altitude,
            "mean_gamma_deg": math.degrees(r.mean_gamma), "lateral_measured_mps2": r.lateral_measured,
            "bank_deg": math.degrees(r.bank), "max_bank_error_deg": math.degrees(r.bank_error),
            "max_sideslip_deg": math.degrees(r.max_sideslip), "elevator_mean": r.elevator_mean,
            "elevator_saturated_share": r.elevator_saturated, "trim_throttle": r.trim_throttle}


def _cell(c: Cell) -> dict[str, Any]:
    return {"speed_mps": c.speed, "lateral_mps2": c.lateral, "bound": c.which,
            "energy_rate_mps2": c.value, "note": c.note,
            "trim_gamma_deg": math.degrees(c.trim_gamma) if math.isfinite(c.trim_gamma) else None,
            "trim_rate_mps2": c.trim_rate,
            "run": _run(c.run) if c.run is not None else None,
            "attempts": [_run(r) for r in c.attempts]}


def envelope_record(env: Envelope) -> dict[str, Any]:
    import jsbsim

    s, c = env.suggestion, env.climb
    deg = math.degrees
    return {
        "format": FORMAT,
        "airframe": env.airframe,
        "jsbsim_version": jsbsim.__version__,
        "conditions": {
            "altitude_m": env.altitude, "dt_s": env.dt, "settle_s": env.settle, "window_s": env.window,
            "onset_s": 2.0, "air": "calm, no turbulence, terrain at 0 m",
            "energy_rate": "slope of V^2/2 + g h over the window after the settle time, divided by the "
                           "mean airspeed; airspeed held on the pitch, bank on the aileron, sideslip "
                           "and yaw rate on the rudder; the window is centred on the altitude",
            "turn": "lateral a: a coordinated level turn at bank atan(a/g), JSBSim turn trim",
            "bank_limit": "the steepest steady level turn that JSBSim trims (to 0.25 deg)",
            "trim_check": "per cell, the steepest climb (max) or descent (min) JSBSim trims in the "
                          "same state (to 0.05 deg): trim_rate = g sin(that angle)",
        },
        "hold_gains": asdict(env.gains),
        "trim_band": {"low_mps": env.band.low, "high_mps": env.band.high,
                      "points": [_trim(p) for p in env.band.points], "failed_mps": list(env.band.failed)},
        "requested_speeds_mps": list(env.requested_speeds),
        "dropped_speeds": [{"speed_mps": v, "reason": why} for v, why in env.dropped],
        "bank_limits": [{"speed_mps": b.speed, "bank_deg": deg(b.bank), "lateral_mps2": b.lateral,
                         "limited_by": b.limited_by, "trim": _trim(b.trim)} for b in env.bank_limits],
        "energy_rate": {"speed_mps": list(env.speeds), "lateral_mps2": list(env.lateral),
                        "min": env.e_min, "max": env.e_max,
                        "min_rounded": rounded_table(env, "min"), "max_rounded": rounded_table(env, "max")},
        "cells": [_cell(x) for x in env.cells],
        "climb_sink": {"speed_mps": c.speed, "climb_gamma_deg": deg(c.climb_gamma),
                       "climb_rate_mps": c.climb_rate, "sink_gamma_deg": deg(c.sink_gamma),
                       "sink_rate_mps": c.sink_rate,
                       "trim_climb_gamma_deg": deg(c.trim_climb_gamma),
                       "trim_sink_gamma_deg": deg(c.trim_sink_gamma), "trim_check": env.trim_check,
                       "best_climb_rate_mps": c.best_climb_rate, "best_climb_speed_mps": c.best_climb_speed,
                       "least_sink_rate_mps": c.least_sink_rate, "least_sink_speed_mps": c.least_sink_speed},
        "planning_speed_mps": env.planning_speed,
        "suggestion": {"speed": list(s.speed), "flight_path_angle_deg": list(s.flight_path_angle_deg),
                       "accel_min": list(s.accel_min), "accel_max": list(s.accel_max),
                       "safe_lateral_mps2": s.safe_lateral, "safe_bank_deg": s.safe_bank_deg,
                       "rules": s.rules},
        "timing": {"wall_s": env.wall_seconds, "simulated_s": env.simulated_seconds, "trims": env.trims},
    }


def write_envelope(env: Envelope, out: str | Path, picture: bool = True) -> list[Path]:
    """FILE (TOML snippet), FILE.json and FILE.png, written in a temporary directory and moved
    into place together; returns the paths written."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    targets = [out, out.with_suffix(".json")] + ([out.with_suffix(".png")] if picture else [])
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        staged = [tmp / p.name for p in targets]
        write_text_atomic(staged[0], envelope_toml(env))
        write_json(staged[1], envelope_record(env))
        if picture:
            from rendezvous.plots.envelope import plot_envelope

            plot_envelope(env, staged[2])
        for src, dst in zip(staged, targets, strict=True):
            src.replace(dst)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return targets
