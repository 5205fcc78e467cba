"""A fleet of real ArduPlane SITL aircraft for a scenario, each held in a loiter at its start.

`ArduPlaneFleet(scenario, options)` starts one ArduPlane SITL per UAV (`rendezvous.sim.arduplane`:
own directory, own instance number, SYSID = UAV id, home at the scenario origin, `--speedup`),
with the parameter files beside the binary plus one generated for the scenario
(`fleet_parameters`): the airspeed band AIRSPEED_MIN..MAX as EAS of the scenario's speed limits
over its altitude band (rounded outwards to whole m/s), AIRSPEED_CRUISE the UAV's start speed,
telemetry rates for a ground station on SERIAL0 (GLOBAL_POSITION_INT 10 Hz, VFR_HUD and ATTITUDE
10 Hz, WIND 2 Hz, MISSION_CURRENT 2 Hz), the SITL wind (SIM_WIND_SPD / SIM_WIND_DIR, the direction
the wind comes from), the take-off altitude, and the navigation tuning `NAVIGATION` (the L1 period
NAVL1_PERIOD 10 s instead of plane.parm's 15: a shorter look-ahead, tighter on the planned turns;
docs/arduplane.md has what it measured). `ArduPlaneFleetOptions.params` override any of them.

Then, over SERIAL1 (TCP 5762 + 10 N, so that SERIAL0 stays free for the user's ground station),
each aircraft is set up in its own thread: wait for the mission store, arm (retried until the GPS
fix is in), TAKEOFF mode (insisted on until it climbs: ArduPlane may drop back to MANUAL when it
is entered early), climb to the take-off altitude, then MAV_CMD_DO_REPOSITION (GUIDED) to
its scenario start position and altitude with a loiter radius of 0.65 V^2 / lateral acceleration
limit (>= 80 m), and wait until it circles there (`holding`: within 60 m of the circle and 15 m of the
altitude for 20 s). GUIDED, not an AUTO loiter: a new mission can
be uploaded and its current item set without the aircraft leaving its loiter until AUTO starts it.

`connections` are the SERIAL0 connection strings (what the vehicles file gets); `stop()` ends every
process the fleet started, and removes their directories.
"""

from __future__ import annotations

import math
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink
from rendezvous.mav.gcs.protocol import MavlinkLink, PymavlinkSession
from rendezvous.mav.gcs.vehicles import save_vehicles
from rendezvous.mav.links import LinkOpenError, mavlink_module, parse_link
from rendezvous.mav.missions.airspeed import eas_from_tas
from rendezvous.mav.missions.geodesy import home_of, local_to_geodetic
from rendezvous.planner.scenario import Scenario
from rendezvous.sim.arduplane import (
    ArduPlaneError,
    ArduPlaneInstance,
    default_parm_files,
    wait_mission_storage,
)

MODE_AUTO = 10
MODE_LOITER = 12
MODE_TAKEOFF = 13
MODE_GUIDED = 15
MODE_NAMES = {0: "MANUAL", 1: "CIRCLE", 2: "STABILIZE", 5: "FBWA", 6: "FBWB", 10: "AUTO", 11: "RTL",
              12: "LOITER", 13: "TAKEOFF", 15: "GUIDED", 16: "INITIALISING"}
HOLD_DISTANCE = 60.0  # m off the loiter circle (horizontal) and ...
HOLD_ALTITUDE = 15.0  # m off its altitude count as holding ...
HOLD_SETTLE = 20.0  # s (simulated) in a row
SERIAL1_TIMEOUT = 30.0  # s (ours) for ArduPlane to open SERIAL1 after SERIAL0
NAVIGATION = {"NAVL1_PERIOD": 10.0}  # s (plane.parm: 15), see the module docstring


@dataclass(frozen=True)
class ArduPlaneFleetOptions:
    binary: Path
    speedup: float = 1.0
    wind: tuple[float, float] = (0.0, 0.0)  # north, east m/s the aircraft fly in (SITL)
    takeoff_altitude: float = 50.0  # m above home
    loiter_radius: float | None = None  # m; None: 0.65 V^2 / lateral acceleration limit (>= 80 m)
    parm_files: tuple[Path, ...] | None = None  # None: those beside the binary
    setup_timeout: float = 900.0  # s of wall time for every aircraft to reach its loiter
    params: tuple[tuple[str, float], ...] = ()  # extra parameters, over the generated ones


def airspeed_band(scenario: Scenario) -> tuple[int, int]:
    """AIRSPEED_MIN..MAX (whole m/s EAS) holding the scenario's TAS limits at all its altitudes."""
    lo, hi = scenario.limits.speed
    a_lo, a_hi = (scenario.origin.alt + a for a in scenario.limits.altitude)
    return (int(math.floor(float(eas_from_tas(lo, a_hi)))), int(math.ceil(float(eas_from_tas(hi, a_lo)))))


def loiter_radius(scenario: Scenario, speed: float) -> float:
    """The hold circle: small enough to stay clear of obstacles near the starts (about 30 deg of
    bank at 27 m/s), never below ArduPlane's default 80 m."""
    return max(80.0, 0.65 * speed**2 / scenario.limits.accel_max[1])


def fleet_parameters(scenario: Scenario, uav_speed: float, options: ArduPlaneFleetOptions
                     ) -> dict[str, float]:
    """The generated parameters of one aircraft (see the module docstring)."""
    lo, hi = airspeed_band(scenario)
    wn, we = options.wind
    speed = math.hypot(wn, we)
    came_from = (math.degrees(math.atan2(-we, -wn)) % 360.0) if speed > 0 else 0.0
    alt = scenario.origin.alt + scenario.final.altitude
    return {
        "AIRSPEED_MIN": lo, "AIRSPEED_MAX": hi,
        "AIRSPEED_CRUISE": round(float(eas_from_tas(uav_speed, alt)), 1),
        "TKOFF_ALT": options.takeoff_altitude, "THR_FAILSAFE": 0,
        "SIM_WIND_SPD": round(speed, 3), "SIM_WIND_DIR": round(came_from, 2), "SIM_WIND_TURB": 0,
        "SR0_POSITION": 10, "SR0_EXTRA1": 10, "SR0_EXTRA2": 10, "SR0_EXTRA3": 2, "SR0_EXT_STAT": 2,
        "SR1_POSITION": 2, "SR1_EXTRA1": 0, "SR1_EXTRA2": 2, "SR1_EXTRA3": 0, "SR1_EXT_STAT": 1,
        **NAVIGATION, **dict(options.params),
    }


def parm_text(params: dict[str, float]) -> str:
    return "".join(f"{k} {v:g}\n" for k, v in params.items())


def command_int(session: PymavlinkSession, command: int, frame: int, params: tuple[float, ...],
                x: int, y: int, z: float, timeout: float = 1.5, tries: int = 4) -> int | None:
    """COMMAND_INT until its COMMAND_ACK; the MAV_RESULT (None: never acknowledged)."""
    ml = mavlink_module()
    ch = session.channel
    p = [float(v) for v in params] + [0.0] * (4 - len(params))
    ch.clear(frozenset({"COMMAND_ACK"}), lambda m: int(m.command) == command)  # stale ones of it
    for _ in range(tries):
        ch.send(ml.MAVLink_command_int_message(ch.system_id, ch.component_id, frame, command, 0, 0,
                                               *p, int(x), int(y), float(z)))
        ack = ch.recv(frozenset({"COMMAND_ACK"}), timeout, lambda m: int(m.command) == command)
        if ack is not None:
            return int(ack.result)
    return None


def open_serial1(instance: ArduPlaneInstance, timeout: float,
                 stop: threading.Event | None = None) -> MavlinkLink:
    """Our link (opened) to the instance's SERIAL1 (TCP 5762 + 10 N). ArduPlane opens it a little
    after SERIAL0 (when its serial manager starts), so a refused connection is retried until
    `timeout` s while the process lives; ArduPlaneError (with its output) if the process ended."""
    link = parse_link(f"tcp:127.0.0.1:{instance.port + 2}")
    deadline = time.monotonic() + timeout
    while True:
        try:
            return MavlinkLink(link).open()
        except LinkOpenError:
            if not instance.alive():
                raise ArduPlaneError(f"ArduPlane exited with status {instance.process.returncode}: "
                                     f"{instance.output_tail()}") from None
            if time.monotonic() > deadline or (stop is not None and stop.is_set()):
                raise
            time.sleep(0.2)


@dataclass
class Aircraft:
    uav: int
    start: tuple[float, float, float]  # local x, y, h of its scenario start
    radius: float
    instance: ArduPlaneInstance | None = None
    stage: str = "starting"
    error: str = ""
    holding: bool = False
    distance: float = math.nan  # m off the loiter circle (last seen)
    mode: str = "?"
    thread: threading.Thread | None = field(default=None, repr=False)

    @property
    def connection(self) -> str:
        assert self.instance is not None
        return self.instance.connection


class ArduPlaneFleet:
    """One ArduPlane SITL per UAV of `scenario`, held in loiters at the start positions."""

    def __init__(self, scenario: Scenario, options: ArduPlaneFleetOptions) -> None:
        self.scenario = scenario
        self.options = options
        self.home = home_of(scenario.origin)
        self.aircraft = [Aircraft(u.id, tuple(u.position),
                                  options.loiter_radius or loiter_radius(scenario, u.speed))
                         for u in scenario.uavs]
        self._stop = threading.Event()
        self._tmp = Path(tempfile.mkdtemp(prefix="arduplane-fleet-"))

    # -- processes ---------------------------------------------------------------------------------
    def start(self) -> None:
        """Start every instance and its setup thread (returns at once; see `wait_holding`)."""
        o = self.options
        files = list(o.parm_files) if o.parm_files is not None else default_parm_files(o.binary)
        home = (*self.home, 0.0)
        try:
            for a, u in zip(self.aircraft, self.scenario.uavs, strict=True):
                parm = self._tmp / f"uav{a.uav}.parm"
                parm.write_text(parm_text(fleet_parameters(self.scenario, u.speed, o)))
                a.instance = ArduPlaneInstance.start(o.binary, a.uav, home, speedup=o.speedup,
                                                     parm_files=files, extra_parm=[parm])
            for a in self.aircraft:
                a.thread = threading.Thread(target=self._setup, args=(a,), name=f"arduplane UAV {a.uav}",
                                            daemon=True)
                a.thread.start()
        except BaseException:
            self.stop()
            raise

    def stop(self) -> None:
        """End every process this fleet started (only those) and remove their directories."""
        self._stop.set()
        for a in self.aircraft:
            if a.thread is not None:
                a.thread.join(timeout=3.0)
        for a in self.aircraft:
            if a.instance is not None:
                a.instance.stop()
        import shutil

        shutil.rmtree(self._tmp, ignore_errors=True)

    def __enter__(self) -> ArduPlaneFleet:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def connections(self) -> list[tuple[int, str, int]]:
        """(UAV id, SERIAL0 connection string, system id) of every aircraft."""
        return [(a.uav, a.connection, a.uav) for a in self.aircraft]

    def write_vehicles(self, path: str | Path) -> None:
        save_vehicles(path, self.connections,
                      comment=f"ArduPlane SITL fleet of {self.scenario.name} (rendezvous sitl --backend "
                              "arduplane); autopilot from the HEARTBEAT")

    # -- setup -------------------------------------------------------------------------------------
    @property
    def holding(self) -> bool:
        return all(a.holding for a in self.aircraft)

    @property
    def failed(self) -> list[Aircraft]:
        return [a for a in self.aircraft if a.error]

    def wait_holding(self, timeout: float | None = None,
                     progress: Callable[[ArduPlaneFleet], None] | None = None) -> None:
        """Until every aircraft holds at its start; ArduPlaneError naming those that failed or are late."""
        deadline = time.monotonic() + (self.options.setup_timeout if timeout is None else timeout)
        while not self.holding:
            if self.failed:
                raise ArduPlaneError("; ".join(f"UAV {a.uav}: {a.stage}: {a.error}" for a in self.failed))
            if time.monotonic() > deadline:
                late = [f"UAV {a.uav} ({a.stage}, {a.distance:.0f} m off)" for a in self.aircraft
                        if not a.holding]
                raise ArduPlaneError("not holding at the start in time: " + ", ".join(late))
            if progress is not None:
                progress(self)
            time.sleep(0.5)

    def status_line(self) -> str:
        return " | ".join(f"UAV {a.uav} {a.mode} {a.stage}" + ("" if math.isnan(a.distance) else
                                                                 f" {a.distance:.0f} m")
                          for a in self.aircraft)

    def _setup(self, a: Aircraft) -> None:
        link = None
        try:
            assert a.instance is not None
            a.stage = "connect"
            link = open_serial1(a.instance, SERIAL1_TIMEOUT, self._stop)
            s = PymavlinkSession(link, a.uav, 1, f"UAV {a.uav}")
            s.connect(30.0)
            a.stage = "boot"
            wait_mission_storage(s)
            a.stage = "arm (waiting for GPS)"
            s.arm(timeout=300.0 / max(self.options.speedup, 1.0) + 60.0)
            a.stage = "climb"
            self._mode(s, MODE_TAKEOFF)
            self._wait(a, s, lambda: self._rel_alt(s) > 0.8 * self.options.takeoff_altitude,
                       lambda: self._mode(s, MODE_TAKEOFF) if a.mode not in ("TAKEOFF", "?") else None)
            a.stage = "to start"
            lat, lon, alt = local_to_geodetic(*[float(v) for v in a.start], self.home)
            result = command_int(s, mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                 (-1.0, float(mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE), a.radius, 0.0),
                                 int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)),
                                 float(alt) - self.home[2])
            if result != 0:
                raise ArduPlaneError(f"DO_REPOSITION refused ({result})")
            inside_since = None
            settle = max(1.0, HOLD_SETTLE / self.options.speedup)
            while not self._stop.is_set():
                d, dh = self._off_circle(a, s)
                a.distance = d
                inside = d < HOLD_DISTANCE and dh < HOLD_ALTITUDE and a.mode == "GUIDED"
                now = time.monotonic()
                inside_since = (inside_since or now) if inside else None
                a.holding = inside_since is not None and now - inside_since >= settle
                if a.holding:
                    a.stage = "holding"
                self._stop.wait(0.5)
        except Exception as exc:  # reported by wait_holding
            a.error = str(exc) or type(exc).__name__
        finally:
            if link is not None:
                link.close()

    def _mode(self, s: PymavlinkSession, mode: int) -> None:
        for _ in range(10):
            if s.client.command(mavlink.MAV_CMD_DO_SET_MODE, 1, mode) == 0:
                return
            time.sleep(0.5)
        raise ArduPlaneError(f"mode {MODE_NAMES.get(mode, mode)} refused")

    def _rel_alt(self, s: PymavlinkSession) -> float:
        m = s.channel.latest.get("GLOBAL_POSITION_INT")
        return -math.inf if m is None else m.relative_alt * 1e-3

    def _wait(self, a: Aircraft, s: PymavlinkSession, predicate: Callable[[], bool],
              fix: Callable[[], object] | None = None) -> None:
        """Until `predicate`; `fix` is called every 2 s meanwhile (e.g. to insist on a mode)."""
        last_fix = time.monotonic()
        while not predicate():
            if self._stop.is_set():
                raise ArduPlaneError("stopped")
            hb = s.channel.latest.get("HEARTBEAT")
            if hb is not None:
                a.mode = MODE_NAMES.get(int(hb.custom_mode), str(hb.custom_mode))
            if fix is not None and time.monotonic() - last_fix > 2.0:
                last_fix = time.monotonic()
                fix()
            time.sleep(0.2)

    def _off_circle(self, a: Aircraft, s: PymavlinkSession) -> tuple[float, float]:
        from rendezvous.mav.missions.geodesy import geodetic_to_local

        hb = s.channel.latest.get("HEARTBEAT")
        if hb is not None:
            a.mode = MODE_NAMES.get(int(hb.custom_mode), str(hb.custom_mode))
        m = s.channel.latest.get("GLOBAL_POSITION_INT")
        if m is None:
            return math.inf, math.inf
        x, y, h = geodetic_to_local(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, self.home)
        d = abs(math.hypot(float(x) - a.start[0], float(y) - a.start[1]) - a.radius)
        return d, abs(float(h) - a.start[2])


def describe(fleet: ArduPlaneFleet) -> list[str]:
    """One line per aircraft for the CLI."""
    lo, hi = airspeed_band(fleet.scenario)
    out = []
    for a in fleet.aircraft:
        out.append(f"  UAV {a.uav}: {a.connection}  (system id {a.uav}, ArduPlane SITL instance "
                   f"{a.instance.instance if a.instance else '?'}, loiter r = {a.radius:.0f} m at "
                   f"({a.start[0]:.0f}, {a.start[1]:.0f}, {a.start[2]:.0f}) m, AIRSPEED {lo}..{hi} m/s)")
    return out

