"""Per-aircraft variations of a dispersed flight: airframe (mass, engine power, drag) and sensor noise.

- Mass: the airframe's point masses (the pilot of the J3Cub) change so that its weight without
  fuel (empty weight and payload, what JSBSim reports before the initial conditions load the
  fuel) changes by the drawn share; engine power: the piston engine's volumetric efficiency (power is
  proportional to it at a given manifold pressure); drag: a variant of the JSBSim model whose
  DRAG axis has one more term, the drawn share of the sum of its other terms. The variant is
  written once per drag factor into a per-user cache folder beside the temporary files, with
  the model's other folders linked, and loaded instead of the original (`airframe_prepare`).
  All three are set before trim, so every aircraft starts trimmed in its own state.
- Sensors: `NoisySensors` stands between the vehicle and its autopilot and adds first-order
  Gauss-Markov errors (standard deviation, time constant) to the position and the airspeed the
  autopilot sees; the aircraft, the flight log and the report keep the true values.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from rendezvous.sim.aircraft import Aircraft, AircraftSample, resolve_airframe

DRAG_TERM = "aero/force/Drag_variation"
_DRAG_AXIS = re.compile(r'<axis\s+name="DRAG"\s*>(.*?)</axis>', re.S)
_FUNCTION = re.compile(r'<function\s+name="([^"]+)"')


def _model_dir(airframe: str) -> Path:
    import jsbsim

    root = resolve_airframe(airframe)
    base = root if root is not None else Path(jsbsim.get_default_root_dir()) / "aircraft"
    return base / airframe


def drag_variant(airframe: str, factor: float) -> Path:
    """The aircraft directory holding `airframe` with its drag times (1 + factor)."""
    src = _model_dir(airframe)
    text = (src / f"{airframe}.xml").read_text(encoding="utf-8")
    m = _DRAG_AXIS.search(text)
    if m is None:
        raise ValueError(f"{airframe}: no DRAG axis in its aerodynamics to vary")
    terms = [n for n in _FUNCTION.findall(m.group(1)) if n != DRAG_TERM]
    props = "".join(f"<property>{n}</property>" for n in terms)
    term = (f'<function name="{DRAG_TERM}"><product><value>{factor:.6f}</value><sum>{props}'
            f"</sum></product></function>\n")
    variant = text[:m.end(1)] + term + text[m.end(1):]
    # the key names the source folder too: the variant's other files are links into it
    key = hashlib.sha1(variant.encode() + str(src.resolve()).encode()).hexdigest()[:12]
    root = Path(tempfile.gettempdir()) / f"rendezvous-airframes-{os.getuid()}" / f"{airframe}-{key}"
    model = root / airframe
    if not (model / f"{airframe}.xml").is_file() or any(not p.exists() for p in model.iterdir()):
        model.mkdir(parents=True, exist_ok=True)
        for entry in src.iterdir():
            link = model / entry.name
            if link.is_symlink() and not link.exists():
                link.unlink()  # into a folder that is gone
            if entry.name != f"{airframe}.xml" and not link.exists():
                try:
                    link.symlink_to(entry)
                except FileExistsError:
                    pass
        tmp = model / f".{airframe}.xml.{os.getpid()}"
        tmp.write_text(variant, encoding="utf-8")
        os.replace(tmp, model / f"{airframe}.xml")
    return root


def vary_airframe(ac: Aircraft, mass: float, power: float) -> None:
    """Weight without fuel times (1 + mass) through the point masses (call before trim); engine
    power times (1 + power)."""
    f = ac.fdm
    pm = f.get_property_manager()
    if mass:
        weight = f["inertia/weight-lbs"]
        names = []
        k = 0
        while pm.hasNode(f"inertia/pointmass-weight-lbs[{k}]"):
            names.append(f"inertia/pointmass-weight-lbs[{k}]")
            k += 1
        if not names:
            raise ValueError(f"{ac.airframe}: no point mass to vary the weight with")
        extra = weight * mass / len(names)
        for n in names:
            f[n] = max(0.0, f[n] + extra)
    if power:
        k = 0
        while pm.hasNode(f"propulsion/engine[{k}]/volumetric-efficiency"):
            n = f"propulsion/engine[{k}]/volumetric-efficiency"
            f[n] = f[n] * (1.0 + power)
            k += 1
        if k == 0:
            raise ValueError(f"{ac.airframe}: no piston engine whose power could be varied")


def airframe_prepare(variations: dict[int, tuple[float, float, float]]
                     ) -> Callable[[int, Aircraft], Aircraft | None]:
    """The fleet's `prepare` hook: scenario index -> (mass, power, drag) shares."""

    def prepare(index: int, ac: Aircraft) -> Aircraft | None:
        mass, power, drag = variations.get(index, (0.0, 0.0, 0.0))
        out = None
        if drag:
            out = Aircraft(ac.airframe, ac.dt, aircraft_path=drag_variant(ac.airframe, drag))
        vary_airframe(out or ac, mass, power)
        return out

    return prepare


class NoisySensors:
    """An autopilot seen through noisy position and airspeed sensors (see the module docstring)."""

    def __init__(self, autopilot: Any, dt: float, position: float, airspeed: float,
                 time_constant: float, seed: int) -> None:
        self._inner = autopilot
        self._rng = np.random.default_rng(seed)
        self._a = math.exp(-dt / time_constant)
        b = math.sqrt(1.0 - self._a**2)
        self._sp, self._sv = position * b, airspeed * b
        self._e = self._rng.standard_normal(4) * np.array([position, position, position, airspeed])
        self._sample = AircraftSample()

    def update(self, t: float, x: float, y: float, h: float, vn: float, ve: float, vu: float,
               s: AircraftSample) -> tuple[float, float, float, float]:
        w = self._rng.standard_normal(4)
        e = self._e
        a = self._a
        e[0] = a * e[0] + self._sp * w[0]
        e[1] = a * e[1] + self._sp * w[1]
        e[2] = a * e[2] + self._sp * w[2]
        e[3] = a * e[3] + self._sv * w[3]
        n = self._sample
        for name in AircraftSample.__slots__:
            setattr(n, name, getattr(s, name))
        n.airspeed = max(0.0, s.airspeed + e[3])
        n.alt = s.alt + e[2]
        return self._inner.update(t, x + e[0], y + e[1], h + e[2], vn, ve, vu, n)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

