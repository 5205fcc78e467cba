"""Live planning for a flying MAVLink fleet (`rendezvous fly SCENARIO --vehicles FILE --live`).

`fly_live(scenario, vehicles, out, ...)` works on aircraft that are already flying (a real fleet,
or `rendezvous sitl --backend arduplane`):
1. connects to every vehicle (one link per connection, kept open for the whole run), asks for
   its position, attitude, VFR_HUD, WIND and MISSION_CURRENT streams and reads ArduPlane's
   AIRSPEED_MIN..MAX; waits for a few seconds of positions of each, and for a whole lap of each
   vehicle that circles (at most LOITER_HISTORY s of vehicle time);
2. reads every state and predicts each `lead` seconds (vehicle clock) ahead to a common start
   instant (`predict_state`: a circling vehicle by the lap, its state a whole number of lap
   periods earlier; otherwise a steady turn in the air plus the wind the vehicle reports);
3. plans the scenario with its start states replaced by the predicted ones (`live_scenario`;
   from newer states again, up to `plan_attempts` times, while the planner does not converge:
   aircraft circling in loiters start on any heading; a plan that did not converge but is
   flyable within an in-flight replan's tolerances, `flyable_faults`, is flown), checks the plan
   (converged or flyable unless forced, within the limits), builds every mission for its vehicle
   (ArduPlane: EAS inside its band, no ground-speed items) and exports them;
4. uploads and verifies them all (`rendezvous.mav.gcs.upload.upload_all` on the same links) and
   starts them together at the predicted instant (the start gate opens then);
5. records the flight from telemetry (`rendezvous.workflows.live_log`) until every UAV is
   `verify.margin_after` seconds past the rendezvous time (or `verify.timeout` later), with the
   time-on-target supervisor (`rendezvous.workflows.supervisor`) sending airspeed commands when on,
   and with `replan` the in-flight replanner (`rendezvous.workflows.live_replan`: the wind from
   telemetry, the rest of the flight replanned and the changed missions handed over in flight);
6. writes plan.json, plan.png, missions/, flight.csv, report.json and flight.png as `fly` does
   (`rendezvous.sim.report.flight_report`), all or nothing.
Times in the outputs are seconds since the common start, on each vehicle's own clock.
"""

from __future__ import annotations

import math
import os
import shutil
import time
import uuid
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from rendezvous.mav.missions.geodesy import geodetic_to_local, home_of
from rendezvous.planner.scenario import UAV, Scenario
from rendezvous.workflows.fly import FlyError, FlyResult, _install, _say

STREAMS = {33: 10.0, 30: 10.0, 74: 10.0, 168: 2.0, 42: 2.0}  # message id -> Hz (vehicle clock)
HISTORY = 3.0  # s of positions (vehicle clock) needed before predicting
FIT_WINDOW = 4.0  # s (vehicle clock) of history the turn rate is fitted on
LOITER_WINDOW = 120.0  # s (vehicle clock) of history a loiter's circle and lap period are fitted on
LOITER_TOLERANCE = 25.0  # m: the largest distance from the fitted circle of a loiter
LOITER_MAX_GAP = 2.0  # s between positions beyond which a lap is not measured
STALE_POSITIONS = 1.5  # s (ours) without a position: no live state to plan from
LOITER_HISTORY = 75.0  # s (vehicle clock): how long the positions of a circling vehicle are gathered


@dataclass(frozen=True)
class LiveOptions:
    lead: float = 30.0  # s (vehicle clock) from reading the states to the common start
    supervisor: bool = True  # the ground station's time keeping (rendezvous.workflows.supervisor)
    backend: str = "pymavlink"
    force: bool = False
    quiet: bool = False
    discovery_timeout: float = 15.0
    max_wall: float = 1800.0  # s for the whole run
    record_rate: float = 10.0  # Hz of flight.csv and of the positions the report uses
    plan_picture: bool = True
    max_error: float | None = 5.0  # m: drop mission nodes while the cross-track error stays within
    # (fewer, longer legs: ArduPlane cuts corners on short ones and switches waypoints early)
    plan_attempts: int = 4  # states read and planned again while the planner does not converge
    accept_flyable: bool = True  # fly a plan that did not converge but is flyable (`flyable_faults`)
    supervisor_options: Any = None  # rendezvous.workflows.supervisor.SupervisorOptions; None: defaults
    # in-flight replanning (rendezvous.workflows.live_replan): the wind estimated from telemetry,
    # the rest replanned and the changed missions handed over in flight
    replan: bool = False
    replan_options: Any = None  # rendezvous.workflows.live_replan.LiveReplanOptions; None: defaults
    mission_options: Any = None  # rendezvous.mav.missions.build.MissionOptions; None: defaults


# ------------------------------------------------------------------------------------------------
# prediction


def predict_state(rows: np.ndarray, wind: tuple[float, float] | None, target_boot: float, home: Any,
                  planned_wind: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """The plan state (x, y, h, V, chi, gamma) of a vehicle at its clock's `target_boot`, from its
    recent positions `rows` (`rendezvous.mav.gcs.telemetry.FIX_FIELDS`).

    A vehicle that has flown at least one whole lap of a circle (a loiter: `loiter_fit` finds it)
    is predicted by the lap: its motion repeats every lap period T, so the state at `target_boot`
    is the recorded one an exact number of periods earlier (in a wind too, where a loiter holds
    its circle over the ground and its ground speed and turn rate vary around it). Otherwise the
    air-relative velocity turns at the rate fitted over the last FIT_WINDOW s, the vehicle drifts
    with `wind`, altitude held. V is the air-relative speed (the aircraft's true airspeed: in a
    wind the planner does not know, its ground speed around a loiter swings by twice the wind,
    which the plan could not start from), chi the course of the predicted ground velocity less the
    planned wind."""
    if len(rows) < 3:
        raise ValueError("not enough positions to predict from")
    w = np.array(wind if wind is not None else (0.0, 0.0), dtype=float)
    loop = loiter_fit(rows, home)
    if loop is not None:
        period = loop[3]
        t_last = float(rows[-1, 0])
        n = math.ceil((target_boot - t_last) / period - 1e-9)
        tb = target_boot - n * period
        t = rows[:, 0]
        x, y, h = (np.asarray(v, dtype=float)
                   for v in geodetic_to_local(rows[:, 2], rows[:, 3], rows[:, 4], home))
        at = [float(np.interp(tb, t, c)) for c in (x, y, h, rows[:, 5], rows[:, 6])]
        ground = np.array(at[3:5])
        recent = rows[rows[:, 0] >= t_last - period]
        va = float(np.mean(np.hypot(recent[:, 5] - w[0], recent[:, 6] - w[1])))
        rel = ground - np.asarray(planned_wind, dtype=float)
        # the altitude held at the last one (a loiter still climbing is not back where it was)
        return np.array([at[0], at[1], float(h[-1]), va, math.atan2(rel[1], rel[0]), 0.0])
    recent = rows[rows[:, 0] >= rows[-1, 0] - FIT_WINDOW]
    if len(recent) < 3:
        recent = rows[-3:]
    air = recent[:, 5:7] - w
    psi = np.unwrap(np.arctan2(air[:, 1], air[:, 0]))
    tb = recent[:, 0] - recent[-1, 0]
    omega, psi0 = np.polyfit(tb, psi, 1) if np.ptp(tb) > 0 else (0.0, psi[-1])
    va = float(np.mean(np.hypot(air[:, 0], air[:, 1])))
    last = rows[-1]
    x0, y0, h0 = (float(v) for v in geodetic_to_local(last[2], last[3], last[4], home))
    tau = float(target_boot - last[0])
    if abs(omega) < 1e-4:
        dn, de = va * math.cos(psi0) * tau, va * math.sin(psi0) * tau
    else:
        dn = va / omega * (math.sin(psi0 + omega * tau) - math.sin(psi0))
        de = va / omega * (math.cos(psi0) - math.cos(psi0 + omega * tau))
    psi1 = psi0 + omega * tau
    ground = va * np.array([math.cos(psi1), math.sin(psi1)]) + w
    rel = ground - np.asarray(planned_wind, dtype=float)
    return np.array([x0 + dn + w[0] * tau, y0 + de + w[1] * tau, h0, va, math.atan2(rel[1], rel[0]), 0.0])


def loiter_fit(rows: np.ndarray, home: Any, window: float = LOITER_WINDOW,
               tolerance: float = LOITER_TOLERANCE) -> tuple[float, float, float, float] | None:
    """(north, east, radius, lap period T) of the circle a vehicle flies, from its positions over
    the last `window` s, when they cover at least one whole lap around a circle (least squares)
    that every position is within `tolerance` m of; None otherwise. T is the time the phase
    around the centre took for its last whole laps (exact for any motion that repeats each lap)."""
    recent = rows[rows[:, 0] >= rows[-1, 0] - window]
    if len(recent) < 20 or np.max(np.diff(recent[:, 0])) > LOITER_MAX_GAP:
        return None  # too few positions, or a gap the phase could unwrap the short way
    x, y, _ = (np.asarray(v, dtype=float) for v in geodetic_to_local(recent[:, 2], recent[:, 3],
                                                                      recent[:, 4], home))
    a = np.column_stack([2 * x, 2 * y, np.ones(len(x))])
    sol = np.linalg.lstsq(a, x**2 + y**2, rcond=None)[0]
    cx, cy = float(sol[0]), float(sol[1])
    r2 = float(sol[2]) + cx**2 + cy**2
    if r2 <= 0:
        return None
    radius = math.sqrt(r2)
    if radius < 2.0 * tolerance or np.max(np.abs(np.hypot(x - cx, y - cy) - radius)) > tolerance:
        return None  # not a circle (a vehicle standing still fits a small one to its noise)
    phase = np.unwrap(np.arctan2(y - cy, x - cx))
    steps = np.diff(phase) * math.copysign(1.0, float(phase[-1] - phase[0]))
    if np.any(steps < -0.05):
        return None  # not turning one way round
    turned = phase - phase[-1]
    laps = math.floor(abs(float(turned[0])) / (2 * math.pi))
    if laps < 1:
        return None
    sign = 1.0 if turned[0] < 0 else -1.0  # +1: the bearing from the centre grows (clockwise from above)
    # the instant the phase was `laps` whole turns before its last value (monotonic over the window)
    target = -sign * laps * 2 * math.pi
    order = np.argsort(turned * sign)
    t_then = float(np.interp(target * sign, (turned * sign)[order], recent[order, 0]))
    period = (float(recent[-1, 0]) - t_then) / laps
    return cx, cy, radius, period


LIVE_FLYABLE_DEFECT = 3.0  # m of node position defect a flyable live plan may keep
# integrity faults that refuse a flyable live plan all the same (the others are the ones a
# flyable plan has by definition, judged by `flyable_faults` to its own tolerances)
FLYABLE_STILL_REFUSED = ("start", "assignment", "time_grid")


def flyable_faults(plan: Any) -> list[str]:
    """Why a plan that did not converge may not be flown anyway (empty: it may). The tolerances
    are an in-flight replan's 'flyable' ones (`rendezvous.planner.replan.ReplanOptions`) on the
    re-integrated (fine-grid) plan: formation error, separation shortfall, zone, bounds, energy
    rate and obstacle clearance; at the nodes, at most `LIVE_FLYABLE_DEFECT` of position defect
    and the bounds, separation, obstacles and energy rate within the same tolerances."""
    from rendezvous.planner.replan import ReplanOptions

    t = ReplanOptions()
    info = plan.info
    v = dict(info.violations or {}) if info is not None else {}
    fine = info.fine_check if info is not None else None
    if not v or fine is None:
        return ["the plan carries no violation figures"]
    out = []
    checks = (("defect_position_m", LIVE_FLYABLE_DEFECT, "position defect", "m"),
              ("state", t.flyable_violation, "bounds violation", ""),
              ("separation", t.flyable_violation, "separation violation", "m"),
              ("obstacle", t.flyable_violation, "obstacle violation", "m"),
              ("energy", t.flyable_energy, "energy-rate excess", "m/s^2"))
    for key, limit, what, unit in checks:
        value = float(v.get(key, math.inf if key == "defect_position_m" else 0.0))
        if not value <= limit:
            out.append(f"{what} {value:.3g} {unit} over {limit:g}".replace("  ", " "))
    if not fine.formation_error_m <= t.flyable_formation:
        out.append(f"fine-grid formation error {fine.formation_error_m:.2f} m over {t.flyable_formation:g}")
    if not fine.separation_shortfall_m <= t.flyable_violation:
        out.append(f"fine-grid separation {fine.separation_shortfall_m:.2f} m short")
    if not fine.zone_excess_m <= t.flyable_violation:
        out.append(f"fine-grid formation {fine.zone_excess_m:.2f} m outside the zone")
    if not fine.energy_excess <= t.flyable_energy:
        out.append(f"fine-grid energy rate {fine.energy_excess:.3g} m/s^2 over the band")
    for key, excess in (fine.bound_excess or {}).items():
        if not excess <= t.flyable_violation:
            out.append(f"fine-grid {key} limit exceeded by {excess:.3g}")
    margin = plan.scenario.limits.obstacle_margin
    if fine.min_clearance_m is not None and not fine.min_clearance_m >= margin - t.flyable_violation:
        out.append(f"fine-grid obstacle clearance {fine.min_clearance_m:.2f} m (margin {margin:g})")
    return out


def live_scenario(scenario: Scenario, states: dict[int, np.ndarray]) -> Scenario:
    """`scenario` with every UAV's start state replaced by `states[id]` (speed inside the band the
    planner may use)."""
    lo, hi = scenario.limits.planning_speed
    uavs = []
    for u in scenario.uavs:
        s = states[u.id]
        speed = float(min(max(s[3], lo + 0.1), hi - 0.1))
        uavs.append(UAV(id=u.id, position=(float(s[0]), float(s[1]), float(s[2])), speed=speed,
                        course=float(math.remainder(s[4], 2 * math.pi)), flight_path_angle=0.0))
    return replace(scenario, uavs=tuple(uavs), name=f"{scenario.name}-live")


# ------------------------------------------------------------------------------------------------
# the run


class _Fleet:
    """Links, sessions and telemetry of the vehicles (closed by `close`)."""

    def __init__(self, vehicles: list[Any]) -> None:
        from rendezvous.mav.gcs.protocol import MavlinkLink, PymavlinkSession
        from rendezvous.mav.gcs.telemetry import VehicleTelemetry

        self.links: dict[str, Any] = {}
        self.sessions: dict[int, Any] = {}
        self.telemetry: dict[int, Any] = {}
        for v in vehicles:
            if v.link.key not in self.links:
                self.links[v.link.key] = MavlinkLink(v.link)
            s = PymavlinkSession(self.links[v.link.key], v.system_id, v.component_id, v.label)
            self.sessions[v.uav] = s
            self.telemetry[v.uav] = VehicleTelemetry(s.channel)

    def close(self) -> None:
        for t in self.telemetry.values():
            t.close()
        for link in self.links.values():
            link.close()


def _connect(fleet: _Fleet, vehicles: list[Any], o: LiveOptions, home: Any) -> dict[int, str]:
    from rendezvous.mav.gcs.transfer import CommandError, DiscoveryError

    autopilots = {}
    for v in vehicles:
        s = fleet.sessions[v.uav]
        try:
            info = s.connect(o.discovery_timeout)
        except DiscoveryError as exc:
            raise FlyError(str(exc)) from None
        autopilots[v.uav] = v.autopilot or info.autopilot_name
        for msg_id, hz in STREAMS.items():
            try:
                s.client.command(511, msg_id, 1e6 / hz, timeout=0.3)  # MAV_CMD_SET_MESSAGE_INTERVAL
            except CommandError:
                pass  # a vehicle that streams on its own
    deadline = time.monotonic() + max(30.0, o.discovery_timeout)
    while True:
        short = []
        for uav, tel in fleet.telemetry.items():
            rows = tel.rows()
            if len(rows) < 10 or rows[-1, 0] - rows[0, 0] < HISTORY:
                short.append(uav)
        if not short:
            break
        if time.monotonic() > deadline:
            raise FlyError(f"no position stream (GLOBAL_POSITION_INT) from UAV {', '.join(map(str, short))}")
        time.sleep(0.1)
    # circling vehicles are predicted by the lap (predict_state): wait for a whole lap of each,
    # at most LOITER_HISTORY s of vehicle time
    rate = float(np.median([t.clock_rate() for t in fleet.telemetry.values()]))
    deadline = time.monotonic() + LOITER_HISTORY / max(rate, 0.1) + 5.0
    waiting: list[int] = []
    while time.monotonic() < deadline:
        waiting = []
        for u, tel in fleet.telemetry.items():
            rows = tel.rows()
            if len(rows) < 3 or (loiter_fit(rows, home) is None
                                 and rows[-1, 0] - rows[0, 0] < LOITER_HISTORY):
                waiting.append(u)
        if not waiting:
            break
        time.sleep(0.25)
    if waiting:
        _say(o, f"no whole lap of UAV {', '.join(map(str, waiting))} yet: predicted by their "
                f"turn rate")
    return autopilots


def fly_live(scenario: Scenario, vehicles: list[Any], out: str | Path, plan_options: Any = None,
             options: LiveOptions | None = None) -> FlyResult:
    """Plan from the fleet's live states, upload, start together, record and report into `out`."""
    o = options or LiveOptions()
    out = Path(out)
    ids = [u.id for u in scenario.uavs]
    missing = [u for u in ids if u not in {v.uav for v in vehicles}]
    if missing:
        from rendezvous.infra.errors import InputError

        raise InputError(None, "--vehicles", f"--live needs a vehicle for every UAV of the scenario; none "
                                             f"for UAV {', '.join(map(str, missing))}")
    vehicles = [v for v in vehicles if v.uav in ids]
    t_start = time.perf_counter()
    cpu0 = time.process_time()
    wall: dict[str, float] = {}
    parent = out.parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = parent / f".{out.name}.live-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    fleet = _Fleet(vehicles)
    try:
        result = _run(scenario, vehicles, fleet, o, plan_options, tmp, wall, t_start, cpu0)
        _install(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        fleet.close()
    result.out = out
    return result


def _run(scenario: Scenario, vehicles: list[Any], fleet: _Fleet, o: LiveOptions, plan_options: Any,
         tmp: Path, wall: dict[str, float], t_start: float, cpu0: float) -> FlyResult:
    from rendezvous.infra.progress import Progress
    from rendezvous.mav.gcs.params import read_airspeed_band
    from rendezvous.mav.gcs.upload import Missions, UploadJob, upload_all
    from rendezvous.mav.missions.build import MissionOptions, resolve_formation_leg, timed_mission
    from rendezvous.planner.hierarchy import PlanOptions
    from rendezvous.planner.plan_io import save_plan
    from rendezvous.workflows.export import check_exportable, write_missions
    from rendezvous.workflows.plan import plan_summary, run_plan

    home = home_of(scenario.origin)
    # 1. connect
    t0 = time.perf_counter()
    autopilots = _connect(fleet, vehicles, o, home)
    bands = {v.uav: (read_airspeed_band(fleet.sessions[v.uav].channel) if autopilots[v.uav] == "ardupilot"
                     else None) for v in vehicles}
    wall["connect_s"] = time.perf_counter() - t0

    # 2.-3. read, predict and plan (again from newer states while the planner does not converge)
    t0 = time.perf_counter()
    accepted = "forced"
    for attempt in range(1, o.plan_attempts + 1):
        read_at = time.monotonic()
        rates = {u: t.clock_rate() for u, t in fleet.telemetry.items()}
        rate = float(np.median(list(rates.values())))
        boot0 = {u: fleet.telemetry[u].vehicle_time(read_at, rates[u]) + o.lead for u in rates}
        start_at = read_at + o.lead / rate
        stale = {u: t.gap(read_at) for u, t in fleet.telemetry.items()
                 if t.gap(read_at) > STALE_POSITIONS or t.count() < 3}
        if stale:
            u, gap = next(iter(stale.items()))
            raise FlyError(f"UAV {u}: no positions for {gap:.1f} s: no live state to plan from")
        states = {u: predict_state(fleet.telemetry[u].rows(), fleet.telemetry[u].wind, boot0[u], home,
                                   scenario.wind) for u in rates}
        live = live_scenario(scenario, states)
        _say(o, f"live states read (vehicle clocks at {rate:.2f} x ours); common start in {o.lead:g} s "
                f"(vehicle time), {o.lead / rate:.1f} s from now")
        plan = run_plan(live, plan_options or PlanOptions(), quiet=o.quiet)
        _say(o, plan_summary(plan))
        if plan.converged or o.force:
            break
        faults = flyable_faults(plan) if o.accept_flyable else ["not asked"]
        if not faults:
            accepted = "flyable"
            _say(o, f"the planner did not converge from these states (status {plan.status!r}) but the plan "
                    "is flyable (within the replanning tolerances): flying it")
            break
        _say(o, f"the planner did not converge from these states (status {plan.status!r}; not flyable: "
                f"{'; '.join(faults)}; try {attempt} of {o.plan_attempts})")
    wall["plan_s"] = time.perf_counter() - t0
    wall["plan_attempts"] = attempt
    if not plan.converged and not o.force and accepted != "flyable":
        raise FlyError(f"the planner did not converge from the live states in {o.plan_attempts} tries "
                       f"(status {plan.status!r}): nothing uploaded (--force flies it anyway)")
    if plan.converged:
        accepted = "converged"
    if accepted == "flyable" and not o.force:
        # the re-integrated plan was judged by `flyable_faults`; what else its integrity check
        # finds (its start states, its assignment, its time grid) still refuses it
        from rendezvous.planner.integrity import plan_faults

        other = [f for f in plan_faults(plan) if f.constraint in FLYABLE_STILL_REFUSED]
        if other:
            raise FlyError(f"the live plan fails its check against its scenario "
                           f"({other[0].constraint}): {other[0]}: nothing uploaded")
    warnings = check_exportable(plan, o.force or accepted == "flyable", "the live plan")
    for reason in warnings:
        _say(o, f"warning: {reason}")
    t0 = time.perf_counter()
    base = resolve_formation_leg(plan, replace(o.mission_options or MissionOptions(), max_error=o.max_error))
    missions: dict[int, Any] = {}
    try:
        for v in vehicles:
            missions[v.uav] = timed_mission(plan, v.uav, replace(base, autopilot=autopilots[v.uav],
                                                                 airspeed_band=bands[v.uav]))
    except ValueError as exc:
        raise FlyError(f"refused: {exc}") from None
    if o.plan_picture:
        from rendezvous.workflows.plan import write_plan_outputs

        write_plan_outputs(plan, tmp)
    else:
        save_plan(plan, tmp / "plan.json")
    write_missions(plan, missions, tmp / "missions", "qgc")
    wall["export_s"] = time.perf_counter() - t0
    left = start_at - time.monotonic()
    if left < 1.0:
        raise FlyError(f"planning took too long: the common start was {-left:.1f} s ago; give a longer "
                       "--lead (seconds of vehicle time)")

    # 4. upload, verify, start together at the predicted instant
    t0 = time.perf_counter()
    jobs = [UploadJob(v, lambda _ap, u=v.uav: Missions(missions[u].items)) for v in vehicles]
    reports = upload_all(jobs, backend=o.backend, start=True, start_at=start_at, links=fleet.links,
                         progress=Progress("upload", quiet=o.quiet))
    wall["upload_s"] = time.perf_counter() - t0
    failed = [r for r in reports if not r.ok]
    if failed:
        raise FlyError("upload failed: " + "; ".join(f"{r.label}: {r.stage}: {r.error}" for r in failed))
    released = reports[0].extra.get("released_at", start_at)
    late = released - start_at

    # 5. record (and keep time)
    supervisor = None
    if o.supervisor:
        from rendezvous.workflows.supervisor import Supervisor

        supervisor = Supervisor(plan, {v.uav: missions[v.uav] for v in vehicles}, fleet.sessions,
                                fleet.telemetry, boot0, home, bands, rates, o.supervisor_options)
    replanner = None
    if o.replan:
        from rendezvous.workflows.live_replan import LiveReplanner

        replanner = LiveReplanner(plan, missions, {u: m.options for u, m in missions.items()},
                                  {v.uav: v for v in vehicles}, fleet.sessions, fleet.telemetry,
                                  fleet.links, boot0, home, rate, supervisor, o.replan_options, o.quiet)
    t0 = time.perf_counter()
    tf = scenario.rendezvous_time
    ver = scenario.verify
    end_t, limit_t = tf + ver.margin_after, tf + ver.margin_after + ver.timeout
    progress = Progress("flight", quiet=o.quiet)
    deadline = time.monotonic() + o.max_wall
    flown = missions  # each UAV's mission flown now, and since when (vehicle time)
    since = {u: 0.0 for u in rates}
    try:
        while True:
            now = time.monotonic()
            t_now = min(fleet.telemetry[u].vehicle_time(now, rates[u]) - boot0[u] for u in rates)
            if supervisor is not None:
                supervisor.step(now)
            if replanner is not None:
                replanner.step(now)
                flown, since = replanner.missions, {u: replanner.switched_at.get(u, 0.0) for u in rates}
            passed = [u for u in rates if any(s >= flown[u].rendezvous_seq for _, s in
                                              fleet.telemetry[u].reached_since(boot0[u] + since[u]))]
            progress.update(f"t = {t_now:6.1f} s (rendezvous at {tf:g} s), {len(passed)}/{len(rates)} UAVs "
                            "past their rendezvous point"
                            + (f"; {supervisor.status()}" if supervisor else "")
                            + (f"; {len(replanner.records)} replans" if replanner else ""))
            if (t_now >= end_t and len(passed) == len(rates)) or t_now >= limit_t:
                break
            if now > deadline:
                raise FlyError(f"the flight did not end within {o.max_wall:g} s of wall time")
            time.sleep(0.1 if supervisor is None else supervisor.period / rate)
    finally:
        if replanner is not None:
            replanner.close()
    wall["flight_s"] = time.perf_counter() - t0
    progress.done(f"recorded {t_now:.1f} s of flight")

    # 6. report
    from rendezvous.infra.output import write_json
    from rendezvous.plots.flight import plot_flight_report
    from rendezvous.sim.report import flight_report, planned_track
    from rendezvous.workflows.live_log import flight_log

    t0 = time.perf_counter()
    log = flight_log(fleet.telemetry, boot0, t_now, home, o.record_rate,
                     supervisor.errors() if supervisor else None)
    first_plan = plan
    if replanner is not None:
        from rendezvous.workflows.replan import keep_reached_after, segments_track

        plan, missions = replanner.plan, replanner.missions  # the flight as last replanned
        keep_reached_after(log, replanner.switched_at)  # the rendezvous item of its last mission
        planned = segments_track(replanner.segments, 1.0 / log.rate)
    else:
        planned = planned_track(plan, 1.0 / log.rate)
    flight = {"live": True, "airframe": "ArduPlane SITL or real aircraft (live)",
              "vehicle_clock_rate": rate, "lead_s": o.lead, "start_late_s": late,
              "plan_accepted": accepted, "plan_attempts": attempt, "plan_warnings": warnings,
              "planned_wind_mps": list(first_plan.scenario.wind), "replanning": o.replan,
              "reported_wind_mps": {str(u): t.wind for u, t in fleet.telemetry.items()},
              "airspeed_band_mps_eas": {str(u): None if b is None else [b.minimum, b.maximum]
                                        for u, b in bands.items()},
              "start_ack_s": {str(r.uav): r.start_ack_s for r in reports},
              "upload_attempts": {str(r.uav): r.attempts for r in reports},
              "backend": o.backend, "autopilot": {str(u): a for u, a in autopilots.items()},
              "supervisor": supervisor.summary() if supervisor else None,
              "stopped": "finished" if t_now < limit_t else "timeout"}
    seqs = {u: m.rendezvous_seq for u, m in missions.items()}
    report = flight_report(plan, log, ver, scenario.separation, seqs, wall, flight, planned)
    if replanner is not None:
        try:  # replans/: each hand-over's and the final plan; a failure there loses no report
            report.update(replanner.write_outputs(tmp))
        except Exception as exc:  # noqa: BLE001 - recorded in the report
            report["replans_output_error"] = f"{type(exc).__name__}: {exc}"
        report["replans"] = replanner.records
        report["wind_estimates"] = replanner.wind_estimates()
    log.write_csv(tmp / "flight.csv")
    plot_flight_report(plan, log, report, tmp / "flight.png", planned)
    if replanner is not None:
        from rendezvous.plots.replan import plot_replans

        plot_replans(report, tmp / "replans.png")
    wall["report_s"] = time.perf_counter() - t0
    wall["total_s"] = time.perf_counter() - t_start
    wall["cpu_s"] = time.process_time() - cpu0
    report["wall_time_s"] = dict(wall)
    report["warnings"] = [] if late < 0.5 else [f"started {late:.1f} s after the predicted instant"]
    write_json(tmp / "report.json", report)
    return FlyResult(out=tmp, plan=plan, report=report, log=log, missions=missions, uploads=reports,
                     wall=wall)
