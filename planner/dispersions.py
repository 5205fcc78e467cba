"""Monte Carlo dispersions: the `[campaign]` table, validated, and the values drawn for run i.

`load_dispersions(table, source)` reads a `[campaign]` table (of a scenario, or of a separate
file given with `--dispersions`) with the strict `TableReader`, so a misspelt key is an
`InputError` naming it. Keys (all optional; angles in degrees, standard deviations unless said):

    [campaign]
    seed = 1                 # campaign seed: run i draws from (seed, i) alone
    mode = "replan"          # "replan": each run plans from its dispersed initial states;
                             # "nominal": every run flies the nominal plan from dispersed states
    [campaign.initial]       # initial state errors: position (m, north and east each), altitude (m),
    position = 20.0          # speed (m/s), course (deg), all normal with these deviations
    altitude = 0.0
    speed = 0.0
    course = 5.0
    [campaign.wind]
    speed = [0.0, 5.0]       # m/s: [min, max] (uniform) or [mean, std] (normal, clipped at 0)
    speed_distribution = "uniform"   # "uniform" | "normal"
    direction = [0.0, 360.0] # deg, where the wind blows FROM, clockwise from north
    direction_distribution = "uniform"
    known = "unknown"        # "known", "unknown" or the fraction (0..1) of runs whose plan knows it
    [campaign.flight]
    turbulence = 3.0         # MIL-F-8785C severity 0..7 (3 = "light", 15 kt at 20 ft), or [min, max]
    [campaign.sensors]       # the SITL autopilot's sensors (first-order Gauss-Markov errors)
    position = 0.0           # m (each axis)
    airspeed = 0.0           # m/s
    time_constant = 2.0      # s
    [campaign.airframe]      # per aircraft, percent (normal)
    mass = 0.0
    power = 0.0
    drag = 0.0
    [campaign.link]
    loss = 0.0               # fraction of upload datagrams lost (only with --mavlink)
    [campaign.uav_loss]
    probability = 0.0        # chance that one UAV (drawn uniformly) is lost during the flight ...
    after = [10.0, 60.0]     # ... at a time uniform in [min, max] s after the start

`draw(dispersions, scenario, seed, i)` gives the `Draw` of run i (plain numbers, JSON-ready);
`dispersed_scenarios(scenario, draw, mode)` the scenario the plan is made for and the one flown.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from rendezvous.planner.scenario import UAV, Scenario

from rendezvous.infra.tomlreader import TableReader

MODES = ("replan", "nominal")
DISTRIBUTIONS = ("uniform", "normal")
KNOWN = ("known", "unknown")
SECTION = "campaign"


@dataclass(frozen=True)
class InitialErrors:
    position: float = 0.0  # m, north and east each
    altitude: float = 0.0  # m
    speed: float = 0.0  # m/s
    course: float = 0.0  # rad


@dataclass(frozen=True)
class WindDispersion:
    speed: tuple[float, float] = (0.0, 0.0)
    speed_distribution: str = "uniform"
    direction: tuple[float, float] = (0.0, 2 * math.pi)  # rad, from
    direction_distribution: str = "uniform"
    known_fraction: float = 0.0  # share of runs whose plan knows the wind


@dataclass(frozen=True)
class SensorNoise:
    position: float = 0.0  # m
    airspeed: float = 0.0  # m/s
    time_constant: float = 2.0  # s


@dataclass(frozen=True)
class AirframeVariation:
    mass: float = 0.0  # percent
    power: float = 0.0
    drag: float = 0.0


@dataclass(frozen=True)
class UavLoss:
    probability: float = 0.0
    after: tuple[float, float] = (10.0, 60.0)  # s after the start


@dataclass(frozen=True)
class Dispersions:
    seed: int = 0
    mode: str = "replan"
    initial: InitialErrors = field(default_factory=InitialErrors)
    wind: WindDispersion = field(default_factory=WindDispersion)
    turbulence: tuple[float, float] = (0.0, 0.0)  # severity [min, max] (uniform; equal: fixed)
    sensors: SensorNoise = field(default_factory=SensorNoise)
    airframe: AirframeVariation = field(default_factory=AirframeVariation)
    link_loss: float = 0.0
    uav_loss: UavLoss = field(default_factory=UavLoss)
    source: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """The file form (degrees), as written into the campaign's summary."""
        deg = math.degrees
        w = self.wind
        return {"seed": self.seed, "mode": self.mode,
                "initial": {"position": self.initial.position, "altitude": self.initial.altitude,
                            "speed": self.initial.speed, "course": deg(self.initial.course)},
                "wind": {"speed": list(w.speed), "speed_distribution": w.speed_distribution,
                         "direction": [deg(v) for v in w.direction],
                         "direction_distribution": w.direction_distribution,
                         "known": w.known_fraction},
                "flight": {"turbulence": list(self.turbulence)},
                "sensors": asdict(self.sensors), "airframe": asdict(self.airframe),
                "link": {"loss": self.link_loss},
                "uav_loss": {"probability": self.uav_loss.probability,
                             "after": list(self.uav_loss.after)}}


# ------------------------------------------------------------------------------------------------
# reading


def _pair_or_number(r: TableReader, name: str, default: tuple[float, float], minimum: float,
                    maximum: float, what: str) -> tuple[float, float]:
    if not r.has(name):
        r.number(name, 0.0)  # marks it read
        return default
    if isinstance(r.table[name], list):
        lo, hi = r.vector(name, 2, what=f"2 numbers [min, max] ({what})")
        if lo > hi:
            raise r.error(name, f"expected [min, max] with min <= max, got [{lo:g}, {hi:g}]")
    else:
        lo = hi = r.number(name, what=f"a number or [min, max] ({what})")
    for v in (lo, hi):
        if not minimum <= v <= maximum:
            raise r.error(name, f"expected values within [{minimum:g}, {maximum:g}], got {v:g}")
    return lo, hi


def _initial(r: TableReader) -> InitialErrors:
    return InitialErrors(position=r.number("position", 0.0, minimum=0.0),
                         altitude=r.number("altitude", 0.0, minimum=0.0),
                         speed=r.number("speed", 0.0, minimum=0.0),
                         course=math.radians(r.number("course", 0.0, minimum=0.0, maximum=180.0)))


def _wind(r: TableReader) -> WindDispersion:
    sd = r.string("speed_distribution", "uniform", choices=DISTRIBUTIONS)
    speed = r.vector("speed", 2, (0.0, 0.0), what="2 numbers (m/s): [min, max] (uniform) or "
                                                   "[mean, std] (normal)")
    if sd == "uniform" and not 0.0 <= speed[0] <= speed[1]:
        raise r.error("speed", f"expected [min, max] with 0 <= min <= max, got {list(speed)}")
    if sd == "normal" and (speed[0] < 0.0 or speed[1] < 0.0):
        raise r.error("speed", f"expected [mean, std] >= 0, got {list(speed)}")
    dd = r.string("direction_distribution", "uniform", choices=DISTRIBUTIONS)
    direction = r.vector("direction", 2, (0.0, 360.0), what="2 numbers (deg): [min, max] (uniform) "
                                                             "or [mean, std] (normal)")
    if dd == "uniform" and direction[0] > direction[1]:
        raise r.error("direction", f"expected [min, max] with min <= max, got {list(direction)}")
    if dd == "normal" and direction[1] < 0.0:
        raise r.error("direction", f"expected [mean, std] with std >= 0, got {list(direction)}")
    known = 0.0
    if r.has("known") and isinstance(r.table["known"], str):
        known = 1.0 if r.string("known", choices=KNOWN) == "known" else 0.0
    else:
        known = r.number("known", 0.0, minimum=0.0, maximum=1.0,
                         what='"known", "unknown" or a fraction 0..1')
    return WindDispersion(speed=(speed[0], speed[1]), speed_distribution=sd,
                          direction=(math.radians(direction[0]), math.radians(direction[1])),
                          direction_distribution=dd, known_fraction=known)


def _flight(r: TableReader) -> tuple[float, float]:
    return _pair_or_number(r, "turbulence", (0.0, 0.0), 0.0, 7.0, "MIL-spec severity 0..7")


def _sensors(r: TableReader) -> SensorNoise:
    return SensorNoise(position=r.number("position", 0.0, minimum=0.0),
                       airspeed=r.number("airspeed", 0.0, minimum=0.0),
                       time_constant=r.number("time_constant", 2.0, positive=True))


def _airframe(r: TableReader) -> AirframeVariation:
    return AirframeVariation(mass=r.number("mass", 0.0, minimum=0.0, maximum=30.0),
                             power=r.number("power", 0.0, minimum=0.0, maximum=30.0),
                             drag=r.number("drag", 0.0, minimum=0.0, maximum=30.0))


def _link(r: TableReader) -> float:
    return r.number("loss", 0.0, minimum=0.0, maximum=0.5)


def _uav_loss(r: TableReader) -> UavLoss:
    after = r.interval("after", (10.0, 60.0)) if r.has("after") else (10.0, 60.0)
    if after[0] < 0.0:
        raise r.error("after", f"expected times >= 0 s, got {list(after)}")
    return UavLoss(probability=r.number("probability", 0.0, minimum=0.0, maximum=1.0), after=after)


def load_dispersions(table: Any, source: str | Path | None = None, path: str = SECTION) -> Dispersions:
    """Validate a `[campaign]` table (see the module docstring); InputError naming a bad key."""
    r = TableReader(table, source, path)
    d = Dispersions(seed=r.integer("seed", 0, minimum=0),
                    mode=r.string("mode", "replan", choices=MODES),
                    initial=r.section("initial", _initial, InitialErrors()),
                    wind=r.section("wind", _wind, WindDispersion()),
                    turbulence=r.section("flight", _flight, (0.0, 0.0)),
                    sensors=r.section("sensors", _sensors, SensorNoise()),
                    airframe=r.section("airframe", _airframe, AirframeVariation()),
                    link_loss=r.section("link", _link, 0.0),
                    uav_loss=r.section("uav_loss", _uav_loss, UavLoss()),
                    source=str(source) if source is not None else None)
    r.finish()
    if d.mode == "nominal" and d.wind.known_fraction > 0.0:
        raise r.error("wind.known", "a nominal campaign flies one plan made before any wind is "
                                    "drawn: expected \"unknown\" (or mode = \"replan\")")
    return d


def load_dispersions_file(path: str | Path) -> Dispersions:
    """A separate dispersions TOML: either a `[campaign]` table or the campaign keys at the top."""
    import tomllib

    from rendezvous.infra.errors import InputError, read_text

    p = Path(path)
    try:
        data = tomllib.loads(read_text(p))
    except tomllib.TOMLDecodeError as exc:
        raise InputError(p, None, f"not valid TOML: {exc}") from None
    if set(data) == {SECTION}:
        return load_dispersions(data[SECTION], p)
    return load_dispersions(data, p, path="")


def scenario_dispersions(path: str | Path) -> Dispersions | None:
    """The `[campaign]` table of a scenario file, validated (None when it has none)."""
    import tomllib

    from rendezvous.infra.errors import read_text

    try:
        data = tomllib.loads(read_text(path))
    except tomllib.TOMLDecodeError:
        return None  # the scenario loader reports it
    if SECTION not in data:
        return None
    return load_dispersions(data[SECTION], path)


# ------------------------------------------------------------------------------------------------
# drawing


@dataclass(frozen=True)
class UavDraw:
    uav: int
    dx: float  # m
    dy: float
    dh: float
    dspeed: float  # m/s
    dcourse: float  # rad
    mass: float  # relative change (0.05 = +5 %)
    power: float
    drag: float
    noise_seed: int  # its sensor errors


@dataclass(frozen=True)
class Draw:
    """Everything random about run i: drawn from (seed, i) alone."""

    run: int
    seed: int
    wind_speed: float  # m/s
    wind_from: float  # rad, where the wind blows from
    wind_known: bool
    turbulence: float
    lost_uav: int | None  # UAV id lost during the flight, or None
    lost_at: float | None  # s after the start
    sim_seed: int  # [sim] seed of the flight: JSBSim's turbulence of every aircraft
    link_seed: int  # the upload relays' losses
    uavs: tuple[UavDraw, ...]

    @property
    def wind(self) -> tuple[float, float]:
        """(north, east) m/s: the air moves opposite to where it comes from."""
        return (-self.wind_speed * math.cos(self.wind_from), -self.wind_speed * math.sin(self.wind_from))

    def row(self) -> dict[str, Any]:
        """The drawn values as flat table columns (degrees)."""
        out: dict[str, Any] = {
            "wind_speed_mps": self.wind_speed, "wind_from_deg": math.degrees(self.wind_from) % 360.0,
            "wind_north_mps": self.wind[0], "wind_east_mps": self.wind[1],
            "wind_known": self.wind_known, "turbulence": self.turbulence,
            "lost_uav": self.lost_uav if self.lost_uav is not None else "",
            "lost_at_s": self.lost_at if self.lost_at is not None else ""}
        pos = [math.hypot(u.dx, u.dy) for u in self.uavs]
        out["initial_position_error_max_m"] = max(pos)
        out["initial_course_error_max_deg"] = max(abs(math.degrees(u.dcourse)) for u in self.uavs)
        for u in self.uavs:
            k = f"uav{u.uav}"
            out.update({f"{k}_dx_m": u.dx, f"{k}_dy_m": u.dy, f"{k}_dh_m": u.dh,
                        f"{k}_dspeed_mps": u.dspeed, f"{k}_dcourse_deg": math.degrees(u.dcourse),
                        f"{k}_mass_pct": 100 * u.mass, f"{k}_power_pct": 100 * u.power,
                        f"{k}_drag_pct": 100 * u.drag})
        return out


def _sample(rng: np.random.Generator, spec: tuple[float, float], distribution: str) -> float:
    if distribution == "normal":
        return float(rng.normal(spec[0], spec[1])) if spec[1] > 0 else float(spec[0])
    return float(rng.uniform(spec[0], spec[1])) if spec[1] > spec[0] else float(spec[0])


def draw(d: Dispersions, scenario: Scenario, seed: int, i: int) -> Draw:
    """The values of run i of a campaign with this seed (independent of every other run).

    Every quantity has its own fixed place in the stream of (seed, i), so adding a dispersion
    to a campaign does not change the values the others draw."""
    rng = np.random.default_rng([int(seed), int(i)])
    z = rng.standard_normal((scenario.n, 5))  # dx, dy, dh, dspeed, dcourse
    a = rng.standard_normal((scenario.n, 3))  # mass, power, drag
    u01 = rng.random(6)
    seeds = rng.integers(0, 2**31 - 1, size=scenario.n + 2)
    w = d.wind
    wrng = np.random.default_rng([int(seed), int(i), 1])
    speed = max(0.0, _sample(wrng, w.speed, w.speed_distribution))
    direction = _sample(wrng, w.direction, w.direction_distribution)
    lo, hi = d.turbulence
    turbulence = lo + (hi - lo) * float(u01[0])
    lost_uav = lost_at = None
    if d.uav_loss.probability > 0.0 and float(u01[1]) < d.uav_loss.probability:
        lost_uav = scenario.uavs[min(int(u01[2] * scenario.n), scenario.n - 1)].id
        lost_at = d.uav_loss.after[0] + (d.uav_loss.after[1] - d.uav_loss.after[0]) * float(u01[3])
    e, af = d.initial, d.airframe
    uavs = tuple(UavDraw(uav=u.id, dx=e.position * float(z[k, 0]), dy=e.position * float(z[k, 1]),
                         dh=e.altitude * float(z[k, 2]), dspeed=e.speed * float(z[k, 3]),
                         dcourse=e.course * float(z[k, 4]),
                         mass=af.mass / 100 * float(a[k, 0]), power=af.power / 100 * float(a[k, 1]),
                         drag=af.drag / 100 * float(a[k, 2]),
                         noise_seed=int(seeds[k]))
                 for k, u in enumerate(scenario.uavs))
    return Draw(run=int(i), seed=int(seed), wind_speed=speed, wind_from=direction,
                wind_known=bool(float(u01[4]) < w.known_fraction), turbulence=turbulence,
                lost_uav=lost_uav, lost_at=lost_at, sim_seed=int(seeds[scenario.n]),
                link_seed=int(seeds[scenario.n + 1]), uavs=uavs)


def _clip(v: float, bounds: tuple[float, float]) -> float:
    return float(min(max(v, bounds[0]), bounds[1]))


def dispersed_uavs(scenario: Scenario, dr: Draw) -> tuple[UAV, ...]:
    """The UAVs at their dispersed initial states (altitude, speed and climb kept within the
    scenario's limits, positions out of the obstacles)."""
    lim = scenario.limits
    out = []
    for u, e in zip(scenario.uavs, dr.uavs, strict=True):
        x, y = u.position[0] + e.dx, u.position[1] + e.dy
        for o in scenario.obstacles:  # pushed out radially should the error put it inside one
            d = math.hypot(x - o.center[0], y - o.center[1])
            if d < o.radius + 1.0:
                s = (o.radius + 1.0) / max(d, 1e-6)
                x, y = o.center[0] + (x - o.center[0]) * s, o.center[1] + (y - o.center[1]) * s
        h = _clip(u.position[2] + e.dh, lim.altitude)
        out.append(replace(u, position=(x, y, h), speed=_clip(u.speed + e.dspeed, lim.speed),
                           course=u.course + e.dcourse))
    return tuple(out)


def dispersed_scenarios(scenario: Scenario, dr: Draw, mode: str) -> tuple[Scenario, Scenario]:
    """(the scenario the plan is made for, the scenario flown) of a run.

    Flown: the dispersed initial states, the drawn wind and turbulence, the turbulence seeds of
    the draw. Planned: in replan mode the dispersed states, with the drawn wind when the run
    knows it (else the scenario's [wind]); in nominal mode the scenario as it is."""
    uavs = dispersed_uavs(scenario, dr)
    sim = replace(scenario.sim, wind=dr.wind, turbulence=dr.turbulence, seed=dr.sim_seed)
    flown = scenario.with_changes(uavs=uavs, sim=sim)
    if mode == "nominal":
        return scenario, flown
    planned_wind = dr.wind if dr.wind_known else scenario.wind
    planned = scenario.with_changes(uavs=uavs, wind=planned_wind,
                                    sim=replace(scenario.sim, wind=dr.wind))
    return planned, flown


def check_engine(d: Dispersions, mavlink: bool) -> None:
    """InputError naming the key of a dispersion the chosen flight path cannot fly: the MAVLink
    loop (`--mavlink`) flies the fleet of `rendezvous fly` (no sensor noise, airframe variation or
    lost UAV, plans made per run); the link loss exists only on the MAVLink path."""
    from rendezvous.infra.errors import InputError

    def err(key: str, message: str) -> InputError:
        return InputError(d.source, f"{SECTION}.{key}", message)

    if mavlink:
        if d.mode != "replan":
            raise err("mode", 'the MAVLink loop flies the plan of each run: expected "replan" with --mavlink')
        for key, value in (("sensors.position", d.sensors.position), ("sensors.airspeed", d.sensors.airspeed),
                           ("airframe.mass", d.airframe.mass), ("airframe.power", d.airframe.power),
                           ("airframe.drag", d.airframe.drag),
                           ("uav_loss.probability", d.uav_loss.probability)):
            if value:
                raise err(key, "flown by the in-process fleet only: expected 0 with --mavlink")
    elif d.link_loss:
        raise err("link.loss", "there is no upload link without --mavlink: expected 0, or use --mavlink")
