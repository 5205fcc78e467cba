"""The airframe envelope measured on its JSBSim flight model: what `rendezvous envelope` reports.

`measure_envelope(airframe, altitude, speeds, lateral, planning_speed)` flies the model (any
shipped JSBSim aircraft by name, or ours under configs/aircraft/) in calm air and measures the
limits the planner needs:
- the level trim band: the airspeeds where JSBSim trims it in level flight at `altitude`;
- the bank limit at each grid speed: the steepest steady level turn JSBSim can trim (the limiting
  control is named), and the lateral acceleration g tan(bank) there;
- the energy-rate table: the sustained specific excess power g sin(gamma) + dV/dt at full throttle
  (max) and idle (min), over the speed grid and the lateral accelerations (0: wings level; a > 0:
  a coordinated turn at bank atan(a/g)), flown with `rendezvous.sim.envelope_flight.fly_energy_run` and
  measured after the transient, with the window centred on `altitude`. Where the hold cannot keep
  the speed at full or idle throttle (the elevator at its stop at idle in a slow turn, say), the
  throttle nearest to full or idle that still holds it is found and its rate is the bound. Each
  cell is checked against the steepest climb or descent JSBSim can trim in the same state;
- climb and sink at the planning speed: the steady full-throttle climb and the idle descent.
A grid speed where some cell cannot be flown is dropped (and said why), so the table and the
suggested speed band cover only what was measured. `Envelope.suggestion` turns it all into
[limits] values (see `suggest_limits`). Units SI and radians inside.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from rendezvous.sim.aircraft import G_ACCEL, Aircraft, SimError, resolve_airframe
from rendezvous.sim.envelope_flight import (
    EnergyRun,
    HoldGains,
    TrimPoint,
    fly_energy_run,
    quiet_jsbsim,
    trim_point,
)

from rendezvous.infra.errors import InputError
from rendezvous.infra.progress import Progress

DEFAULT_ALTITUDE = 500.0  # m above sea level
DEFAULT_LATERAL = (0.0, 5.0)  # m/s^2: wings level and a coordinated 27 deg turn
SCAN_RANGE = (5.0, 400.0)  # m/s searched for the level trim band
SCAN_FACTOR = 1.08  # geometric step of the band scan, then bisection of its edges
SPEED_RESOLUTION = 0.1  # m/s, band edges
BANK_RESOLUTION = math.radians(0.25)
GAMMA_RESOLUTION = math.radians(0.05)
GRID_MARGINS = (1.1, 0.9)  # default grid within [1.1 x lowest, 0.9 x highest trim speed]
CENTRE_TOLERANCE = 10.0  # m: a run whose window is further from the altitude is flown again
HOLD_SATURATION = 0.2  # share of the window with the elevator at a stop that fails a run


@dataclass(frozen=True)
class TrimBand:
    low: float  # m/s, lowest and highest airspeed of the level trim band (to SPEED_RESOLUTION)
    high: float
    points: tuple[TrimPoint, ...]  # level trims found by the scan, increasing speed
    failed: tuple[float, ...]  # scanned speeds where the trim failed


@dataclass(frozen=True)
class BankLimit:
    speed: float
    bank: float  # rad, the steepest steady level turn that trims
    lateral: float  # g tan(bank), m/s^2
    limited_by: str  # "elevator", "throttle" or "trim" (neither control at its stop)
    trim: TrimPoint  # at that bank


@dataclass(frozen=True)
class Cell:
    """One entry of the energy-rate table: the bound and how it was measured."""

    speed: float
    lateral: float
    which: str  # "max" (full throttle) or "min" (idle)
    run: EnergyRun | None  # the run that gives the bound (None: not flyable)
    attempts: tuple[EnergyRun, ...]  # every run flown for this cell, in order
    trim_gamma: float  # rad: steepest climb ("max") / descent ("min") JSBSim trims here (nan: none)
    note: str = ""

    @property
    def value(self) -> float:
        return self.run.energy_rate if self.run is not None else math.nan

    @property
    def trim_rate(self) -> float:
        """g sin(trim_gamma): the steady-state rate of the trim cross-check."""
        return G_ACCEL * math.sin(self.trim_gamma) if math.isfinite(self.trim_gamma) else math.nan


@dataclass(frozen=True)
class ClimbSink:
    speed: float  # the planning speed
    climb_gamma: float  # rad, steady full-throttle climb, wings level
    climb_rate: float  # m/s
    sink_gamma: float  # rad (negative), idle descent
    sink_rate: float  # m/s (positive)
    trim_climb_gamma: float  # rad: steepest level-wings climb that trims (cross-check)
    trim_sink_gamma: float  # rad: steepest descent that trims
    best_climb_rate: float  # m/s, the best over the grid speeds, and where
    best_climb_speed: float
    least_sink_rate: float
    least_sink_speed: float


@dataclass(frozen=True)
class Suggestion:
    """[limits] values for a scenario (human units: degrees for angles)."""

    speed: tuple[float, float]
    flight_path_angle_deg: tuple[float, float]
    accel_min: tuple[float, float, float]
    accel_max: tuple[float, float, float]
    safe_lateral: float  # m/s^2, the largest lateral grid value: the planner's |u2| limit
    safe_bank_deg: float
    rules: dict[str, str] = field(default_factory=dict)  # how each value was chosen


@dataclass
class Envelope:
    airframe: str
    altitude: float
    dt: float
    band: TrimBand
    speeds: tuple[float, ...]  # grid kept in the table
    lateral: tuple[float, ...]
    e_min: np.ndarray  # (len(lateral), len(speeds)) sustained rates, m/s^2
    e_max: np.ndarray
    cells: list[Cell]
    dropped: list[tuple[float, str]]  # grid speeds left out and why
    bank_limits: list[BankLimit]
    planning_speed: float
    climb: ClimbSink
    suggestion: Suggestion
    requested_speeds: tuple[float, ...]
    settle: float
    window: float
    gains: HoldGains
    trim_check: bool = True
    wall_seconds: float = 0.0
    simulated_seconds: float = 0.0
    trims: int = 0

    def cell(self, speed: float, lateral: float, which: str) -> Cell:
        for c in self.cells:
            if c.which == which and abs(c.speed - speed) < 1e-9 and abs(c.lateral - lateral) < 1e-9:
                return c
        raise KeyError((speed, lateral, which))

    def bank_limit(self, speed: float) -> BankLimit:
        return min(self.bank_limits, key=lambda b: abs(b.speed - speed))


class _Sim:
    """The airframe's FDM, counting trims and simulated seconds (for the report and the benchmark).

    A failed trim or a diverged flight can leave JSBSim's engine state broken (NaN) in a way that
    `run_ic` does not repair, so the model is loaded afresh after one (about 3 ms).
    """

    def __init__(self, airframe: str, rate: float) -> None:
        self.airframe = airframe
        self.dt = 1.0 / rate
        self.fdm = Aircraft(airframe, self.dt).fdm
        self.trims = 0
        self.reloads = 0
        self.seconds = 0.0

    def _reload(self) -> None:
        with quiet_jsbsim():
            old, self.fdm = self.fdm, Aircraft(self.airframe, self.dt).fdm
            del old
        self.reloads += 1

    def trim(self, altitude: float, speed: float, bank: float = 0.0, gamma: float = 0.0) -> TrimPoint | None:
        self.trims += 1
        p = trim_point(self.fdm, altitude, speed, bank, gamma)
        if p is None:
            self._reload()
        return p

    def fly(self, altitude: float, speed: float, lateral: float, throttle: float, settle: float,
            window: float, gains: HoldGains) -> EnergyRun | None:
        self.trims += 1
        run = fly_energy_run(self.fdm, altitude, speed, lateral, throttle, settle, window, gains=gains)
        if run is None or not math.isfinite(run.energy_rate):
            self._reload()
        if run is not None:
            self.seconds += settle + window
        return run


# -- the level trim band ------------------------------------------------------------------------

def trim_band(sim: _Sim, altitude: float, airframe: str) -> TrimBand:
    lo_scan, hi_scan = SCAN_RANGE
    speeds: list[float] = []
    v = lo_scan
    while v <= hi_scan:
        speeds.append(round(v, 2))
        v *= SCAN_FACTOR
    runs: list[list[TrimPoint]] = []
    failed: list[float] = []
    current: list[TrimPoint] = []
    misses = 0
    for v in speeds:
        p = sim.trim(altitude, v)
        if p is not None:
            current.append(p)
            misses = 0
            continue
        failed.append(v)
        if current:
            runs.append(current)
            current = []
        misses += 1
        if runs and misses >= 3:
            break
    if current:
        runs.append(current)
    if not runs:
        raise SimError(None, "AIRFRAME", f"{airframe} cannot be trimmed in level flight at "
                                         f"{altitude:g} m anywhere in {lo_scan:g}..{hi_scan:g} m/s")
    best = max(runs, key=lambda r: (r[-1].speed - r[0].speed, len(r)))
    low = _edge(sim, altitude, best[0].speed, best[0].speed / SCAN_FACTOR)
    high = _edge(sim, altitude, best[-1].speed, best[-1].speed * SCAN_FACTOR)
    return TrimBand(low=low, high=high, points=tuple(best), failed=tuple(failed))


def _edge(sim: _Sim, altitude: float, inside: float, outside: float) -> float:
    """Bisect between a speed that trims and one that does not; the last speed that trims."""
    while abs(outside - inside) > SPEED_RESOLUTION:
        mid = 0.5 * (inside + outside)
        if sim.trim(altitude, mid) is not None:
            inside = mid
        else:
            outside = mid
    return round(inside, 1)


def default_speeds(band: TrimBand) -> tuple[float, ...]:
    """Round speeds inside [1.1 x lowest, 0.9 x highest] of the band, 4 to 7 of them if possible."""
    lo, hi = GRID_MARGINS[0] * band.low, GRID_MARGINS[1] * band.high
    for step in (1.0, 2.0, 5.0, 10.0, 20.0, 25.0, 50.0, 100.0):
        grid = [step * k for k in range(math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9) + 1)]
        if len(grid) <= 7:
            break
    if len(grid) >= 2:
        return tuple(float(v) for v in grid)
    return (round(lo * 2) / 2, round(hi * 2) / 2) if hi - lo >= 1.0 else (round(0.5 * (lo + hi), 1),)


# -- bank limit --------------------------------------------------------------------------------

def bank_limit(sim: _Sim, altitude: float, speed: float, guess: float = math.radians(45.0)
               ) -> BankLimit | None:
    """The steepest steady level turn that trims at `speed` (None: not even wings level),
    searched from `guess` (rad; the limit found at a neighbouring speed, say)."""
    level = sim.trim(altitude, speed)
    if level is None:
        return None
    found: dict[float, TrimPoint] = {0.0: level}

    def ok(bank: float) -> bool:
        p = sim.trim(altitude, speed, bank)
        if p is not None:
            found[bank] = p
        return p is not None

    bank = _edge_search(ok, guess, math.radians(4.0), math.radians(85.0), BANK_RESOLUTION)
    good = found.get(bank) or sim.trim(altitude, speed, bank) or level
    limited = ("elevator" if abs(good.elevator) >= 0.9 else "throttle" if good.throttle >= 0.95 else "trim")
    return BankLimit(speed=speed, bank=bank, lateral=G_ACCEL * math.tan(bank), limited_by=limited, trim=good)


# -- energy-rate cells -------------------------------------------------------------------------

def _centred(sim: _Sim, altitude: float, speed: float, lateral: float, throttle: float,
             settle: float, window: float, gains: HoldGains) -> EnergyRun | None:
    """A run whose measuring window is centred on `altitude` (flown again from higher or lower)."""
    run = sim.fly(altitude, speed, lateral, throttle, settle, window, gains)
    if run is None or not math.isfinite(run.mean_altitude):
        return run
    shift = run.mean_altitude - altitude
    if abs(shift) > CENTRE_TOLERANCE:
        again = sim.fly(altitude - shift, speed, lateral, throttle, settle, window, gains)
        if again is not None:
            run = again
    return run


def _holds(run: EnergyRun | None) -> bool:
    return (run is not None and run.ok and math.isfinite(run.energy_rate)
            and run.elevator_saturated <= HOLD_SATURATION)


def energy_cell(sim: _Sim, altitude: float, speed: float, lateral: float, which: str,
                settle: float, window: float, gains: HoldGains, trim_check: bool = True) -> Cell:
    full = which == "max"
    run = _centred(sim, altitude, speed, lateral, 1.0 if full else 0.0, settle, window, gains)
    if run is None:
        bank_deg = math.degrees(math.atan2(lateral, G_ACCEL))
        return Cell(speed, lateral, which, None, (), math.nan,
                    f"cannot be trimmed at {speed:g} m/s in a {bank_deg:.1f} deg level turn")
    attempts = [run]
    note = ""
    if not _holds(run):
        # the hold cannot keep this state at the stop: the throttle nearest to it that can
        stop = "full throttle" if full else "idle"
        lo, hi = (run.trim_throttle, 1.0) if full else (0.0, run.trim_throttle)
        best: EnergyRun | None = None
        for _ in range(6):
            mid = 0.5 * (lo + hi)
            r = _centred(sim, altitude, speed, lateral, mid, settle, window, gains)
            if r is None:
                break
            attempts.append(r)
            if _holds(r):
                best = r
                lo, hi = (mid, hi) if full else (lo, mid)
            else:
                lo, hi = (lo, mid) if full else (mid, hi)
        why = run.note or f"elevator at its stop {100 * run.elevator_saturated:.0f} % of the time"
        if best is None:
            return Cell(speed, lateral, which, None, tuple(attempts), math.nan,
                        f"{stop}: {why}, and no throttle setting holds it")
        note = (f"{stop} cannot hold it ({why}); throttle {best.throttle:.2f} is the "
                f"{'highest' if full else 'lowest'} that holds it")
        run = best
    bank = math.atan2(lateral, G_ACCEL)
    gamma = math.nan
    if trim_check:
        gamma = _trim_gamma(sim, altitude, speed, bank, 1.0 if full else -1.0,
                            math.asin(max(-0.9, min(0.9, run.energy_rate / G_ACCEL))))
    return Cell(speed, lateral, which, run, tuple(attempts), gamma, note)


def _trim_gamma(sim: _Sim, altitude: float, speed: float, bank: float, sign: float,
                guess: float) -> float:
    """The steepest climb (sign +1) or descent (-1) JSBSim trims at (speed, bank), searched from
    `guess` (level flight at that speed and bank is known to trim)."""
    edge = _edge_search(lambda g: sim.trim(altitude, speed, bank, sign * g) is not None, abs(guess),
                        math.radians(0.5), math.radians(45.0), GAMMA_RESOLUTION)
    return sign * edge


def _edge_search(ok: Callable[[float], bool], guess: float, step: float, top: float,
                 resolution: float) -> float:
    """The largest x in [0, top] with ok(x), for ok true from 0 up to an edge: probe around
    `guess` in `step`s to bracket the edge, then bisect to `resolution`. ok(0) is assumed."""
    x = min(max(guess - 0.5 * step, 0.0), top)
    good, bad = 0.0, math.inf
    if x > 0.0 and not ok(x):
        bad = x
        x -= step
        while x > 0.0 and not ok(x):
            bad = x
            x -= step
        good = max(x, 0.0)
    else:
        good = x
        while good + step <= top:
            if ok(good + step):
                good += step
            else:
                bad = good + step
                break
        if not math.isfinite(bad):
            if good >= top or ok(top):
                return top
            bad = top
    while bad - good > resolution:
        mid = 0.5 * (good + bad)
        if ok(mid):
            good = mid
        else:
            bad = mid
    return good


# -- the whole envelope ------------------------------------------------------------------------

def _check_inputs(altitude: float, speeds: tuple[float, ...] | None, lateral: tuple[float, ...],
                  planning_speed: float | None, settle: float, window: float) -> None:
    if not (math.isfinite(altitude) and 0.0 <= altitude <= 20000.0):
        raise InputError(None, "--altitude", f"expected metres above sea level in 0..20000, got {altitude:g}")
    if speeds is not None:
        if not speeds:
            raise InputError(None, "--speeds", "expected at least one airspeed (m/s)")
        bad = [v for v in speeds if not (math.isfinite(v) and v > 0.0)]
        if bad:
            raise InputError(None, "--speeds", f"expected airspeeds > 0 m/s, got {bad[0]:g}")
    if not lateral:
        raise InputError(None, "--lateral", "expected at least one lateral acceleration (m/s^2)")
    bad = [a for a in lateral if not (math.isfinite(a) and 0.0 <= a < 100.0)]
    if bad:
        raise InputError(None, "--lateral", f"expected |lateral acceleration| values in 0..100 m/s^2, "
                                            f"got {bad[0]:g}")
    if max(lateral) <= 0.0:
        raise InputError(None, "--lateral", "expected at least one value > 0 (the largest one is the "
                                            "planner's |u2| limit)")
    if planning_speed is not None and not (math.isfinite(planning_speed) and planning_speed > 0.0):
        raise InputError(None, "--planning-speed", f"expected an airspeed > 0 m/s, got {planning_speed:g}")
    if not (settle >= 2.0 and window >= 2.0):
        raise InputError(None, "--settle/--window", "expected at least 2 s each")


def measure_envelope(airframe: str, altitude: float = DEFAULT_ALTITUDE,
                     speeds: tuple[float, ...] | None = None,
                     lateral: tuple[float, ...] = DEFAULT_LATERAL,
                     planning_speed: float | None = None, rate: float = 50.0,
                     settle: float = 20.0, window: float = 20.0, gains: HoldGains | None = None,
                     trim_check: bool = True, progress: Progress | None = None) -> Envelope:
    """Fly `airframe` at `altitude` (m above sea level) and measure its envelope (see the module).

    speeds: the table's airspeed grid (m/s; default: round speeds inside the trim band);
    lateral: its |lateral acceleration| grid (m/s^2); planning_speed: where climb and sink are
    measured (default: the grid speed nearest the middle of the grid); trim_check: also find, per
    cell, the steepest climb or descent JSBSim trims in the same state (a steady-state check of the
    flown rate; most of the time of airframes whose failed trims are slow).
    """
    t_start = time.perf_counter()
    _check_inputs(altitude, speeds, lateral, planning_speed, settle, window)
    resolve_airframe(airframe, None, key="AIRFRAME")
    gains = gains or HoldGains()
    lateral = tuple(sorted({float(a) for a in lateral}))
    prog = progress or Progress("envelope", quiet=True)
    sim = _Sim(airframe, rate)

    prog.update(f"{airframe}: level trim band at {altitude:g} m", force=True)
    band = trim_band(sim, altitude, airframe)
    requested = tuple(sorted({float(v) for v in speeds})) if speeds is not None else default_speeds(band)
    dropped: list[tuple[float, str]] = []
    grid: list[float] = []
    for v in requested:
        if band.low <= v <= band.high:
            grid.append(v)
        else:
            dropped.append((v, f"outside the level trim band {band.low:g}..{band.high:g} m/s"))
    if not grid:
        raise InputError(None, "--speeds", f"no speed of {list(requested)} is inside {airframe}'s level "
                                           f"trim band at {altitude:g} m ({band.low:g}..{band.high:g} m/s)")
    if planning_speed is None:
        mid = 0.5 * (grid[0] + grid[-1])
        planning_speed = min(grid, key=lambda v: (abs(v - mid), -v))
    elif not band.low <= planning_speed <= band.high:
        raise InputError(None, "--planning-speed",
                         f"expected an airspeed inside {airframe}'s level trim band at {altitude:g} m "
                         f"({band.low:g}..{band.high:g} m/s), got {planning_speed:g}")

    limits: list[BankLimit] = []
    for v in sorted(set(grid) | {planning_speed}):
        prog.update(f"bank limit at {v:g} m/s", force=True)
        b = bank_limit(sim, altitude, v, limits[-1].bank if limits else math.radians(45.0))
        if b is not None:
            limits.append(b)

    cells: list[Cell] = []
    total = 2 * len(grid) * len(lateral)
    for v in grid:
        for a in lateral:
            for which in ("max", "min"):
                prog.update(f"flight {len(cells) + 1}/{total}: {v:g} m/s, lateral {a:g} m/s^2, "
                            f"{'full throttle' if which == 'max' else 'idle'}", force=True)
                cells.append(energy_cell(sim, altitude, v, a, which, settle, window, gains, trim_check))
    kept: list[float] = []
    for v in grid:
        bad = [c for c in cells if c.speed == v and c.run is None]
        if bad:
            dropped.append((v, "; ".join(f"{c.which} at lateral {c.lateral:g}: {c.note}" for c in bad)))
        else:
            kept.append(v)
    if not kept:
        raise SimError(None, "AIRFRAME", f"{airframe}: no grid speed could be flown at every lateral "
                                         f"acceleration {list(lateral)} m/s^2 (" + dropped[-1][1] + ")")
    e_min = np.array([[next(c.value for c in cells if c.speed == v and c.lateral == a and c.which == "min")
                       for v in kept] for a in lateral])
    e_max = np.array([[next(c.value for c in cells if c.speed == v and c.lateral == a and c.which == "max")
                       for v in kept] for a in lateral])

    prog.update(f"climb and sink at {planning_speed:g} m/s", force=True)
    climb = _climb_sink(sim, altitude, planning_speed, cells, settle, window, gains, trim_check)
    env = Envelope(airframe=airframe, altitude=altitude, dt=1.0 / rate, band=band, speeds=tuple(kept),
                   lateral=lateral, e_min=e_min, e_max=e_max, cells=cells, dropped=sorted(dropped),
                   bank_limits=limits, planning_speed=planning_speed, climb=climb,
                   suggestion=None,  # type: ignore[arg-type]  # filled below
                   requested_speeds=requested, settle=settle, window=window, gains=gains,
                   trim_check=trim_check)
    env.suggestion = suggest_limits(env)
    env.wall_seconds = time.perf_counter() - t_start
    env.simulated_seconds = sim.seconds
    env.trims = sim.trims
    prog.done(f"{len(cells)} cells, {sim.trims} trims, {sim.seconds:.0f} s simulated in "
              f"{env.wall_seconds:.1f} s")
    return env


def _climb_sink(sim: _Sim, altitude: float, speed: float, cells: list[Cell], settle: float,
                window: float, gains: HoldGains, trim_check: bool) -> ClimbSink:
    def level(which: str) -> Cell:
        for c in cells:
            if c.speed == speed and c.lateral == 0.0 and c.which == which:
                return c
        return energy_cell(sim, altitude, speed, 0.0, which, settle, window, gains, trim_check)

    up, down = level("max"), level("min")
    e_up, e_down = up.value, down.value
    g_up = math.asin(max(-1.0, min(1.0, e_up / G_ACCEL))) if math.isfinite(e_up) else math.nan
    g_down = math.asin(max(-1.0, min(1.0, e_down / G_ACCEL))) if math.isfinite(e_down) else math.nan
    rates = [(c.speed * c.value / G_ACCEL, c.speed) for c in cells
             if c.lateral == 0.0 and c.which == "max" and c.run is not None]
    sinks = [(-c.speed * c.value / G_ACCEL, c.speed) for c in cells
             if c.lateral == 0.0 and c.which == "min" and c.run is not None]
    best = max(rates) if rates else (math.nan, math.nan)
    least = min(sinks) if sinks else (math.nan, math.nan)
    return ClimbSink(speed=speed, climb_gamma=g_up, climb_rate=speed * math.sin(g_up),
                     sink_gamma=g_down, sink_rate=-speed * math.sin(g_down),
                     trim_climb_gamma=up.trim_gamma, trim_sink_gamma=down.trim_gamma,
                     best_climb_rate=best[0], best_climb_speed=best[1],
                     least_sink_rate=least[0], least_sink_speed=least[1])


def _toward_zero(x: float, step: float) -> float:
    return round(math.copysign(math.floor(abs(x) / step + 1e-9) * step, x), 6) + 0.0


def suggest_limits(env: Envelope) -> Suggestion:
    """[limits] values from the measurements, each rule stated in `rules`:
    speed: the grid speeds kept in the table (the table is valid there); flight_path_angle: the idle
    descent and the full-throttle climb at the planning speed (what it holds at constant speed; the
    energy-rate table allows trading speed for more); u1: the tangential acceleration it can hold in
    level flight at every grid speed (the least of the level full-throttle rates, the least
    negative of the idle rates); u2: the largest lateral grid value; u3: the same normal-load
    margin as the turn at that lateral acceleration, g (sqrt(1 + (a/g)^2) - 1)."""
    level = env.lateral.index(0.0) if 0.0 in env.lateral else 0
    up = float(np.min(env.e_max[level]))
    down = float(np.max(env.e_min[level]))
    a = max(env.lateral)
    u3 = G_ACCEL * (math.sqrt(1.0 + (a / G_ACCEL) ** 2) - 1.0)
    u1_max = max(_toward_zero(up, 0.01), 0.01)
    u1_min = min(_toward_zero(down, 0.01), -0.01)
    climb = math.degrees(env.climb.climb_gamma)
    sink = math.degrees(env.climb.sink_gamma)
    gamma = (min(_toward_zero(sink, 0.1), -0.1), max(_toward_zero(climb, 0.1), 0.1))
    u3r = round(_toward_zero(u3, 0.01), 2)
    rules = {
        "speed": "the grid speeds kept in the energy-rate table",
        "flight_path_angle": f"idle descent and full-throttle climb at the planning speed "
                             f"{env.planning_speed:g} m/s (wings level, speed held)",
        "accel_u1": "what it holds in level flight at every grid speed (least full-throttle rate, "
                    "least negative idle rate)",
        "accel_u2": "the largest lateral grid value (the table does not extend beyond it)",
        "accel_u3": "the normal-load margin of the turn at that lateral acceleration, "
                    "g (sqrt(1 + (a/g)^2) - 1)",
    }
    speed = (env.speeds[0], env.speeds[-1])
    if len(env.speeds) == 1:
        lo, hi = GRID_MARGINS[0] * env.band.low, GRID_MARGINS[1] * env.band.high
        speed = (math.ceil(lo * 2.0) / 2.0, math.floor(hi * 2.0) / 2.0)
        rules["speed"] = ("one grid speed only: the level trim band less 10 % at both ends (the table "
                          "is constant over it)")
    return Suggestion(speed=speed, flight_path_angle_deg=gamma,
                      accel_min=(u1_min, -a, -u3r), accel_max=(u1_max, a, u3r), safe_lateral=a,
                      safe_bank_deg=math.degrees(math.atan2(a, G_ACCEL)), rules=rules)
