"""One dispersed flight in the in-process fleet (no MAVLink), and its report with a UAV lost.

`fly_dispersed(flown, missions, knobs)` builds the fleet of the flown scenario (its dispersed
initial states, wind, turbulence and seed) with the airframe variations and noisy sensors of
`FlightKnobs`, hands every vehicle its mission the way the endpoint would (mission accepted,
MISSION_START), and flies as fast as possible until every UAV has passed its rendezvous item and
`verify.margin_after` s more (or `verify.timeout` s later), exactly as `rendezvous fly` stops.
A lost UAV is commanded out of its mission at its time (it stops reporting: it is out of the
formation) and `lost_uav_report` judges the others: arrival spread, formation error and
"reached" over the survivors; separation over the survivors for the whole flight and with the
lost UAV until it was lost.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

from rendezvous.planner.plan_io import Plan
from rendezvous.planner.scenario import Scenario
from rendezvous.sim.fleet import Fleet, FleetOptions
from rendezvous.sim.flightlog import FlightLog
from rendezvous.sim.report import flight_report, min_separation
from rendezvous.sim.variation import NoisySensors, airframe_prepare


@dataclass(frozen=True)
class FlightKnobs:
    airframe: dict[int, tuple[float, float, float]] = field(default_factory=dict)  # index -> shares
    sensor_position: float = 0.0  # m
    sensor_airspeed: float = 0.0  # m/s
    sensor_time_constant: float = 2.0  # s
    sensor_seeds: dict[int, int] = field(default_factory=dict)  # index -> seed
    lost_uav: int | None = None
    lost_at: float | None = None  # s after the start


@dataclass
class DispersedFlight:
    log: FlightLog
    reason: str  # "finished" or "until" (timeout)
    steps: int


def fly_dispersed(flown: Scenario, missions: dict[int, Any], knobs: FlightKnobs,
                  max_wall: float | None = 600.0) -> DispersedFlight:
    ver = flown.verify
    finish_after = flown.rendezvous_time + ver.margin_after
    reached = tuple((u, m.rendezvous_seq) for u, m in missions.items() if u != knobs.lost_uav)
    prepare = airframe_prepare(knobs.airframe) if any(any(v) for v in knobs.airframe.values()) else None
    options = FleetOptions(mavlink=False, speed=None, duration=finish_after + ver.timeout,
                           finish_after=finish_after, finish_reached=reached, prepare=prepare,
                           max_wall=max_wall)
    with Fleet(flown, options) as fleet:
        if knobs.sensor_position > 0.0 or knobs.sensor_airspeed > 0.0:
            for k, v in enumerate(fleet.vehicles):
                v.autopilot = NoisySensors(v.autopilot, fleet.dt, knobs.sensor_position,
                                           knobs.sensor_airspeed, knobs.sensor_time_constant,
                                           knobs.sensor_seeds.get(k, k))
        for v in fleet.vehicles:
            v.on_mission_changed(0, missions[v.uav_id].items, 0.0)
            if v.on_mission_start(0, 0, 0.0) != 0:
                raise RuntimeError(f"UAV {v.uav_id} refused its mission start")
        reason = "until"
        if knobs.lost_uav is not None and knobs.lost_at is not None:
            reason = fleet.run(until=knobs.lost_at)
            if reason == "until":
                lost = fleet.vehicles[flown.uav_index(knobs.lost_uav)]
                lost.on_set_mode("LOITER", fleet.t)
                reason = fleet.run()
        else:
            reason = fleet.run()
        if reason == "wall":
            raise RuntimeError(f"the flight did not end within {max_wall:g} s of wall time")
        return DispersedFlight(fleet.flight_log(), reason, fleet.steps)


def _without(log: FlightLog, uav: int) -> FlightLog:
    keep = [k for k, u in enumerate(log.uavs) if u != uav]
    col = log.fields.index("uav")
    return replace(log, uavs=tuple(log.uavs[k] for k in keep), positions=log.positions[:, keep, :],
                   samples=log.samples[log.samples[:, col] != uav],
                   reached={u: r for u, r in log.reached.items() if u != uav})


def lost_uav_report(plan: Plan, log: FlightLog, lost_uav: int, lost_at: float,
                    rendezvous_seqs: dict[int, int], **kwargs: Any) -> dict[str, Any]:
    """`flight_report` of the survivors, its separation also over the lost UAV until its loss."""
    keep = [tr for tr in plan.trajectories if tr.id != lost_uav]
    sub = replace(plan, trajectories=keep)
    seqs = {u: s for u, s in rendezvous_seqs.items() if u != lost_uav}
    report = flight_report(sub, _without(log, lost_uav), rendezvous_seqs=seqs, **kwargs)
    before = log.t <= lost_at + 1e-9
    order = [log.uavs.index(tr.id) for tr in plan.trajectories]
    sep, i, j, t = min_separation(log.t[before], log.positions[before][:, order, :])
    ms = report["min_separation_m"]
    if ms["value"] is None or (math.isfinite(sep) and sep < ms["value"]):
        ids = [tr.id for tr in plan.trajectories]
        report["min_separation_m"] = {"value": sep, "uavs": [ids[i], ids[j]], "t_s": t}
        c = report["checks"]["separation"]
        report["checks"]["separation"] = {"value": sep, "limit": c["limit"], "pass": bool(sep >= c["limit"])}
        report["failed"] = [n for n, c in report["checks"].items() if not c["pass"]]
        report["pass"] = not report["failed"]
    report["lost_uav"] = {"uav": lost_uav, "t_s": lost_at}
    return report
