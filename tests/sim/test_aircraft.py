"""JSBSim aircraft: airborne trimmed start, wind semantics, turbulence determinism, airframes."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import jsbsim
import pytest
import rendezvous.sim.aircraft as aircraft_module
from rendezvous.sim.aircraft import Aircraft, AircraftSample, SimError, resolve_airframe
from rendezvous.sim.localframe import LocalFrame

ORIGIN = (47.397742, 8.545594, 488.0)


def fly_trimmed(ac: Aircraft, seconds: float) -> AircraftSample:
    s = AircraftSample()
    for _ in range(int(round(seconds / ac.dt))):
        ac.step()
    return ac.sense(s)


def test_starts_trimmed_at_the_requested_state():
    frame = LocalFrame(*ORIGIN)
    lat, lon, alt = frame.to_geodetic(2500.0, 1200.0, 600.0)
    ac = Aircraft("J3Cub", 0.02)
    ac.start(lat, lon, alt, 30.0, math.radians(-45.0), 0.0)
    s = ac.sense(AircraftSample())
    x, y, h = frame.to_local(s.lat, s.lon, s.alt)
    assert abs(x - 2500.0) < 0.01 and abs(y - 1200.0) < 0.01 and abs(h - 600.0) < 0.01
    assert math.hypot(s.vn, s.ve) == pytest.approx(30.0, abs=0.01)
    assert math.degrees(math.atan2(s.ve, s.vn)) == pytest.approx(-45.0, abs=0.01)
    s = fly_trimmed(ac, 5.0)  # trimmed controls hold it (nearly) steady
    assert s.airspeed == pytest.approx(30.0, abs=0.3)
    x, y, h = frame.to_local(s.lat, s.lon, s.alt)
    assert abs(h - 600.0) < 2.0
    assert abs(s.phi) < math.radians(1.0)


def test_climbing_start_and_wind_give_air_velocity_as_asked():
    ac = Aircraft("J3Cub", 0.02)
    ac.start(47.4, 8.5, 500.0, 28.0, math.radians(30.0), math.radians(2.0), wind=(3.0, -4.0))
    s = fly_trimmed(ac, 0.02)
    assert s.airspeed == pytest.approx(28.0, abs=0.05)
    assert abs(s.beta) < math.radians(0.5)
    air_n = s.vn - 3.0
    air_e = s.ve + 4.0
    assert math.degrees(math.atan2(air_e, air_n)) == pytest.approx(30.0, abs=0.3)
    assert -s.vd == pytest.approx(28.0 * math.sin(math.radians(2.0)), abs=0.05)
    assert ac["atmosphere/wind-north-fps"] * 0.3048 == pytest.approx(3.0)


def test_untrimmable_state_raises():
    ac = Aircraft("J3Cub", 0.02)
    with pytest.raises(jsbsim.TrimFailureError):
        ac.start(47.4, 8.5, 500.0, 12.0, 0.0, 0.0)


def test_turbulence_is_deterministic_per_seed():
    def run(seed: int) -> float:
        ac = Aircraft("J3Cub", 0.02)
        ac.start(47.4, 8.5, 500.0, 30.0, 0.0)
        ac.set_turbulence(4.0, seed)
        return fly_trimmed(ac, 5.0).alt

    assert run(3) == run(3)
    assert run(3) != run(4)


def test_airframes_shipped_ours_and_unknown(tmp_path, monkeypatch):
    assert resolve_airframe("J3Cub") is None
    with pytest.raises(SimError) as err:
        resolve_airframe("NoSuchPlane", "scenario.toml")
    assert "scenario.toml: sim.airframe: unknown airframe 'NoSuchPlane'" in str(err.value)
    # one of ours: configs/aircraft/NAME/NAME.xml (a renamed copy of the J3Cub here)
    src = Path(jsbsim.get_default_root_dir()) / "aircraft" / "J3Cub"
    shutil.copytree(src, tmp_path / "MyCub")
    (tmp_path / "MyCub" / "J3Cub.xml").rename(tmp_path / "MyCub" / "MyCub.xml")
    monkeypatch.setattr(aircraft_module, "OUR_AIRCRAFT", tmp_path)
    assert resolve_airframe("MyCub") == tmp_path
    ac = Aircraft("MyCub", 0.02)
    assert ac.start(47.4, 8.5, 500.0, 30.0, 0.0).throttle == pytest.approx(0.57, abs=0.03)
