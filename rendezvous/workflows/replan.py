"""The in-flight replanning loop on the in-process SITL fleet: estimate the wind, replan the rest,
hand over the changed missions, report every replan.

`fly_replanning(scenario, out, options)`:
1. plans the scenario in the wind it states (`rendezvous.planner.hierarchy.plan`) and builds every
   UAV's timed mission (`rendezvous.mav.missions.build`);
2. builds the lockstep fleet in-process (`rendezvous.sim.fleet.Fleet`, MAVLink endpoints on
   127.0.0.1) in the air of the flight (`options.wind`, optionally stepping to `options.wind_step`
   at a time: air the planner does not know), and starts every mission at t = 0;
3. reads every vehicle's telemetry over MAVLink (`rendezvous.mav.gcs.telemetry.TelemetryTap`) into
   the fleet wind estimator (`rendezvous.mav.gcs.wind`), and every `check_every` seconds decides
   whether to replan (`decide`): when the estimate is certain enough and differs from the wind the
   current plan assumes by more than `wind_change`, or when the current plan flown in the estimated
   wind is predicted to miss the formation or the separation (`predict_miss`). The estimate must
   have settled first (`settled`), except right after a step of the air the estimator detected:
   then it is made of samples of the new air only, and counts once they span `fresh_span` s;
4. a replan (`rendezvous.planner.replan.replan`) starts from the states measured from the same
   telemetry (position, ground velocity less the wind, airspeed), takes effect at the first plan
   node at least `latency` s later; the simulated clock runs on to that node, and each vehicle
   whose trajectory changed gets its new mission there (`handover`): by default over MAVLink
   (`mavlink_handover`: the upload client used for real autopilots uploads and verifies every
   new mission while the vehicles fly AUTO, the fleet serviced with its clock stopped, then
   sets the current item to the item of the hand-over node with DO_SET_MISSION_CURRENT, because
   a vehicle given a mission in AUTO carries on from its current item number, as ArduPlane does),
   or
   in-process through the vehicle's Python API (`hand_over`). A vehicle that does not take its
   new mission (`refuse` lists such vehicles, for tests) keeps its old one; the others keep their
   new ones if the mixed plan still holds the separation at its nodes, and otherwise go back to
   their old missions from the same node (the old plan was separated): `handover_outcome`, which
   the live loop (`rendezvous.workflows.live_replan`) shares. Recorded in the replan's entry. A
   "partial" replan (safe, formation short) is flown when it misses the formation by less than
   `partial_gain` times what the current plan is predicted to (a plan made before a detected
   step of the air: at least `predict_formation`; `take_partial`), and is replanned again
   `min_interval` later.
5. flies to the rendezvous time plus `verify.margin_after`, and writes report.json (the flight
   report of `rendezvous.sim.report` against the plan as last replanned, plus `replans`: time,
   trigger, wind estimate, objective, solve time, vehicles updated), flight.csv, flight.png and
   replans.png (wind estimate and replans against time).
With `enabled=False` the same loop flies without replanning (the baseline, in the same run).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rendezvous.planner.plan_io import Plan
from rendezvous.planner.scenario import Scenario

TELEMETRY_RATES = {"GLOBAL_POSITION_INT": 4.0, "ATTITUDE": 4.0, "VFR_HUD": 4.0, "HEARTBEAT": 1.0,
                   "SYS_STATUS": 0.2, "MISSION_CURRENT": 1.0, "HOME_POSITION": 0.2}


@dataclass(frozen=True)
class ReplanLoopOptions:
    enabled: bool = True
    wind: tuple[float, float] | None = None  # the flight's air (north, east m/s); None: [sim] wind
    wind_step: tuple[float, tuple[float, float]] | None = None  # (t, wind): the air changes at t
    first_after: float = 5.0  # s of telemetry before the first replan
    min_interval: float = 8.0  # s between replans
    check_every: float = 1.0  # s between decisions
    wind_window: float = 6.0  # s of telemetry per vehicle in the wind estimate
    wind_change: float = 1.0  # m/s between the estimate and the plan's wind that triggers
    sigma_max: float = 0.5  # m/s: a less certain estimate waits
    settle: tuple[float, float] = (2.0, 0.3)  # (s, m/s): the estimate must have moved less than
    # this over that long (a wind that is still changing is replanned for once it has settled)
    # s of samples of the new air the estimate needs after a step the estimator detected (it
    # then counts as settled: see `settled`)
    fresh_span: float = 1.0
    predict_formation: float = 15.0  # m: predicted formation error that triggers
    # m below the separation R that a predicted separation must be to trigger (the prediction
    # holds today's deviations to the end: a metre short is within what it cannot tell)
    separation_slack: float = 2.0
    latency: float = 1.0  # s from the measurement to the hand-over (at least)
    max_replans: int = 4
    # a "partial" replan (safe, formation short) is flown when its formation error is below
    # this times the one the current plan is predicted to end with
    partial_gain: float = 0.5
    refuse: tuple[int, ...] = ()  # UAVs that do not take a new mission (tests)
    # how new missions reach the vehicles: "mavlink" (uploaded and verified by the upload client
    # while they fly AUTO, then DO_SET_MISSION_CURRENT to the item of the hand-over node) or "in-process"
    # (the vehicle's Python API)
    handover: str = "mavlink"
    replan_options: Any = None  # rendezvous.planner.replan.ReplanOptions
    pictures: bool = True
    quiet: bool = True

    def __post_init__(self) -> None:
        if self.handover not in HANDOVERS:
            raise ValueError(f"handover must be one of {', '.join(HANDOVERS)}, not "
                             f"{self.handover!r}")


HANDOVERS = ("mavlink", "in-process")


@dataclass
class ReplanFlight:
    out: Path
    plan: Plan  # the first plan
    final_plan: Plan  # the plan as last replanned (the whole flight)
    report: dict[str, Any]
    log: Any
    replans: list[dict[str, Any]] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return bool(self.report["pass"])


def _say(o: ReplanLoopOptions, text: str) -> None:
    if not o.quiet:
        import sys

        print(text, file=sys.stderr, flush=True)


def air_state(position: tuple[float, float, float], ground: tuple[float, float, float],
              wind: tuple[float, float], airspeed: float | None = None) -> np.ndarray:
    """The plan state (x, y, h, V, chi, gamma) of a vehicle at `position` moving at `ground`
    (north, east, up m/s) in air moving at `wind`: V the speed relative to the air (or the
    reported `airspeed`), chi and gamma of the air-relative velocity."""
    vn, ve, vu = ground
    an, ae = vn - wind[0], ve - wind[1]
    v = math.sqrt(an * an + ae * ae + vu * vu) if airspeed is None else airspeed
    return np.array([*position, v, math.atan2(ae, an), math.asin(max(-1.0, min(1.0, vu / max(v, 1.0))))])


class _Telemetry:
    """The latest position report of every vehicle, as local states, plus the wind estimator."""

    def __init__(self, frame: Any, estimator: Any) -> None:
        self.frame = frame
        self.estimator = estimator
        self.gpi: dict[int, Any] = {}
        self.hud: dict[int, Any] = {}

    def __call__(self, uav: int, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "GLOBAL_POSITION_INT":
            self.gpi[uav] = msg
        elif kind == "VFR_HUD":
            self.hud[uav] = msg
        self.estimator.observe(uav, msg)

    def states(self, wind: tuple[float, float]) -> tuple[float, dict[int, np.ndarray]]:
        """(time of the oldest report, UAV id -> (x, y, h, V, chi, gamma) air-relative)."""
        out, times = {}, []
        for u, m in self.gpi.items():
            x, y, h = self.frame.to_local(m.lat / 1e7, m.lon / 1e7, m.alt / 1000.0)
            hud = self.hud.get(u)
            out[u] = air_state((x, y, h), (m.vx / 100.0, m.vy / 100.0, -m.vz / 100.0), wind,
                               float(hud.airspeed) if hud is not None and hud.airspeed > 1.0 else None)
            times.append(m.time_boot_ms / 1000.0)
        return (min(times) if times else 0.0), out


def predict_miss(plan: Plan, t: float, states: dict[int, np.ndarray]) -> tuple[float, float]:
    """(formation error m, minimum separation m) the current plan is heading for, from how far
    each UAV is from it now: the deviations, less their common part (which moves the formation
    as a whole), kept to the end, and the planned distances of every pair at the remaining nodes
    less the two UAVs' relative deviation (the tracking autopilot holds a deviation, it does not
    grow it open loop)."""
    from rendezvous.sim.report import pair_distances

    ids = [tr.id for tr in plan.trajectories]
    tn = plan.trajectories[0].t
    planned_now = np.array([[np.interp(t, tn, plan.trajectory(i).states[:, c]) for c in range(3)]
                            for i in ids])
    dev = np.array([states[i][:3] for i in ids]) - planned_now
    form = float(np.max(np.linalg.norm(dev - dev.mean(axis=0), axis=1)))
    k = int(np.searchsorted(tn, t))
    if len(ids) < 2 or k >= len(tn):
        return form, math.inf
    p = np.moveaxis(np.array([plan.trajectory(i).states[k:, :3] for i in ids]), 0, 1)  # (M, N, 3)
    d, ii, jj = pair_distances(p)
    rel = np.linalg.norm(dev[ii] - dev[jj], axis=1)
    return form, float(np.min(d - rel[None, :]))


def changed_uavs(old: Plan, new: Plan, k0: int, tol: float = 1.0) -> list[int]:
    """The UAVs whose trajectory from node k0 on moved by more than `tol` m (their missions change)."""
    out = []
    for tr in new.trajectories:
        a = old.trajectory(tr.id).states[k0:, :3]
        if float(np.max(np.linalg.norm(a - tr.states[k0:, :3], axis=1))) > tol:
            out.append(tr.id)
    return out


def node_separation(plan: Plan, k0: int) -> float:
    """Smallest distance between two UAVs at the plan's nodes from k0 on (inf for one UAV)."""
    from rendezvous.sim.report import min_separation

    p = np.moveaxis(np.array([tr.states[k0:, :3] for tr in plan.trajectories]), 0, 1)
    return min_separation(np.arange(p.shape[0], dtype=float), p)[0]


def mixed_plan(old: Plan, new: Plan, keep: list[int]) -> Plan:
    """`new`, except the trajectories of the UAVs in `keep`, which stay `old`'s."""
    if not keep:
        return new
    trs = [old.trajectory(tr.id) if tr.id in keep else tr for tr in new.trajectories]
    return Plan(scenario=new.scenario, status=new.status, objective=new.objective, trajectories=trs,
                iterations=new.iterations, timing=new.timing, info=new.info)


@dataclass
class HandoverOutcome:
    """What a hand-over left the changed UAVs flying (`handover_outcome`)."""

    taken: list[int]  # flying their new missions
    refused: list[int]  # on their old missions: they did not take the new one
    reverted: list[int]  # took the new one, given the old one back (the mixed plan not separated)
    plan: Plan | None  # the plan flown from now on (the refused and reverted UAVs' old
    # trajectories); None: unchanged
    separation: float  # m: the mixed plan's smallest distance at its nodes from the hand-over node

    @property
    def on_old(self) -> list[int]:
        """The changed UAVs flying their old trajectories."""
        return self.refused + self.reverted


def handover_outcome(old: Plan, new: Plan, k_start: int, ok: dict[int, bool], separation: float,
                     restore: Callable[[list[int]], dict[int, str]],
                     record: dict[str, Any],
                     holds_new: Callable[[int], bool] | None = None) -> HandoverOutcome:
    """The outcome of a hand-over of `new` (from node `k_start` on) to the UAVs in `ok` (UAV id ->
    whether it took its new mission), the others flying `old`, and the missions given back.

    A UAV that did not take its new mission flies its old one: `restore(uavs)` is asked to give
    it back to those that need it and answers UAV id -> "" or what went wrong. The others keep
    their new ones if the mixed plan (`mixed_plan`: the refusing UAVs on `old`) keeps
    `separation` at its nodes from `k_start` on; otherwise they are given their old ones back too
    (the old plan was separated). A UAV whose old mission cannot be given back while it holds its
    new one (`holds_new(uav)`; None: every one whose give-back went wrong) flies the new one, and
    the plan flown says so. `record` (a replan's report entry) gets vehicles_refused,
    mixed_separation_m, vehicles_updated, vehicles_reverted (when the others were sent back),
    restore_errors (when any) and flown_separation_m (when the plan flown is not the mixed plan
    judged: some UAV was sent back or kept its new mission against the rule)."""

    def give_back(uavs: list[int]) -> list[int]:
        """The UAVs of `uavs` whose old mission could not be given back (they fly the new one)."""
        failed = {u: e for u, e in restore(uavs).items() if e} if uavs else {}
        if failed:
            record.setdefault("restore_errors", {}).update({str(u): e for u, e in failed.items()})
        return [u for u in uavs if u in failed and (holds_new is None or holds_new(u))]

    taken = [u for u, y in ok.items() if y]
    stuck = give_back([u for u, y in ok.items() if not y])  # refused, and still on the new one
    refused = [u for u, y in ok.items() if not y and u not in stuck]
    mixed = mixed_plan(old, new, refused)
    sep = node_separation(mixed, k_start)
    record.update(vehicles_refused=refused, mixed_separation_m=sep)
    reverted: list[int] | None = None  # None: the others were not sent back
    if refused and sep < separation:
        kept = give_back(taken)
        reverted = [u for u in taken if u not in kept]
    flying = [u for u in ok if u not in refused and u not in (reverted or [])]
    record["vehicles_updated"] = flying
    if reverted is not None:
        record["vehicles_reverted"] = reverted
    if not flying:  # every changed UAV flies its old mission: nothing of the replan is flown
        return HandoverOutcome(taken=[], refused=refused, reverted=reverted or [], plan=None,
                               separation=sep)
    if reverted:
        mixed = mixed_plan(old, new, refused + reverted)
        sep = node_separation(mixed, k_start)
    if reverted is not None or stuck:
        record["flown_separation_m"] = sep  # what the vehicles fly now
    return HandoverOutcome(taken=flying, refused=refused, reverted=reverted or [], plan=mixed,
                           separation=sep)


def shifted_plan(plan: Plan, t_start: float, like: Plan) -> Plan:
    """`plan`'s trajectories from t_start on, on `like`'s time axis (which starts there)."""
    from rendezvous.planner.plan_io import Trajectory

    trs = []
    for tr in plan.trajectories:
        k = int(np.searchsorted(tr.t, t_start - 1e-9))
        trs.append(Trajectory(id=tr.id, point=tr.point, t=tr.t[k:] - t_start,
                              states=tr.states[k:].copy(), controls=tr.controls[k:].copy()))
    return Plan(scenario=like.scenario, status=plan.status, objective=plan.objective, trajectories=trs)


def handover_segment(flown: Plan, r: Any, keep: list[int]) -> tuple[float, Plan]:
    """(t_start, plan) of a hand-over of replan `r` for the planned track (`segments_track`):
    `flown` (the plan flown from then on) from `r.t_start`, on the replan's time axis, the UAVs of
    `keep` on their old trajectories."""
    return r.t_start, mixed_plan(shifted_plan(flown, r.t_start, r.sub), r.sub, keep)


def segments_track(plans: list[tuple[float, Plan]], dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The planned continuous trajectories of a replanned flight: each plan's re-integrated track
    (`rendezvous.sim.report.planned_track` of its remaining part) from its start time on."""
    from rendezvous.sim.report import planned_track

    t_all, s_all = planned_track(plans[0][1], dt)
    for t_start, sub in plans[1:]:
        t_sub, s_sub = planned_track(sub, dt)
        t_sub = t_sub + t_start
        keep = t_all < t_start - 1e-9
        t_all = np.concatenate([t_all[keep], t_sub])
        s_all = np.concatenate([s_all[:, keep], s_sub], axis=1)
    return t_all, s_all


def fly_replanning(scenario: Scenario, out: str | Path, options: ReplanLoopOptions | None = None,
                   plan: Plan | None = None) -> ReplanFlight:
    """Plan, fly in-process with the replanning loop, report into `out` (see the module docstring)."""
    from rendezvous.infra.output import write_json
    from rendezvous.mav.gcs.telemetry_tap import TelemetryTap
    from rendezvous.mav.gcs.wind import FleetWindEstimator, WindOptions
    from rendezvous.mav.missions.build import build_missions
    from rendezvous.planner.hierarchy import plan as make_plan
    from rendezvous.planner.replan import ReplanOptions, replan
    from rendezvous.sim.fleet import Fleet, FleetOptions
    from rendezvous.sim.localframe import LocalFrame
    from rendezvous.sim.report import flight_report

    o = options or ReplanLoopOptions()
    ropts = o.replan_options or ReplanOptions(latency=o.latency)
    out = Path(out)
    t_wall = time.perf_counter()
    first = plan or make_plan(scenario)
    current = first
    missions = build_missions(first)
    tf = scenario.rendezvous_time
    end = tf + scenario.verify.margin_after
    wind0 = o.wind if o.wind is not None else scenario.flight_wind
    fopts = FleetOptions(base_port=0, speed=None, wind=wind0, rates=TELEMETRY_RATES)
    replans: list[dict[str, Any]] = []
    estimates: list[tuple[float, float, float, float]] = []  # t, north, east, sigma
    segments: list[tuple[float, Plan]] = [(0.0, first)]
    last_switch: dict[int, float] = {}
    seqs = {u: m.rendezvous_seq for u, m in missions.items()}
    active = {u: (m, 0.0) for u, m in missions.items()}  # each UAV's mission and its time offset
    estimator = FleetWindEstimator(WindOptions(window=o.wind_window))
    frame = LocalFrame(scenario.origin.lat, scenario.origin.lon, scenario.origin.alt)
    tele = _Telemetry(frame, estimator)
    with Fleet(scenario, fopts) as fleet:
        by_id = {v.uav_id: v for v in fleet.vehicles}
        for v in fleet.vehicles:
            v.on_mission_changed(0, missions[v.uav_id].items, 0.0)
            if v.on_mission_start(0, 0, 0.0) != 0:
                raise RuntimeError(f"UAV {v.uav_id} refused its mission at t = 0")
        with TelemetryTap([(u, c) for u, c, _ in fleet.connections]) as tap:
            deadline = time.monotonic() + 10.0
            while not tap.poll(tele) and time.monotonic() < deadline:  # the first datagrams
                fleet.service()
                fleet.wait_sockets(0.01)
            stepped = False
            next_check = o.check_every
            last_replan = -math.inf
            pending: tuple[Any, dict[int, Any], list[int], dict[str, Any]] | None = None
            partial_flown = False  # the plan flown is a partial replan (formation short)
            # the estimator's last detected step of the air, and when the loop first saw it
            step: tuple[float, float] | None = None  # (when it happened, when it was seen)
            steps_seen: list[tuple[float, float]] = []
            plan_after_step = False  # the plan flown was made after the last detected step
            while fleet.t < end - 1e-9:
                fleet.step()
                if o.wind_step is not None and not stepped and fleet.t >= o.wind_step[0] - 1e-9:
                    for v in fleet.vehicles:
                        v.aircraft.set_wind(o.wind_step[1])
                    stepped = True
                if fleet.steps % 5 == 0:
                    tap.poll(tele)
                if pending is not None and fleet.t >= pending[0].t_start - 1e-9:
                    r, new_missions, changed, record = pending

                    holds_new: set[int] = set()  # the vehicles holding their new mission

                    def give(missions: dict[int, tuple[list[Any], int]], new: bool,
                             holds_new: set[int] = holds_new) -> dict[int, str]:
                        """Each UAV its (items, first seq): UAV id -> "" or what went wrong. A
                        vehicle of ours holds what it was given, refused or not; over MAVLink
                        what verified."""
                        if o.handover == "mavlink":
                            verified: set[int] = set()
                            errors = mavlink_handover(fleet, missions, verified=verified)
                        else:
                            errors = {u: ("" if hand_over(by_id[u], items, seq, fleet.t) == 0
                                          else "the vehicle refused "
                                          + ("its new mission" if new else "its old mission"))
                                      for u, (items, seq) in missions.items()}
                            verified = set(missions)
                        if new:
                            holds_new.update(verified)
                        else:
                            holds_new.difference_update(verified)
                        return errors

                    def restore(uavs: list[int]) -> dict[int, str]:
                        """These UAVs back on their old missions, from the node of this moment:
                        UAV id -> "" or what went wrong."""
                        back = {}
                        for u in uavs:
                            m, t_off = active[u]
                            back[u] = (m.items, next(w.seq for w in m.planned if w.node is not None
                                                     and abs(w.t + t_off - fleet.t) < 1e-6))
                        return give(back, False) if back else {}

                    offered = [u for u in changed if u not in o.refuse]
                    t_h = time.perf_counter()
                    errors = give({u: (new_missions[u].items, first_seq(new_missions[u]))
                                   for u in offered}, True)
                    if o.handover == "mavlink":
                        record["handover_wall_s"] = time.perf_counter() - t_h
                        record["handover_errors"] = {str(u): e for u, e in errors.items() if e}
                    ok = {u: not errors[u] for u in offered}
                    ok = {u: ok.get(u, False) for u in changed}  # those of `o.refuse` never offered
                    record["switched_at_s"] = fleet.t
                    # the vehicles that refused, and (the mixed plan not separated) the others,
                    # back on their old missions from this node; the refusing ones of `o.refuse`
                    # were never given the new one
                    outcome = handover_outcome(
                        current, r.plan, r.k_start, ok, scenario.separation,
                        lambda uavs: restore([u for u in uavs if u not in o.refuse]), record,
                        holds_new=holds_new.__contains__)
                    if outcome.plan is not None:
                        for u in outcome.taken:
                            last_switch[u] = fleet.t
                            seqs[u] = new_missions[u].rendezvous_seq
                            active[u] = (new_missions[u], r.t_start)
                        # the refusing vehicles fly their old missions: the plan flown mixes them
                        current = outcome.plan
                        partial_flown = r.partial
                        plan_after_step = step is not None
                        segments.append(handover_segment(current, r, outcome.on_old))
                    pending = None
                if fleet.t < next_check - 1e-9:
                    continue
                next_check += o.check_every
                est = estimator.estimate()
                if est is not None:
                    estimates.append((fleet.t, est.north, est.east, est.sigma))
                    if est.changed_at is not None and (step is None or est.changed_at != step[0]):
                        step, plan_after_step = (est.changed_at, fleet.t), False
                        steps_seen.append(step)
                if not o.enabled or pending is not None or est is None or len(replans) >= o.max_replans:
                    continue
                if not settled(o, estimates, step):
                    continue
                trigger = decide(o, fleet.t, last_replan, est, current, tele, partial_flown)
                if trigger is None:
                    continue
                t_meas, states = tele.states(est.vector)
                r = replan(current, t_meas, states, est.vector, ropts)
                last_replan = fleet.t
                record = {"t_s": fleet.t, "trigger": trigger, "wind_estimate": est.to_json(),
                          **r.summary(), "vehicles_updated": [], "vehicles_refused": []}
                replans.append(record)
                _say(o, f"t = {fleet.t:.1f} s: replan ({trigger}): {r.status}, "
                        f"{r.solve_time:.2f} s wall, {r.cpu_time:.2f} s CPU")
                if not accept_replan(o, r, current, t_meas, states,
                                     step is not None and not plan_after_step, record):
                    continue
                new_missions = build_missions(r.sub)
                changed = changed_uavs(current, r.plan, r.k_start)
                record["vehicles_changed"] = changed
                pending = (r, new_missions, changed, record)
        log = fleet.flight_log()
    keep_reached_after(log, last_switch)  # the rendezvous item of each UAV's last mission
    planned = segments_track(segments, 1.0 / log.rate)
    flight = {"airframe": scenario.sim.airframe, "wind_mps": list(wind0),
              "wind_step": ([o.wind_step[0], list(o.wind_step[1])] if o.wind_step else None),
              "planned_wind_mps": list(first.scenario.wind), "replanning": o.enabled,
              "mission_handover": ("MAVLink upload + DO_SET_MISSION_CURRENT" if o.handover == "mavlink"
                                   else "in-process (on_mission_changed + on_mission_start)")}
    report = flight_report(current, log, scenario.verify, scenario.separation, seqs,
                           {"total_s": time.perf_counter() - t_wall}, flight, planned)
    report["replans"] = replans
    report["wind_steps"] = [{"t_s": t, "seen_s": seen} for t, seen in steps_seen]
    report["wind_estimates"] = wind_estimates_json(estimates)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "report.json", report)
    log.write_csv(out / "flight.csv")
    if o.pictures:
        from rendezvous.plots.flight import plot_flight_report
        from rendezvous.plots.replan import plot_replans

        plot_flight_report(current, log, report, out / "flight.png", planned)
        plot_replans(report, out / "replans.png")
    return ReplanFlight(out=out, plan=first, final_plan=current, report=report, log=log,
                        replans=replans)


def first_seq(mission: Any) -> int:
    """The NAV item of a mission at its first plan node (where a handed-over mission starts)."""
    return next(w.seq for w in mission.planned if w.node is not None)


def hand_over(vehicle: Any, items: list[Any], seq: int, now: float) -> int:
    """Give a flying vehicle `items` and start them at item `seq` (its time is now); the MAV_RESULT.

    A vehicle flying AUTO carries on with a new mission from its current item number (as
    ArduPlane does), which in another mission is another time: the start at `seq` sets the
    clock of the new mission."""
    vehicle.on_mission_changed(0, items, now)
    return int(vehicle.on_mission_start(seq, seq, now))


def mavlink_handover(fleet: Any, missions: dict[int, tuple[list[Any], int]],
                     timeout: float = 20.0, verified: set[int] | None = None) -> dict[int, str]:
    """Upload each UAV's (items, first seq) over MAVLink with the upload client used for real
    autopilots (verified by download), and switch each to its item at once
    (`rendezvous.mav.gcs.upload.UploadJob.switch_to`: DO_SET_MISSION_CURRENT, which ArduPlane
    obeys in AUTO too); the fleet's endpoints are serviced meanwhile and its clock stands still
    (lockstep). UAV id -> "" when taken, else what went wrong; the UAVs whose upload verified
    (switched or not) are added to `verified`."""
    import threading

    from rendezvous.mav.gcs.upload import Missions, UploadJob, upload_all
    from rendezvous.mav.gcs.vehicles import Vehicle
    from rendezvous.mav.links import parse_link

    conns = {u: (c, sid) for u, c, sid in fleet.connections}
    vehicles = {u: Vehicle(uav=u, connection=conns[u][0], link=parse_link(conns[u][0]),
                           system_id=conns[u][1]) for u in missions}
    jobs = [UploadJob(vehicles[u], lambda autopilot, items=items: Missions(list(items)), switch_to=seq)
            for u, (items, seq) in missions.items()]
    out = {u: "upload did not finish" for u in missions}

    def work() -> None:
        for r in upload_all(jobs, attempts=2):
            out[r.uav] = "" if r.ok else f"{r.stage}: {r.error}"
            if r.verified and verified is not None:
                verified.add(r.uav)

    worker = threading.Thread(target=work, name="replan hand-over", daemon=True)
    worker.start()
    deadline = time.monotonic() + timeout
    while worker.is_alive() and time.monotonic() < deadline:
        fleet.service()
        fleet.wait_sockets(0.002)
    return dict(out)


def settled(o: ReplanLoopOptions, estimates: list[tuple[float, float, float, float]],
            step: tuple[float, float] | None = None) -> bool:
    """Whether the wind estimate has moved less than `o.settle[1]` over the last `o.settle[0]` s.

    `step` (s, s): when the estimator's last detected step of the air happened and when the loop
    first saw it (the estimator then dropped its samples from before the step). The estimates
    from before it was seen do not count, and until `o.settle[0]` s after that the estimate
    counts as settled once its samples of the new air span `o.fresh_span` s (the vehicles'
    sideslip in the first moments after a step is not wind): waiting for it to settle would
    hand the replan over seconds later."""
    span, tol = o.settle
    if not estimates:
        return False
    t_now, n_now, e_now, _ = estimates[-1]
    start = estimates[0][0]
    if step is not None and step[1] > start:
        t_change, start = step
        if t_now - start < span - 1e-9:
            return t_now - t_change >= o.fresh_span - 1e-9
    if t_now - start < span - 1e-9:
        return False
    recent = [(n, e) for t, n, e, _ in estimates if t >= max(t_now - span, start) - 1e-9]
    return max(math.hypot(n - n_now, e - e_now) for n, e in recent) <= tol


def take_partial(o: ReplanLoopOptions, formation: float, predicted: float,
                 before_step: bool = False) -> bool:
    """Whether a partial replan (safe, `formation` m short) is flown instead of the plan being
    flown, predicted to end `predicted` m off (`predict_miss`): when it misses by less than
    `o.partial_gain` times that. `before_step`: the plan being flown was made before the last
    step of the air the estimator detected; it has not had the time to deviate, so its
    deviations do not tell its miss: the loop's own trigger level (`o.predict_formation`) does
    when it is the larger."""
    bar = max(predicted, o.predict_formation) if before_step else predicted
    return formation < o.partial_gain * bar


def accept_replan(o: ReplanLoopOptions, r: Any, plan: Plan, t_meas: float,
                  states: dict[int, np.ndarray], before_step: bool, record: dict[str, Any]) -> bool:
    """Whether replan `r` is flown instead of `plan`: a usable one always; a partial one (safe,
    formation short) when it misses by less than the plan flown is predicted to from `states`
    (`take_partial`; the prediction and the answer go to `record`)."""
    if not r.partial:
        return bool(r.usable)
    form_now, _ = predict_miss(plan, t_meas, states)
    accept = take_partial(o, r.formation_error, form_now, before_step)
    record.update(predicted_formation_m=form_now, partial_taken=accept)
    return accept


def wind_estimates_json(estimates: list[tuple[float, float, float, float]]) -> list[dict[str, float]]:
    """report.json's `wind_estimates` from (t, north, east, sigma) rows."""
    return [{"t_s": t, "north_mps": n, "east_mps": e, "sigma_mps": s} for t, n, e, s in estimates]


def keep_reached_after(log: Any, switched: dict[int, float]) -> None:
    """Keep in `log.reached` only the events after each UAV's last mission switch (the item
    numbers before it belong to another mission)."""
    for u, t_sw in switched.items():
        log.reached[u] = [e for e in log.reached.get(u, []) if e[0] >= t_sw - 1e-9]


def decide(o: ReplanLoopOptions, t: float, last_replan: float, est: Any, plan: Plan,
           tele: _Telemetry, partial: bool = False) -> str | None:
    """Why to replan now, or None. `partial`: the plan flown is a partial replan (formation
    short), replanned again once the other conditions allow one."""
    if t < o.first_after or t - last_replan < o.min_interval or est.sigma > o.sigma_max:
        return None
    if t > plan.scenario.rendezvous_time - 4.0 * plan.scenario.step:  # too late to change much
        return None
    planned = plan.scenario.wind
    diff = math.hypot(est.north - planned[0], est.east - planned[1])
    if diff > o.wind_change:
        return f"wind {est.north:+.1f} {est.east:+.1f} m/s differs by {diff:.1f} m/s from the plan's"
    t_meas, states = tele.states(est.vector)
    if len(states) < plan.scenario.n:
        return None
    form, sep = predict_miss(plan, t_meas, states)
    if form > o.predict_formation:
        return f"predicted formation error {form:.1f} m"
    if sep < plan.scenario.separation - o.separation_slack:
        return f"predicted separation {sep:.1f} m"
    if partial:
        return "the plan flown is partial (formation short): again from here"
    return None
