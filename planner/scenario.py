"""Scenario files: TOML in human units (degrees) -> plain dataclasses in SI units and radians.

`load_scenario(path)` reads and validates a file; `scenario_from_dict(data)` validates an
already-parsed table (plan.json carries the scenario in the same human form, see `to_dict`).
Every error names the file, the dotted key and what was expected (`rendezvous.infra.errors.ScenarioError`).
Sections are small loader functions over `TableReader`; adding one is adding a function.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from rendezvous.planner.formation import SHAPES, enclosing_circle, named_offsets

from rendezvous.infra.errors import ScenarioError, read_text
from rendezvous.infra.tomlreader import TableReader

G = 9.80665  # standard gravity, m/s^2

# Tracking margin added to the separation distance when a scenario does not set one: the SITL's
# measured tracking error on J3Cub plans (11-16 m of separation lost in calm air, see
# docs/j3cub.md). Scenarios that reproduce the paper set 0 explicitly.
DEFAULT_SEPARATION_MARGIN = 15.0
# The same for obstacles: UAVs inside the energy limits track the plan within 2-5 m (measured in
# the SITL); the planner keeps this much clear of every obstacle unless a scenario says otherwise.
DEFAULT_OBSTACLE_MARGIN = 10.0


@dataclass(frozen=True)
class Origin:
    lat: float  # deg
    lon: float  # deg
    alt: float  # m above mean sea level


@dataclass(frozen=True)
class Zone:
    center: tuple[float, float]  # x north, y east (m)
    radius: float


@dataclass(frozen=True)
class Formation:
    shape: str
    spacing: float | tuple[float, float] | None
    offsets: np.ndarray  # (N, 3): dx north, dy east, dh up, relative to point 1

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, Formation) and self.shape == other.shape
                and self.spacing == other.spacing and np.array_equal(self.offsets, other.offsets))

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True)
class FinalState:
    altitude: float
    speed: float
    course: float  # rad, clockwise from north
    flight_path_angle: float  # rad


@dataclass(frozen=True)
class EnergyRateLimits:
    """Bounds on the specific excess power g sin(gamma) + dV/dt (m/s^2).

    A table over airspeed (columns) and |lateral acceleration| (rows), interpolated bilinearly
    and held constant outside the grid. A constant pair is a 1 x 1 table.
    """

    speed: tuple[float, ...]
    lateral: tuple[float, ...]
    minimum: np.ndarray  # (len(lateral), len(speed))
    maximum: np.ndarray

    def bounds(self, speed: np.ndarray, lateral: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (_bilinear(self.speed, self.lateral, self.minimum, speed, lateral),
                _bilinear(self.speed, self.lateral, self.maximum, speed, lateral))

    def gradients(self, speed: np.ndarray, lateral: np.ndarray, which: str
                  ) -> tuple[np.ndarray, np.ndarray]:
        """d bound / d speed and d bound / d |lateral| (piecewise-constant slopes)."""
        table = self.minimum if which == "min" else self.maximum
        eps_v, eps_a = 1e-3, 1e-3
        f = _bilinear
        dv = (f(self.speed, self.lateral, table, speed + eps_v, lateral)
              - f(self.speed, self.lateral, table, speed - eps_v, lateral)) / (2 * eps_v)
        da = (f(self.speed, self.lateral, table, speed, lateral + eps_a)
              - f(self.speed, self.lateral, table, speed, np.maximum(lateral - eps_a, 0.0))
              ) / (lateral + eps_a - np.maximum(lateral - eps_a, 0.0))
        return dv, da

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, EnergyRateLimits) and self.speed == other.speed
                and self.lateral == other.lateral
                and np.array_equal(self.minimum, other.minimum)
                and np.array_equal(self.maximum, other.maximum))

    __hash__ = None  # type: ignore[assignment]


def _bilinear(xs: tuple[float, ...], ys: tuple[float, ...], table: np.ndarray,
              x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear interpolation in a (len(ys), len(xs)) table, constant outside the grid."""
    x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
    shape = x.shape
    x, y = x.ravel(), y.ravel()
    xg, yg = np.asarray(xs), np.asarray(ys)
    if len(xs) > 1:
        rows = np.array([np.interp(x, xg, table[r]) for r in range(len(ys))])
    else:
        rows = np.repeat(table[:, :1], len(x), axis=1)
    if len(ys) == 1:
        out = rows[0]
    else:
        yc = np.clip(y, yg[0], yg[-1])
        idx = np.clip(np.searchsorted(yg, yc, side="right") - 1, 0, len(ys) - 2)
        w = (yc - yg[idx]) / (yg[idx + 1] - yg[idx])
        cols = np.arange(len(x))
        out = (1.0 - w) * rows[idx, cols] + w * rows[idx + 1, cols]
    return out.reshape(shape)


@dataclass(frozen=True)
class Limits:
    altitude: tuple[float, float]
    speed: tuple[float, float]
    flight_path_angle: tuple[float, float]  # rad
    accel_min: tuple[float, float, float]  # u1 tangential, u2 lateral, u3 normal (m/s^2)
    accel_max: tuple[float, float, float]
    x: tuple[float, float] = (-math.inf, math.inf)
    y: tuple[float, float] = (-math.inf, math.inf)
    energy_rate: EnergyRateLimits | None = None
    separation_margin: float = DEFAULT_SEPARATION_MARGIN  # m added to R when planning
    obstacle_margin: float = DEFAULT_OBSTACLE_MARGIN  # m added to every obstacle radius when planning
    speed_headroom: float = 0.0  # m/s kept away from both speed limits when planning
    # m/s^2 at which the headroom band closes in on a UAV that starts outside it (0: every UAV
    # starts inside it); a plan handed over in flight starts from whatever speed the aircraft has
    speed_headroom_ramp: float = 0.0

    @property
    def u_min(self) -> np.ndarray:
        return np.array(self.accel_min)

    @property
    def u_max(self) -> np.ndarray:
        return np.array(self.accel_max)

    @property
    def planning_speed(self) -> tuple[float, float]:
        """Speed band the planner may use: the limits less the headroom on both sides."""
        return self.speed[0] + self.speed_headroom, self.speed[1] - self.speed_headroom

    def planning_speed_band(self, v0: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi), each (N, M): the speed band of UAVs starting at speeds `v0` (N,) at times `t`
        (M,) since the start: `planning_speed`, widened for a UAV that starts outside it by what
        it has not yet been able to close at `speed_headroom_ramp` m/s^2 (within `speed`)."""
        v0 = np.asarray(v0, dtype=float)[:, None]
        t = np.asarray(t, dtype=float)[None, :]
        lo, hi = self.planning_speed
        if self.speed_headroom_ramp <= 0.0:
            shape = (v0.shape[0], t.shape[1])
            return np.full(shape, lo), np.full(shape, hi)
        r = self.speed_headroom_ramp * t
        return (np.clip(v0 + r, min(self.speed[0], lo), lo),
                np.clip(v0 - r, hi, max(self.speed[1], hi)))


@dataclass(frozen=True)
class Obstacle:
    center: tuple[float, float]
    radius: float


@dataclass(frozen=True)
class UAV:
    id: int
    position: tuple[float, float, float]  # x north, y east, h up (m)
    speed: float
    course: float  # rad
    flight_path_angle: float  # rad

    @property
    def state(self) -> np.ndarray:
        """Initial state s0 = (x, y, h, V, chi, gamma)."""
        return np.array([*self.position, self.speed, self.course, self.flight_path_angle])


@dataclass(frozen=True)
class SimConfig:
    airframe: str = "J3Cub"
    rate: float = 50.0  # Hz
    wind: tuple[float, float] | None = None  # north, east (m/s) the SITL flies in; None: [wind]
    turbulence: float = 0.0  # MIL-spec severity 0..7
    seed: int = 0


@dataclass(frozen=True)
class VerifyConfig:
    arrival_spread: float = 1.0  # s
    formation_error: float = 15.0  # m
    separation: float | None = None  # m, None: the scenario's R
    obstacle_clearance: float = 0.0  # m
    margin_after: float = 10.0  # s flown after the rendezvous time
    timeout: float = 60.0  # s of simulated time allowed beyond rendezvous time + margin
    # The right mission on the right vehicle: before an upload and again before a start, a vehicle
    # farther than this from its UAV's planned start is named and nothing is started.
    start_position: float = 250.0  # m, horizontal
    start_altitude: float = 50.0  # m
    start_course: float = math.pi  # rad; the default (180 deg) accepts any course, as a loiter has


@dataclass(frozen=True)
class Scenario:
    name: str
    rendezvous_time: float
    intervals: int
    separation: float
    origin: Origin
    zone: Zone
    formation: Formation
    final: FinalState
    limits: Limits
    obstacles: tuple[Obstacle, ...]
    uavs: tuple[UAV, ...]
    sim: SimConfig = field(default_factory=SimConfig)
    verify: VerifyConfig = field(default_factory=VerifyConfig)
    wind: tuple[float, float] = (0.0, 0.0)  # planned wind, north/east m/s
    source: str | None = field(default=None, compare=False)

    @property
    def n(self) -> int:
        return len(self.uavs)

    @property
    def step(self) -> float:
        return self.rendezvous_time / self.intervals

    @property
    def flight_wind(self) -> tuple[float, float]:
        """The wind the SITL flies in: [sim] wind when given, else the planned [wind]."""
        return self.sim.wind if self.sim.wind is not None else self.wind

    @property
    def planning_separation(self) -> float:
        return self.separation + self.limits.separation_margin

    def uav_index(self, uav_id: int) -> int:
        for i, u in enumerate(self.uavs):
            if u.id == uav_id:
                return i
        raise KeyError(uav_id)

    def first(self, n: int) -> Scenario:
        """The scenario restricted to its first n UAVs and the formation's first n points."""
        if not 1 <= n <= self.n:
            raise ValueError(f"n must be within 1..{self.n}, got {n}")
        form = Formation("custom" if self.formation.shape == "custom" else self.formation.shape,
                         self.formation.spacing, self.formation.offsets[:n].copy())
        return replace(self, uavs=self.uavs[:n], formation=form, name=f"{self.name}-n{n}")

    def with_changes(self, **changes: Any) -> Scenario:
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The scenario in its file form (degrees), so that `scenario_from_dict` reloads it."""
        deg = math.degrees
        lim = self.limits
        limits: dict[str, Any] = {
            "altitude": list(lim.altitude), "speed": list(lim.speed),
            "flight_path_angle": [deg(v) for v in lim.flight_path_angle],
            "accel_min": list(lim.accel_min), "accel_max": list(lim.accel_max),
            "separation_margin": lim.separation_margin, "obstacle_margin": lim.obstacle_margin,
            "speed_headroom": lim.speed_headroom,
        }
        if lim.speed_headroom_ramp > 0.0:
            limits["speed_headroom_ramp"] = lim.speed_headroom_ramp
        if math.isfinite(lim.x[0]) or math.isfinite(lim.x[1]):
            limits["x"] = list(lim.x)
        if math.isfinite(lim.y[0]) or math.isfinite(lim.y[1]):
            limits["y"] = list(lim.y)
        if lim.energy_rate is not None:
            e = lim.energy_rate
            if len(e.speed) == 1 and len(e.lateral) == 1:
                limits["energy_rate"] = [float(e.minimum[0, 0]), float(e.maximum[0, 0])]
            else:
                limits["energy_rate"] = {"speed": list(e.speed), "lateral": list(e.lateral),
                                         "min": e.minimum.tolist(), "max": e.maximum.tolist()}
        form: dict[str, Any] = {"shape": self.formation.shape}
        if self.formation.shape == "custom":
            offs = self.formation.offsets
            cols = 3 if np.any(offs[:, 2] != 0) else 2
            form["offsets"] = offs[:, :cols].tolist()
        else:
            sp = self.formation.spacing
            form["spacing"] = list(sp) if isinstance(sp, tuple) else sp
        ver: dict[str, Any] = {
            "arrival_spread": self.verify.arrival_spread,
            "formation_error": self.verify.formation_error,
            "obstacle_clearance": self.verify.obstacle_clearance,
            "margin_after": self.verify.margin_after, "timeout": self.verify.timeout,
        }
        if self.verify.separation is not None:
            ver["separation"] = self.verify.separation
        for key, value, default in (("start_position", self.verify.start_position, 250.0),
                                    ("start_altitude", self.verify.start_altitude, 50.0),
                                    ("start_course", math.degrees(self.verify.start_course), 180.0)):
            if not math.isclose(value, default):
                ver[key] = value
        return {
            "name": self.name, "rendezvous_time": self.rendezvous_time,
            "intervals": self.intervals, "separation": self.separation,
            "origin": {"lat": self.origin.lat, "lon": self.origin.lon, "alt": self.origin.alt},
            "zone": {"center": list(self.zone.center), "radius": self.zone.radius},
            "formation": form,
            "final": {"altitude": self.final.altitude, "speed": self.final.speed,
                      "course": deg(self.final.course),
                      "flight_path_angle": deg(self.final.flight_path_angle)},
            "limits": limits,
            "obstacles": [{"center": list(o.center), "radius": o.radius} for o in self.obstacles],
            "uavs": [{"id": u.id, "position": list(u.position), "speed": u.speed,
                      "course": deg(u.course), "flight_path_angle": deg(u.flight_path_angle)}
                     for u in self.uavs],
            "sim": {"airframe": self.sim.airframe, "rate": self.sim.rate,
                    "turbulence": self.sim.turbulence, "seed": self.sim.seed,
                    **({"wind": list(self.sim.wind)} if self.sim.wind is not None else {})},
            "verify": ver,
            "wind": {"velocity": list(self.wind)},
        }


# ------------------------------------------------------------------------------------------------
# section loaders


def _origin(r: TableReader) -> Origin:
    return Origin(lat=r.number("lat", minimum=-90.0, maximum=90.0),
                  lon=r.number("lon", minimum=-180.0, maximum=180.0),
                  alt=r.number("alt", minimum=-500.0, maximum=10000.0))


def _zone(r: TableReader) -> Zone:
    c = r.vector("center", 2, what="2 numbers [x north, y east]")
    return Zone(center=(c[0], c[1]), radius=r.number("radius", positive=True))


def _formation(r: TableReader) -> Formation:
    shape = r.string("shape", choices=SHAPES)
    if shape == "custom":
        rows = r.matrix("offsets", (2, 3))
        offs = np.zeros((len(rows), 3))
        for i, row in enumerate(rows):
            offs[i, : len(row)] = row
        if np.any(offs[0] != 0.0):
            raise r.error("offsets[0]", "expected point 1 (the reference point) at [0, 0], got "
                                        f"{list(rows[0])}")
        return Formation(shape, None, offs)
    spacing: float | tuple[float, float]
    if shape == "V":
        sp = r.vector("spacing", 2, what="2 numbers [dx, dy]")
        spacing = (sp[0], sp[1])
    else:
        spacing = r.number("spacing", positive=True)
    return Formation(shape, spacing, np.zeros((0, 3)))  # points generated once N is known


def _final(r: TableReader) -> FinalState:
    return FinalState(altitude=r.number("altitude"), speed=r.number("speed", positive=True),
                      course=math.radians(r.number("course")),
                      flight_path_angle=math.radians(r.number("flight_path_angle", 0.0)))


def _energy_rate(r: TableReader) -> EnergyRateLimits | None:
    if not r.has("energy_rate"):
        return None
    raw = r.table["energy_rate"]
    if isinstance(raw, list):
        lo, hi = r.interval("energy_rate")
        return EnergyRateLimits((0.0,), (0.0,), np.array([[lo]]), np.array([[hi]]))
    t = r.table_reader("energy_rate")
    assert t is not None
    speed = t.vector("speed", tuple(range(1, 64)))
    lateral = t.vector("lateral", tuple(range(1, 64)), default=[0.0])
    for name, grid in (("speed", speed), ("lateral", lateral)):
        if any(b <= a for a, b in zip(grid, grid[1:], strict=False)):
            raise t.error(name, "expected strictly increasing grid values")
    tables = {}
    for name in ("min", "max"):
        rows = t.matrix(name, len(speed))
        if len(rows) != len(lateral):
            raise t.error(name, f"expected {len(lateral)} rows (one per lateral value) of "
                                f"{len(speed)} numbers (one per speed), got {len(rows)} rows")
        tables[name] = np.array(rows)
    if np.any(tables["min"] >= tables["max"]):
        raise t.error("min", "expected every min below the max at the same speed and lateral")
    t.finish()
    return EnergyRateLimits(speed, lateral, tables["min"], tables["max"])


def _limits(r: TableReader) -> Limits:
    gamma = r.interval("flight_path_angle")
    if not (-90.0 < gamma[0] and gamma[1] < 90.0):
        raise r.error("flight_path_angle", f"expected degrees within (-90, 90), got {list(gamma)}")
    amin = r.vector("accel_min", 3, what="3 numbers [u1, u2, u3] (m/s^2)")
    amax = r.vector("accel_max", 3, what="3 numbers [u1, u2, u3] (m/s^2)")
    for i in range(3):
        if not amin[i] < amax[i]:
            raise r.error("accel_max", f"expected accel_max[{i}] > accel_min[{i}], got "
                                       f"{amax[i]:g} <= {amin[i]:g}")
    speed = r.interval("speed", positive=True)
    headroom = r.number("speed_headroom", 0.0, minimum=0.0)
    if speed[0] + headroom >= speed[1] - headroom:
        raise r.error("speed_headroom", f"expected less than half the speed band "
                                        f"({0.5 * (speed[1] - speed[0]):g} m/s), got {headroom:g}")
    return Limits(
        altitude=r.interval("altitude"), speed=speed,
        flight_path_angle=(math.radians(gamma[0]), math.radians(gamma[1])),
        accel_min=(amin[0], amin[1], amin[2]), accel_max=(amax[0], amax[1], amax[2]),
        x=r.interval("x") if r.has("x") else (-math.inf, math.inf),
        y=r.interval("y") if r.has("y") else (-math.inf, math.inf),
        energy_rate=_energy_rate(r),
        separation_margin=r.number("separation_margin", DEFAULT_SEPARATION_MARGIN, minimum=0.0),
        obstacle_margin=r.number("obstacle_margin", DEFAULT_OBSTACLE_MARGIN, minimum=0.0),
        speed_headroom=headroom,
        speed_headroom_ramp=r.number("speed_headroom_ramp", 0.0, minimum=0.0),
    )


def _obstacle(r: TableReader) -> Obstacle:
    c = r.vector("center", 2, what="2 numbers [x north, y east]")
    return Obstacle(center=(c[0], c[1]), radius=r.number("radius", positive=True))


def _uav(r: TableReader) -> UAV:
    p = r.vector("position", 3, what="3 numbers [x north, y east, h up] (m)")
    return UAV(id=r.integer("id", minimum=1, maximum=255), position=(p[0], p[1], p[2]),
               speed=r.number("speed", positive=True), course=math.radians(r.number("course")),
               flight_path_angle=math.radians(r.number("flight_path_angle", 0.0)))


def _sim(r: TableReader) -> SimConfig:
    w = r.vector("wind", 2, what="2 numbers [north, east] (m/s)") if r.has("wind") else None
    return SimConfig(airframe=r.string("airframe", "J3Cub"),
                     rate=r.number("rate", 50.0, minimum=10.0, maximum=1000.0),
                     wind=(w[0], w[1]) if w is not None else None,
                     turbulence=r.number("turbulence", 0.0, minimum=0.0, maximum=7.0),
                     seed=r.integer("seed", 0, minimum=0))


def _verify(r: TableReader) -> VerifyConfig:
    sep = r.number("separation", minimum=0.0) if r.has("separation") else None
    return VerifyConfig(arrival_spread=r.number("arrival_spread", 1.0, positive=True),
                        formation_error=r.number("formation_error", 15.0, positive=True),
                        separation=sep,
                        obstacle_clearance=r.number("obstacle_clearance", 0.0),
                        margin_after=r.number("margin_after", 10.0, minimum=0.0),
                        timeout=r.number("timeout", 60.0, positive=True),
                        start_position=r.number("start_position", 250.0, positive=True),
                        start_altitude=r.number("start_altitude", 50.0, positive=True),
                        start_course=math.radians(r.number("start_course", 180.0, positive=True)))


def _wind(r: TableReader) -> tuple[float, float]:
    w = r.vector("velocity", 2, what="2 numbers [north, east] (m/s)")
    return (w[0], w[1])


# ------------------------------------------------------------------------------------------------


def scenario_from_dict(data: Any, source: str | Path | None = None) -> Scenario:
    """Validate a parsed scenario table (file form, degrees) and build the `Scenario`."""
    r = TableReader(data, source)
    name = r.string("name")
    tf = r.number("rendezvous_time", positive=True)
    k = r.integer("intervals", minimum=2, maximum=2000)
    sep = r.number("separation", minimum=0.0)
    origin = r.section("origin", _origin)
    zone = r.section("zone", _zone)
    formation = r.section("formation", _formation)
    final = r.section("final", _final)
    limits = r.section("limits", _limits)
    obstacles = []
    for o in r.array_of_tables("obstacles", []):
        obstacles.append(_obstacle(o))
        o.finish()
    uav_readers = r.array_of_tables("uavs")
    if not uav_readers:
        raise r.error("uavs", "expected at least one [[uavs]] table")
    uavs = []
    for u in uav_readers:
        uavs.append(_uav(u))
        u.finish()
    sim = r.section("sim", _sim, SimConfig())
    verify = r.section("verify", _verify, VerifyConfig())
    wind = r.section("wind", _wind, (0.0, 0.0))
    if r.has("campaign"):  # Monte Carlo dispersions, validated here and read by `rendezvous campaign`
        from rendezvous.planner.dispersions import load_dispersions

        load_dispersions(r.table_reader("campaign").table, source)
    r.finish()

    n = len(uavs)
    if formation.shape != "custom":
        formation = Formation(formation.shape, formation.spacing,
                              named_offsets(formation.shape, n, formation.spacing))
    scenario = Scenario(name=name, rendezvous_time=tf, intervals=k, separation=sep, origin=origin,
                        zone=zone, formation=formation, final=final, limits=limits,
                        obstacles=tuple(obstacles), uavs=tuple(uavs), sim=sim, verify=verify,
                        wind=wind, source=str(source) if source is not None else None)
    _check_consistency(scenario, r)
    return scenario


def _check_consistency(s: Scenario, r: TableReader) -> None:
    seen: dict[int, int] = {}
    for i, u in enumerate(s.uavs):
        if u.id in seen:
            raise r.error(f"uavs[{i}].id", f"duplicate UAV id {u.id} (also uavs[{seen[u.id]}])")
        seen[u.id] = i
    npts = len(s.formation.offsets)
    if npts != s.n:
        raise r.error("formation.offsets", f"expected {s.n} formation points (one per UAV), got "
                                           f"{npts}")
    lim = s.limits
    for i, u in enumerate(s.uavs):
        key = f"uavs[{i}]"
        _within(r, f"{key}.position[2]", u.position[2], lim.altitude, "limits.altitude", "m")
        _within(r, f"{key}.speed", u.speed, lim.speed, "limits.speed", "m/s")
        _within(r, f"{key}.flight_path_angle", math.degrees(u.flight_path_angle),
                tuple(math.degrees(v) for v in lim.flight_path_angle), "limits.flight_path_angle",
                "deg")
        _within(r, f"{key}.position[0]", u.position[0], lim.x, "limits.x", "m")
        _within(r, f"{key}.position[1]", u.position[1], lim.y, "limits.y", "m")
        for j, o in enumerate(s.obstacles):
            d = math.hypot(u.position[0] - o.center[0], u.position[1] - o.center[1])
            if d < o.radius:
                raise r.error(f"{key}.position", f"UAV {u.id} starts inside obstacles[{j}] "
                                                 f"({d:.1f} m from its centre, radius {o.radius:g})")
    for j in range(npts):
        alt = s.final.altitude + s.formation.offsets[j, 2]
        _within(r, "final.altitude", alt, lim.altitude, "limits.altitude", "m")
    _within(r, "final.speed", s.final.speed, lim.planning_speed,
            "limits.speed (less limits.speed_headroom)", "m/s")
    _within(r, "final.flight_path_angle", math.degrees(s.final.flight_path_angle),
            tuple(math.degrees(v) for v in lim.flight_path_angle), "limits.flight_path_angle", "deg")
    _, radius = enclosing_circle(s.formation.offsets)
    if radius > s.zone.radius + 1e-9:
        raise r.error("formation", f"the formation does not fit in the zone: it needs a circle of "
                                   f"radius {radius:.1f} m, zone.radius is {s.zone.radius:g} m")
    if s.n >= 2:
        offs = s.formation.offsets
        d = np.linalg.norm(offs[:, None, :] - offs[None, :, :], axis=-1)
        d[np.diag_indices(s.n)] = np.inf
        i, j = np.unravel_index(np.argmin(d), d.shape)
        if d[i, j] < s.separation:
            raise r.error("formation", f"points {i + 1} and {j + 1} are {d[i, j]:.1f} m apart, "
                                       f"closer than separation = {s.separation:g} m")


def _within(r: TableReader, key: str, value: float, bounds: tuple[float, float], limit_key: str,
            unit: str) -> None:
    lo, hi = bounds
    if not (lo - 1e-9 <= value <= hi + 1e-9):
        raise r.error(key, f"{value:g} {unit} is outside {limit_key} = [{lo:g}, {hi:g}]")


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file."""
    p = Path(path)
    text = read_text(p, ScenarioError)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(p, None, f"not valid TOML: {exc}") from None
    return scenario_from_dict(data, p)
