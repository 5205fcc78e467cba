"""Airframe variations on the real JSBSim J3Cub (weight, engine power, drag), and the sensor noise
the autopilot sees (its statistics, the truth left alone)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rendezvous.sim.aircraft import Aircraft, AircraftSample
from rendezvous.sim.variation import DRAG_TERM, NoisySensors, airframe_prepare, drag_variant


def _trimmed(ac: Aircraft) -> Aircraft:
    ac.start(47.4, 8.5, 988.0, 30.0, 0.0)
    return ac


def test_mass_power_and_drag_change_the_airframe_before_trim():
    base = _trimmed(Aircraft("J3Cub", 0.02))
    prepare = airframe_prepare({0: (0.05, -0.10, 0.10)})
    ac = Aircraft("J3Cub", 0.02)
    ac = prepare(0, ac) or ac
    _trimmed(ac)
    dry = base["inertia/weight-lbs"] - base["propulsion/total-fuel-lbs"]  # without fuel
    assert ac["inertia/weight-lbs"] - base["inertia/weight-lbs"] == pytest.approx(0.05 * dry, rel=1e-6)
    assert ac["propulsion/engine/volumetric-efficiency"] == pytest.approx(
        0.9 * base["propulsion/engine/volumetric-efficiency"], rel=1e-9)
    others = ac["aero/force/Drag_basic"] + ac["aero/force/Drag_induced"]
    assert ac[DRAG_TERM] > 0.0 and ac[DRAG_TERM] < 0.2 * others
    # heavier, draggier, weaker: it needs more throttle to hold the same trimmed state
    assert ac.trimmed.throttle > base.trimmed.throttle + 0.02


def test_drag_variant_is_written_once_per_factor():
    a, b = drag_variant("J3Cub", 0.05), drag_variant("J3Cub", 0.05)
    assert a == b and (a / "J3Cub" / "J3Cub.xml").is_file()
    assert drag_variant("J3Cub", -0.05) != a
    assert "<value>-0.050000</value>" in (drag_variant("J3Cub", -0.05) / "J3Cub" / "J3Cub.xml").read_text()


class _Recorder:
    """Records what an autopilot is given."""

    mode = "track"

    def __init__(self):
        self.seen = []

    def update(self, t, x, y, h, vn, ve, vu, s):
        self.seen.append((x, y, h, s.airspeed, s.alt))
        return (0.0, 0.0, 0.0, 0.5)


def test_noisy_sensors_have_the_stated_deviation_and_correlation():
    inner = _Recorder()
    noisy = NoisySensors(inner, 0.02, position=2.0, airspeed=0.5, time_constant=2.0, seed=3)
    s = AircraftSample()
    s.airspeed, s.alt = 30.0, 1000.0
    for k in range(50_000):
        assert noisy.update(k * 0.02, 100.0, 200.0, 500.0, 30.0, 0.0, 0.0, s) == (0.0, 0.0, 0.0, 0.5)
    e = np.array(inner.seen) - np.array([100.0, 200.0, 500.0, 30.0, 1000.0])
    assert e[:, 0].std() == pytest.approx(2.0, rel=0.2) and e[:, 3].std() == pytest.approx(0.5, rel=0.2)
    assert np.allclose(e[:, 2], e[:, 4])  # the altitude error is the same in h and in the sample
    lag = int(2.0 / 0.02)  # correlation exp(-1) one time constant apart
    c = np.corrcoef(e[:-lag, 0], e[lag:, 0])[0, 1]
    assert c == pytest.approx(math.exp(-1.0), abs=0.15)
    assert s.airspeed == 30.0 and s.alt == 1000.0  # the truth is not touched
    assert noisy.mode == "track"  # everything else is the autopilot's
