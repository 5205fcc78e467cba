"""The SITL fleet: every UAV of a scenario as a MAVLink vehicle, stepped in lockstep on one clock.

`Fleet(scenario, FleetOptions(...))` builds one `SitlVehicle` per UAV (JSBSim airframe from
`[sim]`, started airborne and trimmed at the UAV's initial state, wind and turbulence set after
trim, turbulence seeded from `[sim] seed` and the UAV id) and, unless `mavlink=False`, a
`rendezvous.mav.vehicle.endpoint.VehicleEndpoint` for each: vehicle k (k = 1..N in scenario order) on UDP
host:(base_port + k - 1) with system id = its UAV id, streaming also to every ground station of
`gcs` ((host, port) pairs: what `rendezvous sitl --gcs udp:HOST:PORT` gives, ArduPilot SITL's
`--out`), so one listening ground station sees the whole fleet. With autopilot "ardupilot" the
vehicles keep their own home as mission item 0, as ArduPilot does. `step()` advances every aircraft by one
dt and then services MAVLink with the simulated time, so a client sees consistent time and
telemetry rates are in simulated time. `run()` steps in real time (times `speed`) or as fast as
possible (`speed=None`), until a simulated time, a stop request or a wall-clock limit, or (with
`finish_after` / `finish_reached`) once every listed UAV has reached its item and the clock is
past `finish_after`: what `rendezvous fly` uses to stop a margin after the rendezvous.

Hold start (`hold=True`): the simulated clock stays at t = 0, the aircraft frozen at their
trimmed initial states while MAVLink is serviced on the wall clock (uploads, downloads,
heartbeats), until every vehicle has been started (MISSION_START / AUTO); then all of them start
at exactly t = 0 in the state the plan assumes and the clock runs. The endpoints' clock is the
hold's wall time followed by the simulated time, so it never goes back.
Everything is deterministic for a given scenario, seed and set of missions (with a hold start
the missions and starts arrive before t = 0 moves). `recorder.log()` is the `FlightLog`.
"""

from __future__ import annotations

import math
import select
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from rendezvous.mav.gcs.vehicles import save_vehicles
from rendezvous.mav.vehicle.endpoint import (
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_AUTOPILOT_GENERIC,
    MAV_AUTOPILOT_PX4,
    VehicleEndpoint,
)
from rendezvous.planner.scenario import Scenario
from rendezvous.sim.aircraft import Aircraft, SimError
from rendezvous.sim.autopilot import Autopilot, AutopilotConfig
from rendezvous.sim.flightlog import FlightLog, FlightRecorder
from rendezvous.sim.localframe import LocalFrame
from rendezvous.sim.trimtable import trim_table
from rendezvous.sim.vehicle import SitlVehicle

AUTOPILOT_TYPES = {"ardupilot": MAV_AUTOPILOT_ARDUPILOTMEGA, "px4": MAV_AUTOPILOT_PX4,
                   "generic": MAV_AUTOPILOT_GENERIC}
# Telemetry in simulated time: modest rates keep a fast run fast (the endpoint's defaults are
# for a real-time ground station).
FAST_RATES = {"HEARTBEAT": 1.0, "SYS_STATUS": 0.5, "GLOBAL_POSITION_INT": 2.0, "ATTITUDE": 2.0,
              "VFR_HUD": 1.0, "MISSION_CURRENT": 1.0, "HOME_POSITION": 0.2, "GPS_RAW_INT": 0.2,
              "EXTENDED_SYS_STATE": 0.2, "SYSTEM_TIME": 0.2, "BATTERY_STATUS": 0.2, "WIND": 0.2,
              "NAV_CONTROLLER_OUTPUT": 0.2, "FENCE_STATUS": 0.2}
HOLD_POLL = 0.01  # s of wall time between services while holding


@dataclass(frozen=True)
class FleetOptions:
    base_port: int = 14560
    host: str = "127.0.0.1"
    speed: float | None = 1.0  # real-time factor; None: as fast as possible
    hold: bool = False  # clock held at t = 0 until every vehicle is started
    duration: float | None = None  # simulated s to fly after t = 0 (None: until stopped)
    sample_rate: float = 10.0  # Hz of the flight log samples
    rates: dict[str, float] | None = None  # telemetry rates (simulated Hz); None: by speed
    mavlink: bool = True
    autopilot: str = "ardupilot"  # what the vehicles announce (ArduPlane modes by default)
    wind: tuple[float, float] | None = None  # overrides [sim] wind
    turbulence: float | None = None  # overrides [sim] turbulence
    max_wall: float | None = None  # s of wall time after which run() gives up
    # Finish early: once the simulated time is past `finish_after` and every (uav, seq) of
    # `finish_reached` has been reported reached (MISSION_ITEM_REACHED), run() returns "finished".
    finish_after: float | None = None
    finish_reached: tuple[tuple[int, int], ...] = ()
    gcs: tuple[tuple[str, int], ...] = ()  # ground stations every vehicle streams to (--gcs)
    # Called with (scenario index, Aircraft) after loading, before trim (airframe variations);
    # may return another Aircraft to fly instead.
    prepare: Callable[[int, Aircraft], Aircraft | None] | None = None


def speed_grid(scenario: Scenario) -> tuple[float, ...]:
    lo, hi = scenario.limits.speed
    first, last = math.floor(lo) - 4, math.ceil(hi) + 4
    return tuple(float(v) for v in range(max(first, 1), last + 1, 2))


def autopilot_config(scenario: Scenario) -> AutopilotConfig:
    """The autopilot's limits for a scenario: its speed band; bank and climb of the airframe."""
    lo, hi = scenario.limits.speed
    return AutopilotConfig(speed_min=lo, speed_max=hi)


def build_vehicle(scenario: Scenario, index: int, wind: tuple[float, float] | None = None,
                  turbulence: float | None = None,
                  prepare: Callable[[int, Aircraft], Aircraft | None] | None = None) -> SitlVehicle:
    """The SITL vehicle of the scenario's UAV `index` (0-based), trimmed at its initial state."""
    import jsbsim

    uav = scenario.uavs[index]
    sim = scenario.sim
    dt = 1.0 / sim.rate
    home = (scenario.origin.lat, scenario.origin.lon, scenario.origin.alt)
    frame = LocalFrame(*home)
    ac = Aircraft(sim.airframe, dt, source=scenario.source)
    if prepare is not None:
        ac = prepare(index, ac) or ac
    lat, lon, alt = frame.to_geodetic(*uav.position)
    w = scenario.flight_wind if wind is None else wind
    try:
        trimmed = ac.start(lat, lon, alt, uav.speed, uav.course, uav.flight_path_angle, w,
                           terrain=scenario.origin.alt)  # the ground is at home's altitude
    except jsbsim.TrimFailureError:
        raise SimError(scenario.source, f"uavs[{index}]",
                       f"{sim.airframe} cannot fly UAV {uav.id}'s initial state ({uav.speed:g} m/s, "
                       f"flight path {math.degrees(uav.flight_path_angle):g} deg at "
                       f"{uav.position[2]:g} m): JSBSim trim failed") from None
    severity = sim.turbulence if turbulence is None else turbulence
    ac.set_turbulence(severity, (sim.seed * 1009 + uav.id) % 2**31)
    alt_mean = scenario.origin.alt + sum(u.position[2] for u in scenario.uavs) / scenario.n
    trim = trim_table(sim.airframe, round(alt_mean, -1), speed_grid(scenario))
    ap = Autopilot(autopilot_config(scenario), trim, dt, trimmed)
    return SitlVehicle(uav.id, ac, ap, frame, home)


class Fleet:
    """The lockstep fleet (see the module docstring). Use as a context manager or `close()`."""

    def __init__(self, scenario: Scenario, options: FleetOptions | None = None) -> None:
        self._closed = False
        self.endpoints: list[VehicleEndpoint] = []
        self.scenario = scenario
        self.options = o = options or FleetOptions()
        if o.autopilot not in AUTOPILOT_TYPES:
            raise ValueError(f"autopilot must be one of {tuple(AUTOPILOT_TYPES)}, got {o.autopilot!r}")
        self.dt = 1.0 / scenario.sim.rate
        self.vehicles = [build_vehicle(scenario, i, o.wind, o.turbulence, o.prepare)
                         for i in range(scenario.n)]
        home_item = o.autopilot == "ardupilot"
        for v in self.vehicles:
            v.home_item = home_item
        rates = o.rates if o.rates is not None else (FAST_RATES if o.speed is None else None)
        try:
            if o.mavlink:
                for k, v in enumerate(self.vehicles):
                    self.endpoints.append(VehicleEndpoint(
                        v, system_id=v.uav_id, port=o.base_port + k if o.base_port else 0, host=o.host,
                        autopilot=AUTOPILOT_TYPES[o.autopilot], rates=rates, outputs=list(o.gcs),
                        home_item=home_item))
        except OSError:
            self.close()
            raise
        self._socks = [ep.sock for ep in self.endpoints]
        self.t = 0.0
        self.steps = 0
        self.recorder = FlightRecorder(self.vehicles, scenario.sim.rate, o.sample_rate)
        self.recorder.record(0.0)
        self.holding = o.hold
        self._wall0 = time.monotonic()
        self._offset = 0.0  # endpoint clock = offset + t once the clock runs
        self._frozen: float | None = None

    # -- info ----------------------------------------------------------------------------------

    @property
    def connections(self) -> list[tuple[int, str, int]]:
        """(uav, connection string, system id) per vehicle, in scenario order."""
        return [(v.uav_id, ep.connection, ep.system_id) for v, ep in zip(self.vehicles, self.endpoints,
                                                                          strict=True)]

    def write_vehicles(self, path: str | Path) -> None:
        """The vehicles file (rendezvous.mav.gcs.vehicles format) that reaches these endpoints."""
        save_vehicles(path, self.connections,
                      comment=f"SITL fleet of {self.scenario.name} ({self.scenario.sim.airframe})")

    @property
    def all_started(self) -> bool:
        return all(v.started for v in self.vehicles)

    @property
    def arrived(self) -> tuple[int, ...]:
        """UAV ids that have reached their item of `options.finish_reached`."""
        want = dict(self.options.finish_reached)
        return tuple(v.uav_id for v in self.vehicles
                     if v.uav_id in want and any(e.seq == want[v.uav_id] for e in v.log.reached))

    @property
    def finished(self) -> bool:
        """Past `finish_after` with every `finish_reached` item reached (False when not set)."""
        o = self.options
        if o.finish_after is None or self.t < o.finish_after - 1e-9:
            return False
        return len(self.arrived) == len(dict(o.finish_reached))

    @property
    def mav_clock(self) -> float:
        """The endpoints' clock: the hold's wall time, then the simulated time after it, then
        (once `freeze()` stopped the flight) the wall time again."""
        if self.holding:
            return time.monotonic() - self._wall0
        if self._frozen is not None:
            return self._offset + self.t + time.monotonic() - self._frozen
        return self._offset + self.t

    def freeze(self) -> None:
        """The flight is over: keep serving MAVLink on the wall clock, the aircraft stay put."""
        if self._frozen is None:
            self._frozen = time.monotonic()

    # -- running -------------------------------------------------------------------------------

    def service(self) -> None:
        now = self.mav_clock
        for ep in self.endpoints:
            ep.service(now)

    def wait_sockets(self, timeout: float) -> None:
        """Sleep up to `timeout` s of wall time, less if a datagram arrives."""
        if timeout <= 0.0:
            return
        if self._socks:
            select.select(self._socks, [], [], timeout)
        else:
            time.sleep(timeout)

    def hold(self, should_stop: Callable[[], bool] | None = None, max_wall: float | None = None) -> bool:
        """Service MAVLink with the clock at t = 0 until every vehicle is started (True), or
        `should_stop()` / `max_wall` (False)."""
        t0 = time.monotonic()
        while self.holding:
            self.service()
            if self.all_started:
                self._offset = self.mav_clock
                self.holding = False
                return True
            if should_stop is not None and should_stop():
                return False
            if max_wall is not None and time.monotonic() - t0 > max_wall:
                return False
            self.wait_sockets(HOLD_POLL)
        return True

    def step(self) -> None:
        """One lockstep step of every aircraft, then MAVLink at the new simulated time."""
        vs = self.vehicles
        for v in vs:
            v.control()
        for v in vs:
            v.aircraft.step()
        self.steps += 1
        self.t = self.steps * self.dt
        for v in vs:
            v.advance(self.t)
        self.recorder.record(self.t)
        if self.endpoints:
            now = self._offset + self.t
            for ep in self.endpoints:
                ep.service(now)

    def run(self, until: float | None = None, should_stop: Callable[[], bool] | None = None,
            progress: Callable[[Fleet], None] | None = None, check_every: int = 25) -> str:
        """Step until simulated time `until` (default: options.duration; None: forever).

        Returns why it stopped: "until", "finished" (see `FleetOptions.finish_after`), "stopped"
        (should_stop) or "wall" (max_wall).
        """
        o = self.options
        if self.holding and not self.hold(should_stop, o.max_wall):
            return "stopped"
        end = o.duration if until is None else until
        wall0 = time.monotonic()
        t0 = self.t
        n = 0
        while end is None or self.t < end - 1e-9:
            self.step()
            n += 1
            if o.speed is not None:
                target = wall0 + (self.t - t0) / o.speed
                while True:
                    left = target - time.monotonic()
                    if left <= 0:
                        break
                    self.wait_sockets(left)
                    self.service()
            if n % check_every == 0:
                if self.finished:
                    return "finished"
                if progress is not None:
                    progress(self)
                if should_stop is not None and should_stop():
                    return "stopped"
                if o.max_wall is not None and time.monotonic() - wall0 > o.max_wall:
                    return "wall"
        return "until"

    def flight_log(self) -> FlightLog:
        return self.recorder.log()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for ep in self.endpoints:
            ep.close()

    def __enter__(self) -> Fleet:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
