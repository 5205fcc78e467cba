"""One run of a Monte Carlo campaign: draw, plan, fly, report, one table row; or its full folder.

`run_one(spec, i)` is what an engine calls in a worker: it draws run i's dispersions from the
campaign seed and i alone (`rendezvous.planner.dispersions.draw`), plans from the dispersed initial
states (replan mode; nominal mode flies `spec.nominal_plan`), builds the timed missions and flies
them in the in-process fleet (`rendezvous.sim.dispersed_flight`) or, with `spec.mavlink`, through
the whole MAVLink loop of `rendezvous fly` (`rendezvous.workflows.fly.fly`), then returns the row:
the drawn values, the report's figures, pass/fail per check, the wall times. A run that raises
returns a row with status "error" and the error, never an exception. `write_run_folder(spec, i,
out)` flies run i again and writes the folder `rendezvous fly` writes (plan.json, plan.png,
missions/, flight.csv, report.json, flight.png) plus draw.json.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rendezvous.planner.dispersions import Dispersions, Draw, dispersed_scenarios, draw
from rendezvous.planner.plan_io import Plan
from rendezvous.planner.scenario import Scenario

# figure column -> (which way is worse, the check it belongs to)
FIGURES = {
    "arrival_spread_s": ("max", "arrival_spread"),
    "formation_error_max_m": ("max", "formation_error"),
    "min_separation_m": ("min", "separation"),
    "min_obstacle_clearance_m": ("min", "obstacle_clearance"),
    "tracking_error_max_m": ("max", None),
}
CHECK_NAMES = ("arrival_spread", "formation_error", "separation", "obstacle_clearance",
               "rendezvous_reached")
STATUSES = ("flown", "not_flown", "error")  # not_flown: the planner did not converge
# s: the plan's continuous trajectories for the tracking errors, linearly interpolated at the
# flown times (the chord error at 30 m/s on a 180 m turn is 6 mm): 5x cheaper than the sim rate
PLANNED_DT = 0.1


@dataclass(frozen=True)
class CampaignSpec:
    """Everything a worker needs (picklable, sent once per worker)."""

    scenario: Scenario
    dispersions: Dispersions
    seed: int
    mavlink: bool = False
    nominal_plan: Plan | None = None
    fail_runs: tuple[int, ...] = ()  # runs made to raise (to prove that errors are recorded)


@dataclass
class RunOutcome:
    draw: Draw
    plan: Plan
    flown: Scenario
    report: dict[str, Any]
    log: Any
    missions: dict[int, Any]
    wall: dict[str, float]


class InjectedFailure(RuntimeError):
    """Raised by the runs listed in `CampaignSpec.fail_runs`."""


def _knobs(spec: CampaignSpec, dr: Draw) -> Any:
    from rendezvous.sim.dispersed_flight import FlightKnobs

    s = spec.dispersions.sensors
    return FlightKnobs(airframe={k: (u.mass, u.power, u.drag) for k, u in enumerate(dr.uavs)},
                       sensor_position=s.position, sensor_airspeed=s.airspeed,
                       sensor_time_constant=s.time_constant,
                       sensor_seeds={k: u.noise_seed for k, u in enumerate(dr.uavs)},
                       lost_uav=dr.lost_uav, lost_at=dr.lost_at)


def fly_run(spec: CampaignSpec, i: int, fly_out: Path | None = None) -> RunOutcome | tuple[Draw, Plan,
                                                                                            dict]:
    """Run i up to its report. Returns (draw, plan, wall) when the planner did not converge."""
    from rendezvous.mav.missions.build import build_missions
    from rendezvous.planner.hierarchy import PlanOptions
    from rendezvous.planner.hierarchy import plan as make_plan
    from rendezvous.sim.report import flight_report, planned_track

    if i in spec.fail_runs:
        raise InjectedFailure(f"run {i} was asked to fail")
    wall: dict[str, float] = {}
    t_start = time.perf_counter()
    dr = draw(spec.dispersions, spec.scenario, spec.seed, i)
    planned_for, flown = dispersed_scenarios(spec.scenario, dr, spec.dispersions.mode)
    if spec.dispersions.mode == "nominal" and spec.nominal_plan is not None:
        plan = spec.nominal_plan
    else:
        plan = make_plan(planned_for, PlanOptions())
    wall["plan_s"] = time.perf_counter() - t_start
    if not plan.converged:
        return dr, plan, wall
    if spec.mavlink:
        return _fly_mavlink(spec, dr, plan, planned_for, flown, wall, t_start, fly_out)
    t0 = time.perf_counter()
    missions = build_missions(plan)
    wall["missions_s"] = time.perf_counter() - t0
    from rendezvous.sim.dispersed_flight import fly_dispersed, lost_uav_report

    t0 = time.perf_counter()
    flight = fly_dispersed(flown, missions, _knobs(spec, dr))
    wall["flight_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    log = flight.log
    planned = planned_track(plan, PLANNED_DT)
    seqs = {u: m.rendezvous_seq for u, m in missions.items()}
    info = {"airframe": flown.sim.airframe, "wind_mps": list(dr.wind), "turbulence": dr.turbulence,
            "planned_wind_mps": list(plan.scenario.wind), "seed": flown.sim.seed,
            "stopped": "finished" if flight.reason == "finished" else "timeout",
            "engine": "in-process fleet, no MAVLink"}
    common = dict(verify=spec.scenario.verify, separation=spec.scenario.separation, wall_time=wall,
                  flight=info, planned=planned)
    if dr.lost_uav is not None:
        report = lost_uav_report(plan, log, dr.lost_uav, float(dr.lost_at), seqs, **common)
    else:
        report = flight_report(plan, log, rendezvous_seqs=seqs, **common)
    wall["report_s"] = time.perf_counter() - t0
    wall["total_s"] = time.perf_counter() - t_start
    report["wall_time_s"] = dict(wall)
    return RunOutcome(dr, plan, flown, report, log, missions, wall)


def _fly_mavlink(spec: CampaignSpec, dr: Draw, plan: Plan, planned_for: Scenario, flown: Scenario,
                 wall: dict[str, float], t_start: float, fly_out: Path | None) -> RunOutcome:
    """The whole loop of `rendezvous fly`: missions exported, uploaded over MAVLink, SITL, report."""
    from rendezvous.testing.relay import LossyRelay
    from rendezvous.workflows.fly import FlyOptions, fly

    scenario = planned_for.with_changes(sim=flown.sim)  # the plan's scenario, flown in the drawn air
    relays: list[LossyRelay] = []
    loss = spec.dispersions.link_loss

    def connect(uav: int, connection: str) -> str:
        """The upload goes through a relay that drops `loss` of the datagrams each way."""
        host, port = connection.rsplit(":", 2)[-2:]
        relay = LossyRelay((host, int(port)), loss=loss, seed=dr.link_seed + uav, max_seconds=600.0).start()
        relays.append(relay)
        return relay.connection

    options = FlyOptions(quiet=True, plan_picture=fly_out is not None,
                         connect=connect if loss > 0 else None)
    try:
        with tempfile.TemporaryDirectory(prefix="rendezvous-campaign-") as tmp:
            out = fly_out if fly_out is not None else Path(tmp) / "fly"
            res = fly(scenario, out, plan, options=options)
    finally:
        for r in relays:
            r.stop()
    for k, v in res.wall.items():
        wall.setdefault(k, v)
    wall["total_s"] = time.perf_counter() - t_start
    return RunOutcome(dr, plan, flown, res.report, res.log, res.missions, wall)


def _figures(report: dict[str, Any]) -> dict[str, Any]:
    track = [v["max"] for v in report["tracking_error_m"].values()]
    attempts = report.get("flight", {}).get("upload_attempts")
    row: dict[str, Any] = {
        "upload_attempts": sum(attempts.values()) if attempts else "",
        "arrival_spread_s": report["arrival_spread_s"],
        "formation_error_max_m": report["formation_error_m"]["max"],
        "formation_error_rms_m": report["formation_error_m"]["rms"],
        "min_separation_m": report["min_separation_m"]["value"],
        "min_obstacle_clearance_m": report["min_obstacle_clearance_m"],
        "tracking_error_max_m": max(track) if track else None,
    }
    for name in CHECK_NAMES:
        c = report["checks"].get(name)
        row[f"{name}_pass"] = "" if c is None else bool(c["pass"])
    return row


def run_one(spec: CampaignSpec, i: int) -> dict[str, Any]:
    """The table row of run i (see the module docstring); never raises for a failed run."""
    t0, c0 = time.perf_counter(), time.process_time()
    row: dict[str, Any] = {"run": int(i), "seed": spec.seed, "status": "error", "pass": False,
                           "error": "", "plan_status": "", "failed": ""}
    try:
        row.update(draw(spec.dispersions, spec.scenario, spec.seed, i).row())
        out = fly_run(spec, i)
        if isinstance(out, tuple):
            _, plan, wall = out
            row.update(status="not_flown", plan_status=plan.status, plan_objective=plan.objective,
                       error=f"the planner did not converge (status {plan.status!r}): not flown")
            row.update({f"wall_{k}": v for k, v in wall.items()})
        else:
            row.update(status="flown", plan_status=out.plan.status, plan_objective=out.plan.objective,
                       **{"pass": bool(out.report["pass"]), "failed": " ".join(out.report["failed"])})
            row.update(_figures(out.report))
            row.update({f"wall_{k}": v for k, v in out.wall.items()})
    except Exception as exc:  # recorded with the run, never lost
        tb = traceback.format_exception(type(exc), exc, exc.__traceback__, limit=-3)
        row.update(status="error", error=f"{type(exc).__name__}: {exc}",
                   traceback="".join(tb)[-2000:])
    row["wall_run_s"] = time.perf_counter() - t0
    row["cpu_run_s"] = time.process_time() - c0  # CPU time of the worker: what a free core needs
    row["worker"] = f"{os.uname().nodename}:{os.getpid()}"
    return row


def write_run_folder(spec: CampaignSpec, i: int, out: Path) -> tuple[dict[str, Any], RunOutcome | None]:
    """Run i again with the full outputs of `rendezvous fly` in `out` (replaced whole at the end);
    returns its figures and its outcome (None when not flown)."""
    import shutil

    from rendezvous.infra.output import write_json

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        dr = draw(spec.dispersions, spec.scenario, spec.seed, i)
        write_json(tmp / "draw.json", {"run": i, "seed": spec.seed, **dr.row()})
        res = fly_run(spec, i, fly_out=tmp / "fly" if spec.mavlink else None)
        if isinstance(res, tuple):
            from rendezvous.workflows.plan import write_plan_outputs

            write_plan_outputs(res[1], tmp)
            row = {"run": i, "status": "not_flown", "plan_status": res[1].status}
            outcome = None
        else:
            outcome = res
            if spec.mavlink:
                for entry in (tmp / "fly").iterdir():
                    os.replace(entry, tmp / entry.name)
                (tmp / "fly").rmdir()
            else:
                _write_fly_outputs(res, tmp)
            row = {"run": i, "status": "flown", "pass": bool(res.report["pass"]), **_figures(res.report)}
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return row, outcome


def _write_fly_outputs(res: RunOutcome, out: Path) -> None:
    from rendezvous.infra.output import write_json
    from rendezvous.plots.flight import plot_flight_report
    from rendezvous.sim.report import planned_track
    from rendezvous.workflows.export import write_missions
    from rendezvous.workflows.fly import MISSION_FORMAT
    from rendezvous.workflows.plan import write_plan_outputs

    write_plan_outputs(res.plan, out)
    write_missions(res.plan, res.missions, out / "missions", MISSION_FORMAT)
    res.log.write_csv(out / "flight.csv")
    plot_flight_report(res.plan, res.log, res.report, out / "flight.png",
                       planned_track(res.plan, PLANNED_DT))
    write_json(out / "report.json", res.report)


def badness(row: dict[str, Any], limits: dict[str, float]) -> float:
    """How bad a flown run is, in limits (1 = at a limit): the worst of its checked figures."""
    worst = -math.inf
    for name, (way, check) in FIGURES.items():
        v = row.get(name)
        if check is None or check not in limits or v is None or v == "":
            continue
        lim = limits[check]
        v = float(v)
        if way == "max":
            worst = max(worst, v / lim if lim > 0 else v)
        else:
            scale = lim if lim > 0 else 100.0
            worst = max(worst, 1.0 + (lim - v) / scale)
    return worst
