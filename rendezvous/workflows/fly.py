"""The closed-loop run behind `rendezvous fly`: plan, export, upload over MAVLink, fly in SITL, report.

`fly(scenario, out, plan=None, ...)` proves a plan the way it will be flown:
1. plans the scenario (`rendezvous.workflows.plan.run_plan`, iteration table on stderr) or takes the
   given plan after checking that it was made for this scenario (`check_plan_matches`); either
   way the plan must pass its integrity check (`rendezvous.workflows.export.check_exportable`:
   converged, re-integrated within every constraint) unless `force`, which says why;
2. builds every UAV's timed mission (`rendezvous.mav.missions.build.build_missions`) and exports them
   (DIR/missions/uavN.plan);
3. starts the SITL fleet in a child process (`rendezvous.sim.fleetproc.FleetProcess`) with a hold start, so
   every aircraft waits at its planned initial state at t = 0, flying as fast as possible, in
   the scenario's [sim] air unless `wind` / `turbulence` override it (air the plan did not know);
4. uploads every mission with the upload client used for real autopilots
   (`rendezvous.mav.gcs.upload.upload_all`: pymavlink or MAVSDK, each vehicle's position checked
   against its UAV's start first, verified by download) and starts them all at one moment;
5. flies until every UAV has reported reaching its rendezvous item and the clock is
   `verify.margin_after` seconds past the rendezvous time, or `verify.timeout` seconds later
   than that, showing progress; then stops the fleet (also on errors and Ctrl-C);
6. computes the report from the flight log and the plan (`rendezvous.sim.report.flight_report`) and writes
   plan.json (+ plan.png), missions/, flight.csv, report.json and flight.png.
DIR is checked before any work. Everything is written into a temporary folder beside DIR and
moved into place at the end (an existing missions/ folder is merged, the user's files kept), so an
error or Ctrl-C leaves nothing half-written. Failures that are not the user's input raise
`FlyError`; bad input raises `rendezvous.infra.errors.InputError` (`PlanError`).
"""

from __future__ import annotations

import math
import os
import shutil
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rendezvous.infra.errors import InputError, PlanError
from rendezvous.infra.output import OutputError, check_output_dir
from rendezvous.planner.integrity import start_offset
from rendezvous.planner.plan_io import Plan
from rendezvous.planner.scenario import Scenario

MISSION_FORMAT = "qgc"  # the exported missions: DIR/missions/uavN.plan
IGNORED_SECTIONS = ("sim", "verify")  # flight-only settings: a plan may be flown under others
OUTPUTS = ("plan.json", "plan.png", "missions", "flight.csv", "report.json", "flight.png")


class FlyError(RuntimeError):
    """The closed loop could not be run (fleet, upload, planning): not a failed check."""


@dataclass(frozen=True)
class FlyOptions:
    wind: tuple[float, float] | None = None  # north, east m/s: overrides [sim] wind for the flight
    turbulence: float | None = None  # overrides [sim] turbulence
    autopilot: str = "ardupilot"  # what the SITL vehicles announce and the missions are built for
    backend: str = "pymavlink"  # upload client: pymavlink | mavsdk
    force: bool = False  # fly a plan that is not converged
    quiet: bool = False  # no progress on stderr
    max_wall: float = 600.0  # s: the fleet process never outlives this
    plan_picture: bool = True  # also write plan.png
    # (uav, connection) -> the connection the upload client uses instead (campaigns: a lossy relay)
    connect: Any = None


@dataclass
class FlyResult:
    out: Path
    plan: Plan
    report: dict[str, Any]
    log: Any  # rendezvous.sim.flightlog.FlightLog
    missions: dict[int, Any]  # UAV id -> rendezvous.mav.missions.build.TimedMission
    uploads: list[Any]  # rendezvous.mav.gcs.upload.VehicleReport
    wall: dict[str, float] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return bool(self.report["pass"])


# ------------------------------------------------------------------------------------------------
# a given plan against the scenario


def _first_difference(a: Any, b: Any, key: str = "") -> tuple[str, Any, Any] | None:
    """The first dotted key where two file-form tables differ (numbers within 1e-6 relative)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            where = f"{key}.{k}" if key else str(k)
            if k not in a or k not in b:
                return where, a.get(k), b.get(k)
            d = _first_difference(a[k], b[k], where)
            if d:
                return d
        return None
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return key, f"{len(a)} entries", f"{len(b)} entries"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            d = _first_difference(x, y, f"{key}[{i}]")
            if d:
                return d
        return None
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool) \
            and not isinstance(b, bool):
        if math.isclose(float(a), float(b), rel_tol=1e-6, abs_tol=1e-6):
            return None
        return key, a, b
    return None if a == b else (key, a, b)


def check_plan_matches(plan: Plan, scenario: Scenario, source: str | Path | None = None) -> list[str]:
    """PlanError unless `plan` was made for `scenario`: the same scenario (its [sim] and [verify]
    sections aside) with one trajectory per UAV. Returns warnings for trajectories that do not
    start at their UAV's initial state: such a plan is flown as it is (the aircraft start where
    the scenario says), so that the closed loop shows what it would do."""
    src = str(source or "plan")
    mine = {k: v for k, v in plan.scenario.to_dict().items() if k not in IGNORED_SECTIONS}
    theirs = {k: v for k, v in scenario.to_dict().items() if k not in IGNORED_SECTIONS}
    diff = _first_difference(mine, theirs)
    if diff is not None:
        key, a, b = diff
        raise PlanError(src, f"scenario.{key}", f"the plan was made for another scenario: {a!r} in "
                                                f"the plan, {b!r} in {scenario.source or 'the scenario'}")
    ids = sorted(tr.id for tr in plan.trajectories)
    if ids != sorted(u.id for u in scenario.uavs):
        raise PlanError(src, "uavs", f"expected one trajectory per UAV of the scenario, got UAVs {ids}")
    warnings = []
    for n, tr in enumerate(plan.trajectories):
        u = scenario.uavs[scenario.uav_index(tr.id)]
        s0, want = tr.states[0], u.state
        dist = start_offset(s0, want)
        if dist is not None:
            warnings.append(f"{src}: uavs[{n}]: UAV {tr.id}'s trajectory does not start at its initial "
                            f"state in the scenario ({dist:.1f} m away, speed {s0[3]:.2f} vs "
                            f"{want[3]:.2f} m/s, course {math.degrees(s0[4]):.1f} vs "
                            f"{math.degrees(want[4]):.1f} deg)")
    return warnings


# ------------------------------------------------------------------------------------------------
# the run


def _say(options: FlyOptions, text: str) -> None:
    if not options.quiet:
        print(text, file=sys.stderr, flush=True)


def _install(tmp: Path, out: Path) -> None:
    """Move the finished outputs from `tmp` into `out` (replacing earlier ones)."""
    if not out.exists():
        os.replace(tmp, out)
        return
    from rendezvous.workflows.export import install_missions

    for name in os.listdir(tmp):
        target = out / name
        if name == "missions" and target.is_dir() and not target.is_symlink():
            install_missions(tmp / name, target)  # the user's own files there are left alone
            continue
        if target.is_dir() and not target.is_symlink():
            raise FlyError(f"{target} is a folder: cannot put the flight's {name} there")
        os.replace(tmp / name, target)
    shutil.rmtree(tmp, ignore_errors=True)


def fly(scenario: Scenario, out: str | Path, plan: Plan | None = None, plan_options: Any = None,
        options: FlyOptions | None = None, plan_source: str | Path | None = None) -> FlyResult:
    """Plan (unless `plan` is given), export, upload, fly and report into `out`; see the module
    docstring. The report says whether the checks passed; FlyError when the loop could not run."""
    o = options or FlyOptions()
    out = Path(out)
    check_output_dir(out, "output folder")  # before any work
    from rendezvous.sim.aircraft import resolve_airframe

    resolve_airframe(scenario.sim.airframe, scenario.source)  # SimError (exit 2) before planning
    if o.wind is not None and math.hypot(*o.wind) >= scenario.limits.speed[0]:
        raise InputError(None, "--wind", f"{math.hypot(*o.wind):g} m/s is at or above the UAVs' minimum "
                                         f"airspeed ({scenario.limits.speed[0]:g} m/s, limits.speed): "
                                         "they could not make headway")
    for name in OUTPUTS:
        if name != "missions" and (out / name).is_dir():
            raise OutputError(out / name, None, f"is a folder where the flight writes its {name}")
    warnings: list[str] = []
    wall: dict[str, float] = {}
    t_start = time.perf_counter()

    # 1. the plan
    if plan is None:
        from rendezvous.planner.hierarchy import PlanOptions
        from rendezvous.workflows.plan import plan_summary, run_plan

        _say(o, f"planning {scenario.name} ({scenario.n} UAVs)")
        plan = run_plan(scenario, plan_options or PlanOptions(), quiet=o.quiet)
        _say(o, plan_summary(plan))
        if not plan.converged and not o.force:
            raise FlyError(f"the planner did not converge (status {plan.status!r}): nothing flown "
                           "(--force flies it anyway)")
        source = "the plan"
    else:
        warnings = check_plan_matches(plan, scenario, plan_source)
        for w in warnings:
            _say(o, f"warning: {w}")
        source = str(plan_source or "plan")
    from rendezvous.workflows.export import check_exportable

    for reason in check_exportable(plan, o.force, source):
        warnings.append(f"{source}: {reason} (--force: flown anyway)")
        print(f"rendezvous: warning: {warnings[-1]}", file=sys.stderr)  # even when quiet
    wall["plan_s"] = time.perf_counter() - t_start

    parent = out.parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = parent / f".{out.name}.fly-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    try:
        result = _run(scenario, plan, o, tmp, wall, t_start, warnings)
        _install(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    result.out = out
    return result


def _run(scenario: Scenario, plan: Plan, o: FlyOptions, tmp: Path, wall: dict[str, float],
         t_start: float, warnings: list[str]) -> FlyResult:
    from rendezvous.infra.output import write_json
    from rendezvous.mav.missions.build import MissionOptions, build_missions
    from rendezvous.planner.plan_io import save_plan
    from rendezvous.plots.flight import plot_flight_report
    from rendezvous.sim.report import flight_report, planned_track
    from rendezvous.workflows.export import write_missions

    # 2. plan.json and the missions
    t0 = time.perf_counter()
    if o.plan_picture:
        from rendezvous.workflows.plan import write_plan_outputs

        write_plan_outputs(plan, tmp)
    else:
        save_plan(plan, tmp / "plan.json")
    missions = build_missions(plan, MissionOptions(autopilot=o.autopilot))
    write_missions(plan, missions, tmp / "missions", MISSION_FORMAT)
    wall["export_s"] = time.perf_counter() - t0

    # 3.-5. fleet, upload, flight
    log, uploads, status = _fly_fleet(scenario, missions, o, wall)

    # 6. report and pictures
    t0 = time.perf_counter()
    planned = planned_track(plan, 1.0 / log.rate)
    sim = scenario.sim
    flight = {"airframe": sim.airframe,
              "wind_mps": list(o.wind if o.wind is not None else scenario.flight_wind),
              "turbulence": o.turbulence if o.turbulence is not None else sim.turbulence,
              "planned_wind_mps": list(plan.scenario.wind), "seed": sim.seed,
              "stopped": "finished" if status.reason == "finished" else "timeout",
              "start_ack_s": {str(r.uav): r.start_ack_s for r in uploads},
              "upload_attempts": {str(r.uav): r.attempts for r in uploads},
              "backend": o.backend, "autopilot": o.autopilot}
    seqs = {u: m.rendezvous_seq for u, m in missions.items()}
    report = flight_report(plan, log, scenario.verify, scenario.separation, seqs, wall, flight, planned)
    log.write_csv(tmp / "flight.csv")
    plot_flight_report(plan, log, report, tmp / "flight.png", planned)
    wall["report_s"] = time.perf_counter() - t0
    wall["total_s"] = time.perf_counter() - t_start
    report["wall_time_s"] = dict(wall)
    report["warnings"] = list(warnings)
    write_json(tmp / "report.json", report)
    return FlyResult(out=tmp, plan=plan, report=report, log=log, missions=missions, uploads=uploads,
                     wall=wall)


def _fly_fleet(scenario: Scenario, missions: dict[int, Any], o: FlyOptions, wall: dict[str, float]
               ) -> tuple[Any, list[Any], Any]:
    from rendezvous.infra.progress import Progress
    from rendezvous.mav.gcs.position import ExpectedStart
    from rendezvous.mav.gcs.upload import Missions, UploadJob, upload_all
    from rendezvous.mav.gcs.vehicles import Vehicle
    from rendezvous.mav.links import parse_link
    from rendezvous.sim.fleet import FleetOptions
    from rendezvous.sim.fleetproc import FleetProcess, FleetProcessError

    ver = scenario.verify
    tf = scenario.rendezvous_time
    finish_after = tf + ver.margin_after
    duration = finish_after + ver.timeout
    fopts = FleetOptions(base_port=0, speed=None, hold=True, duration=duration, wind=o.wind,
                         turbulence=o.turbulence, autopilot=o.autopilot, finish_after=finish_after,
                         finish_reached=tuple((u, m.rendezvous_seq) for u, m in missions.items()))
    t0 = time.perf_counter()
    fleet = FleetProcess(scenario, fopts, max_wall=o.max_wall)
    try:
        try:
            connections = fleet.start(timeout=min(120.0, o.max_wall))
        except FleetProcessError as exc:
            raise FlyError(str(exc)) from None
        wall["fleet_start_s"] = time.perf_counter() - t0
        _say(o, f"SITL fleet: {scenario.n} x {scenario.sim.airframe} at {scenario.sim.rate:g} Hz, held "
                f"at t = 0 ({wall['fleet_start_s']:.1f} s to load and trim)")

        t0 = time.perf_counter()
        if o.connect is not None:
            connections = [(u, o.connect(u, c), s) for u, c, s in connections]
        jobs = [UploadJob(Vehicle(uav=u, connection=c, link=parse_link(c), system_id=s),
                          lambda autopilot, u=u: Missions(missions[u].items),
                          expected=ExpectedStart.for_scenario(scenario, u))
                for u, c, s in connections]
        reports = upload_all(jobs, backend=o.backend, autopilot=o.autopilot, start=True,
                             progress=Progress("upload", quiet=o.quiet))
        wall["upload_s"] = time.perf_counter() - t0
        failed = [r for r in reports if not r.ok]
        if failed:
            raise FlyError("upload failed: " + "; ".join(
                f"{r.label}: {r.stage}: {r.error}" for r in failed))

        t0 = time.perf_counter()
        progress = Progress("flight", quiet=o.quiet)
        deadline = time.monotonic() + o.max_wall
        try:
            while True:
                st = fleet.status()
                if st.phase == "done":
                    break
                progress.update(f"t = {st.t:6.1f} s (rendezvous at {tf:g} s, end by {duration:g} s), "
                                f"{len(st.arrived)}/{scenario.n} UAVs past their rendezvous point")
                if time.monotonic() > deadline:
                    raise FlyError(f"the flight did not end within {o.max_wall:g} s of wall time")
                time.sleep(0.2)
            log = fleet.flight_log()
        except FleetProcessError as exc:
            raise FlyError(str(exc)) from None
        progress.done(f"flown {st.t:.1f} s of simulated time in {st.wall_flight:.1f} s "
                      f"({st.t / max(st.wall_flight, 1e-9):.0f}x real time), "
                      f"{len(st.arrived)}/{scenario.n} UAVs past their rendezvous point"
                      + ("" if st.reason == "finished" else " (timeout)"))
        wall["flight_s"] = time.perf_counter() - t0
        wall["flight_sim_wall_s"] = st.wall_flight
    finally:
        fleet.stop()
    return log, reports, st
