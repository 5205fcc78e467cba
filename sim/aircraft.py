"""One simulated airframe: a JSBSim `FGFDMExec`, started airborne and trimmed at a given state.

`resolve_airframe(name)` finds a shipped JSBSim aircraft by name, or one of ours under
`configs/aircraft/NAME/NAME.xml`. `Aircraft(airframe, dt)` loads it (quiet console);
`start(...)` places it at a geodetic position with an airspeed, course and flight-path angle,
trims it there (engine running), then sets the wind so that the *air* velocity is the one asked
for and the ground velocity is air + wind; `set_turbulence` adds MIL-spec turbulence. The
per-step interface is small and fast: `sense(s)` fills an `AircraftSample` from cached property
nodes (SI units, radians), `command(...)` writes the four controls, `step()` advances one dt.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from rendezvous.infra.errors import InputError
from rendezvous.infra.resources import aircraft_dir

os.environ.setdefault("JSBSIM_DEBUG", "0")  # before any FGFDMExec: no banner on the console

FT = 0.3048  # m per ft
G_ACCEL = 9.80665  # m/s^2
KT = 0.514444  # m/s per knot
OUR_AIRCRAFT = aircraft_dir()

# MIL-F-8785C low-altitude turbulence: wind speed at 20 ft (knots) for our severity 0..7;
# JSBSim's severity index (probability of exceedance row) is used as given above 2000 ft.
_W20_KT = (0.0, 5.0, 10.0, 15.0, 30.0, 37.5, 45.0, 52.5)


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence C-level stdout (JSBSim prints trim diagnostics there regardless of debug level)."""
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError):
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        _flush_c_stdio()  # JSBSim's std::cout goes through C stdio's buffer: empty it here
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def _flush_c_stdio() -> None:
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass


class SimError(InputError):
    """The simulator cannot do what the scenario asks (unknown airframe, untrimmable state)."""


def _jsbsim():  # noqa: ANN202 - the module, imported late (heavy)
    import jsbsim

    return jsbsim


def shipped_airframes() -> list[str]:
    root = Path(_jsbsim().get_default_root_dir()) / "aircraft"
    return sorted(p.name for p in root.iterdir() if (p / f"{p.name}.xml").is_file())


def resolve_airframe(name: str, source: str | Path | None = None,
                     key: str = "sim.airframe") -> Path | None:
    """The aircraft directory to add to JSBSim's path for `name` (None: a shipped model).

    Ours (configs/aircraft/NAME/NAME.xml) win over a shipped model of the same name.
    """
    if (OUR_AIRCRAFT / name / f"{name}.xml").is_file():
        return OUR_AIRCRAFT
    root = Path(_jsbsim().get_default_root_dir()) / "aircraft"
    if name and "/" not in name and (root / name / f"{name}.xml").is_file():
        return None
    shipped = ", ".join(shipped_airframes()[:12])
    raise SimError(source, key, f"unknown airframe {name!r}: expected a JSBSim aircraft name "
                                f"({shipped}, ...) or one of ours as configs/aircraft/{name}/{name}.xml")


class AircraftSample:
    """What the autopilot's sensors see, SI units and radians (filled in place each step)."""

    __slots__ = ("lat", "lon", "alt", "vn", "ve", "vd", "airspeed", "phi", "theta", "psi",
                 "p", "q", "r", "alpha", "beta")

    def __init__(self) -> None:
        for name in self.__slots__:
            setattr(self, name, 0.0)


@dataclass(frozen=True)
class TrimmedControls:
    aileron: float
    elevator: float  # total elevator (pitch trim + elevator command), -1..1
    rudder: float
    throttle: float


_SENSE = ("position/lat-geod-deg", "position/long-gc-deg", "position/geod-alt-ft",
          "velocities/v-north-fps", "velocities/v-east-fps", "velocities/v-down-fps",
          "velocities/vt-fps", "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad",
          "velocities/p-rad_sec", "velocities/q-rad_sec", "velocities/r-rad_sec",
          "aero/alpha-rad", "aero/beta-rad")
_CONTROLS = ("fcs/aileron-cmd-norm", "fcs/elevator-cmd-norm", "fcs/rudder-cmd-norm",
             "fcs/throttle-cmd-norm")


class Aircraft:
    """A JSBSim aircraft with cached property nodes for the per-step reads and writes."""

    def __init__(self, airframe: str = "J3Cub", dt: float = 0.02,
                 source: str | Path | None = None, aircraft_path: str | Path | None = None) -> None:
        """`aircraft_path`: load `airframe` from this aircraft directory instead of resolving it."""
        jsbsim = _jsbsim()
        path = Path(aircraft_path) if aircraft_path is not None else resolve_airframe(airframe, source)
        self.airframe = airframe
        self.dt = float(dt)
        self.fdm = jsbsim.FGFDMExec(None)
        self.fdm.set_debug_level(0)
        if path is not None:
            self.fdm.set_aircraft_path(str(path))
        if not self.fdm.load_model(airframe):
            raise SimError(source, "sim.airframe", f"JSBSim could not load the airframe {airframe!r}")
        self.fdm.set_dt(self.dt)
        pm = self.fdm.get_property_manager()
        self._sense = [pm.get_node(name, True) for name in _SENSE]
        self._ctl = [pm.get_node(name, True).set_double_value for name in _CONTROLS]
        self._run = self.fdm.run
        self.pitch_trim = 0.0
        self.trimmed = TrimmedControls(0.0, 0.0, 0.0, 0.0)
        self.wind = (0.0, 0.0)

    # -- set-up -------------------------------------------------------------------------------

    def start(self, lat: float, lon: float, alt: float, airspeed: float, course: float,
              gamma: float = 0.0, wind: tuple[float, float] = (0.0, 0.0),
              terrain: float = 0.0) -> TrimmedControls:
        """Place and trim the aircraft: air velocity `airspeed` along `course` (rad, clockwise
        from north) climbing at `gamma` (rad), in a steady wind (north, east m/s), over flat
        terrain at `terrain` m above sea level (turbulence depends on the height above it).

        Raises `jsbsim.TrimFailureError` when the airframe cannot fly that state.
        """
        f = self.fdm
        f["ic/terrain-elevation-ft"] = terrain / FT
        f["ic/lat-geod-deg"] = lat
        f["ic/long-gc-deg"] = lon
        f["ic/h-sl-ft"] = alt / FT
        f["ic/vt-fps"] = airspeed / FT
        f["ic/psi-true-deg"] = math.degrees(course)
        f["ic/gamma-deg"] = math.degrees(gamma)
        f["ic/phi-deg"] = 0.0
        f.run_ic()
        f["propulsion/set-running"] = -1
        f.run()
        with quiet_stdout():
            f["simulation/do_simple_trim"] = 1  # raises TrimFailureError
        self.pitch_trim = f["fcs/pitch-trim-cmd-norm"]
        self.trimmed = TrimmedControls(aileron=f["fcs/aileron-cmd-norm"],
                                       elevator=self.pitch_trim + f["fcs/elevator-cmd-norm"],
                                       rudder=f["fcs/rudder-cmd-norm"],
                                       throttle=f["fcs/throttle-cmd-norm"])
        # Re-initialise at the trimmed attitude with ground velocity = air velocity + wind
        # (trim works in calm air; setting the wind alone would change the airspeed instead).
        vn, ve, vd = f["velocities/v-north-fps"], f["velocities/v-east-fps"], f["velocities/v-down-fps"]
        theta = f["attitude/theta-rad"]
        lat_t, lon_t, h_t = f["position/lat-geod-deg"], f["position/long-gc-deg"], f["position/h-sl-ft"]
        f["ic/lat-geod-deg"] = lat_t
        f["ic/long-gc-deg"] = lon_t
        f["ic/h-sl-ft"] = h_t + alt / FT - f["position/geod-alt-ft"]  # exact ellipsoid height
        f["ic/psi-true-rad"] = course
        f["ic/theta-rad"] = theta
        f["ic/phi-rad"] = 0.0
        f["ic/vn-fps"] = vn + wind[0] / FT
        f["ic/ve-fps"] = ve + wind[1] / FT
        f["ic/vd-fps"] = vd
        for rate in ("ic/p-rad_sec", "ic/q-rad_sec", "ic/r-rad_sec"):
            f[rate] = 0.0
        f["ic/vw-mag-fps"] = math.hypot(wind[0], wind[1]) / FT
        f["ic/vw-dir-deg"] = math.degrees(math.atan2(wind[1], wind[0]))  # where the air goes
        f["ic/terrain-elevation-ft"] = terrain / FT
        f.run_ic()
        self.set_wind(wind)
        self.command(self.trimmed.aileron, self.trimmed.elevator, self.trimmed.rudder,
                     self.trimmed.throttle)
        return self.trimmed

    def set_wind(self, wind: tuple[float, float]) -> None:
        """Steady wind (north, east) in m/s (the direction the air moves to)."""
        self.wind = (float(wind[0]), float(wind[1]))
        self.fdm["atmosphere/wind-north-fps"] = self.wind[0] / FT
        self.fdm["atmosphere/wind-east-fps"] = self.wind[1] / FT
        self.fdm["atmosphere/wind-down-fps"] = 0.0

    def set_turbulence(self, severity: float, seed: int) -> None:
        """MIL-F-8785C turbulence (JSBSim 'Milspec'); severity 0 (off) .. 7, deterministic seed."""
        f = self.fdm
        f["atmosphere/randomseed"] = int(seed)
        if severity <= 0.0:
            f["atmosphere/turb-type"] = 0
            return
        s = min(7.0, float(severity))
        lo = int(math.floor(s))
        hi = min(7, lo + 1)
        w20 = _W20_KT[lo] + (s - lo) * (_W20_KT[hi] - _W20_KT[lo])
        f["atmosphere/turb-type"] = 3
        f["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = w20 * KT / FT
        f["atmosphere/turbulence/milspec/severity"] = max(1, round(s))

    # -- per step -----------------------------------------------------------------------------

    def sense(self, s: AircraftSample) -> AircraftSample:
        n = self._sense
        s.lat = n[0].get_double_value()
        s.lon = n[1].get_double_value()
        s.alt = n[2].get_double_value() * FT
        s.vn = n[3].get_double_value() * FT
        s.ve = n[4].get_double_value() * FT
        s.vd = n[5].get_double_value() * FT
        s.airspeed = n[6].get_double_value() * FT
        s.phi = n[7].get_double_value()
        s.theta = n[8].get_double_value()
        s.psi = n[9].get_double_value()
        s.p = n[10].get_double_value()
        s.q = n[11].get_double_value()
        s.r = n[12].get_double_value()
        s.alpha = n[13].get_double_value()
        s.beta = n[14].get_double_value()
        return s

    def command(self, aileron: float, elevator: float, rudder: float, throttle: float) -> None:
        """Controls, normalized: aileron/rudder -1..1, total elevator -1..1, throttle 0..1."""
        c = self._ctl
        c[0](aileron)
        c[1](elevator - self.pitch_trim)
        c[2](rudder)
        c[3](throttle)

    def step(self) -> None:
        self._run()

    def __getitem__(self, name: str) -> float:
        return self.fdm[name]
