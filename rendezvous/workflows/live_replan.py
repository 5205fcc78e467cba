"""In-flight replanning on a live MAVLink fleet (`rendezvous fly --live --replan`): the wind from
telemetry, the rest of the flight replanned, the changed missions handed over while the aircraft
fly AUTO.

`LiveReplanner`, driven by the live flight loop (`rendezvous.workflows.live`) beside the
supervisor, `step(now)` several times a second:
1. every vehicle's GLOBAL_POSITION_INT, ATTITUDE, VFR_HUD and WIND go to the fleet wind estimator
   (`rendezvous.mav.gcs.wind`) as they arrive (a tap on each vehicle's channel);
2. every `check_every` s of vehicle time it decides with the in-process loop's rule
   (`rendezvous.workflows.replan.settled` and `decide`: the estimate certain and settled, and
   differing from the plan's wind, or the plan flown in it predicted to miss the formation or the
   separation);
3. a replan (`rendezvous.planner.replan.replan`) runs in a worker thread, the supervisor
   commanding meanwhile: from every vehicle's last position report (extrapolated to a common
   instant, air-relative in the estimated wind), taking effect at the first plan node at least
   `latency` s of vehicle time later. On a real-time fleet the solve happens in that time: the
   latency is `wall_budget` s of ours at the vehicles' clock rate plus `margin`. With the
   supervisor on, the state at that node is the plan's there plus today's position deviation,
   flown in the new air (`supervised_states`: the supervisor holds the schedule until then);
   without it, the planner's prediction from the measured state;
4. the same worker builds the changed UAVs' missions with the first upload's options (airspeed
   band, formation leg, node simplification), each behind the unchanged part of the mission flown
   before the hand-over (`spliced`: the vehicle carries on from its current item number into the
   new part by itself), uploads and verifies them on the run's links while the aircraft fly, and
   switches a vehicle already past the splice to the NAV item of its first node still `margin` s
   ahead (`rendezvous.mav.gcs.upload.UploadJob.switch_to`: DO_SET_MISSION_CURRENT; the aircraft
   stays in AUTO). A vehicle whose upload or switch failed is given its old mission back (switched
   to its first node still ahead); the others keep their new ones if the mixed plan keeps the
   separation at its nodes, else they go back to their old ones too (the in-process loop's rule,
   `rendezvous.workflows.replan.handover_outcome`). An error part way through (after some uploads)
   is recorded in the replan's entry (`error`) and nothing more is uploaded: each vehicle is taken
   to fly the mission of its last verified upload (`vehicles_updated`: those on their new ones),
   and the plan flown mixes their new trajectories with the others' old ones;
5. back in the loop (`step`), the plan flown becomes the supervisor's reference and each UAV's
   mission the one its vehicle holds; `records` has every replan (time, trigger, wind estimate,
   objective, solve time, vehicles updated, hand-over times) for report.json, `segments` the
   plans flown from each hand-over for the report's planned track, `handovers` the plan flown
   after each hand-over and the missions it sent (`write_outputs`: `replans/` of the run's
   folder). Supervised, the replan starts from the states predicted to the hand-over node: its
   entry's `t_measured_s` is when they were measured, `states_predicted_to_s` that node's time.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from rendezvous.mav.missions.geodesy import geodetic_to_local
from rendezvous.planner.plan_io import Plan
from rendezvous.workflows.replan import air_state

LIVE_HEADROOM = 3.0  # m/s of speed headroom in a live replan (docs/arduplane.md)
LIVE_RAMP = 0.25  # m/s^2 at which the band closes in on an aircraft handed over outside it


@dataclass(frozen=True)
class LiveReplanOptions:
    # the decision rule and its thresholds: rendezvous.workflows.replan.ReplanLoopOptions (its
    # flight and hand-over fields are the in-process loop's and are not used here)
    loop: Any = None
    # trust in ArduPilot's WIND message (its EKF's estimate) against the fit from airspeed and
    # heading (docs/arduplane.md: how far each was from the SITL's wind)
    wind_message_sigma: float = 0.05  # m/s
    wall_budget: float = 2.0  # s of ours for the solve of a replan (its states are predicted to then)
    margin: float = 2.0  # s (vehicle clock) kept ahead of the switch
    # rendezvous.planner.replan.ReplanOptions (latency is set here); None: LIVE_HEADROOM and
    # LIVE_RAMP (the headroom the supervisor keeps for the autopilot's own errors once the wind
    # is known, and a band of its own for an aircraft handed over outside it)
    replan_options: Any = None


@dataclass
class _Job:
    record: dict[str, Any]
    number: int  # 1-based: its entry in `records`
    result: Any = None  # ReplanResult
    missions: dict[int, Any] = field(default_factory=dict)  # UAV id -> its new (spliced) mission
    taken: list[int] = field(default_factory=list)
    refused: list[int] = field(default_factory=list)
    reverted: list[int] = field(default_factory=list)
    plan: Plan | None = None  # the plan flown after this job (None: unchanged)
    switched: dict[int, float] = field(default_factory=dict)  # UAV id -> vehicle time of its upload
    # UAV id -> the mission the vehicle holds after this job's last verified upload to it (its new
    # one or its old one given back): what it flies, whatever happens after
    holds: dict[int, Any] = field(default_factory=dict)
    handed_over: bool = False  # uploads were made

    def holds_new(self, uav: int) -> bool:
        """The vehicle holds its new mission of this job (its last verified upload)."""
        return uav in self.holds and self.holds[uav] is self.missions.get(uav)


@dataclass(frozen=True)
class Handover:
    """One hand-over of a live replan, for the output folder (`replans/replan-NN/`)."""

    number: int  # 1-based: the replan's entry in `records` (report.json's `replans`)
    plan: Plan  # the whole flight as flown from the hand-over on
    missions: dict[int, Any]  # UAV id -> the new mission sent (`TimedMission`)
    taken: tuple[int, ...]  # the UAVs flying their new missions


def live_states(telemetry: dict[int, Any], boot0: dict[int, float], home: Any,
                wind: tuple[float, float]) -> tuple[float, dict[int, np.ndarray]]:
    """(t, UAV id -> (x, y, h, V, chi, gamma)): every vehicle's last position report moved on
    with its ground velocity to the latest of them (t: s since the common start, vehicle clock),
    V, chi and gamma of its velocity relative to the air moving at `wind`."""
    lasts = {u: tel.last() for u, tel in telemetry.items()}
    lasts = {u: r for u, r in lasts.items() if r is not None}
    if not lasts:
        return math.nan, {}
    t = max(float(r[0] - boot0[u]) for u, r in lasts.items())
    out = {}
    for u, r in lasts.items():
        dt = t - float(r[0] - boot0[u])
        x, y, h = (float(v) for v in geodetic_to_local(r[2], r[3], r[4], home))
        vn, ve, vu = float(r[5]), float(r[6]), -float(r[7])
        out[u] = air_state((x + vn * dt, y + ve * dt, h + vu * dt), (vn, ve, vu), wind)
    return t, out


def supervised_states(plan: Plan, t_measured: float, states: dict[int, np.ndarray],
                      wind: tuple[float, float], latency: float) -> tuple[float, dict[int, np.ndarray]]:
    """(t_h, UAV id -> state at t_h): where each aircraft will be at the first plan node t_h at
    least `latency` s after `t_measured`, for a fleet the supervisor keeps on the plan's ground
    track and schedule: the plan's node at t_h plus the aircraft's present position deviation,
    its planned ground velocity there (in the plan's wind) flown in the air of `wind`.

    The planner's own prediction (`rendezvous.planner.replan.predict_states`: the plan's
    controls flown from the measured state in the new wind) is what an unsupervised aircraft
    does; a supervised one speeds up or slows down to hold the schedule instead."""
    from rendezvous.planner.replan import start_node

    k = start_node(plan, t_measured, latency)
    k = min(k, len(plan.trajectories[0].t) - 1)
    t_h = float(plan.trajectories[0].t[k])
    w_plan = np.asarray(plan.scenario.wind, dtype=float)
    w = np.asarray(wind, dtype=float)
    out = {}
    for u, s in states.items():
        tr = plan.trajectory(u)
        now = np.array([np.interp(t_measured, tr.t, tr.states[:, c]) for c in range(3)])
        x = tr.states[k]
        v, chi, gam = float(x[3]), float(x[4]), float(x[5])
        air = np.array([v * math.cos(chi) * math.cos(gam), v * math.sin(chi) * math.cos(gam),
                        v * math.sin(gam)])
        air[:2] += w_plan - w  # the same ground velocity in the new air
        va = float(np.linalg.norm(air))
        out[u] = np.array([*(x[:3] + np.asarray(s[:3]) - now), va, math.atan2(air[1], air[0]),
                           math.asin(max(-1.0, min(1.0, air[2] / max(va, 1.0))))])
    return t_h, out


SAME_POINT = 10.0  # m: a vehicle flying to an item that the new mission moves by less flies on


def same_point(old: list[Any], new: list[Any], seq: int, tol: float = SAME_POINT) -> bool:
    """Whether item `seq` is the same NAV command at (nearly) the same point in both lists."""
    from rendezvous.mav.missions.geodesy import horizontal_distances

    if not (0 <= seq < len(old) and seq < len(new)) or old[seq].command != new[seq].command:
        return False
    a, b = old[seq], new[seq]
    d = float(horizontal_distances([a.lat, b.lat], [a.lon, b.lon], [a.z, b.z])[0])
    return d <= tol and abs(b.z - a.z) <= tol


LEG_ANGLE = math.radians(60.0)  # largest angle between a switch's first leg and the aircraft's way


def clean_switch(position: np.ndarray, target: np.ndarray | None, candidate: np.ndarray,
                 acceptance: float) -> bool:
    """Whether switching an ArduPlane in AUTO to a waypoint at `candidate` starts a leg it will
    fly to the end (local x, y in metres; `position` the aircraft's, `target` the waypoint it is
    flying to, None: unknown). ArduPlane starts the new leg at its current target (at its own
    position only when already past the new waypoint's finish line) and counts the waypoint
    reached within its acceptance radius or on crossing that line, the line through it across
    the leg: a leg from a target close beside the new waypoint puts the line along the aircraft's
    way, and a few metres of cross-track error then cross it far short of the point
    (docs/arduplane.md). Clean: outside the acceptance radius, and the leg ArduPlane will fly
    within `LEG_ANGLE` of the straight way from the aircraft to the waypoint."""
    to_wp = candidate - position
    dist = float(np.hypot(*to_wp))
    if dist <= acceptance:
        return False
    if target is None:
        return True
    leg = candidate - target
    length = float(np.hypot(*leg))
    if length < 1e-3 or float(np.dot(position - candidate, leg)) >= 0.0:
        return True  # already past its line: ArduPlane starts the leg where the aircraft is
    return float(np.dot(to_wp, leg)) >= math.cos(LEG_ANGLE) * dist * length


def spliced(old: Any, old_t0: float, new: Any, t_start: float) -> tuple[Any, int]:
    """(mission, cut): `new` (a `TimedMission` of the rest of the flight from `t_start`) behind
    the part of `old` (the mission flown, its time 0 at `old_t0`) before it: `old`'s items before
    its first NAV item planned at or after `t_start`, then `new`'s from its first NAV item on,
    renumbered from there (`cut`, the index of `new`'s first NAV item).

    An autopilot given a mission in AUTO carries on from its current item number (ArduPlane
    writes the items as they arrive): with the flown prefix unchanged, a vehicle still flying to
    an item before `cut` keeps flying the same points and goes on into the new part by itself;
    one flying to `cut` (the old waypoint after the hand-over node) now has the new first point
    there."""
    ahead = [w for w in old.planned if old_t0 + w.t >= t_start - 1e-6]
    if not ahead:
        raise ValueError("the old mission has no waypoint at or after the hand-over")
    cut = ahead[0].seq
    first = next(w.seq for w in new.planned if w.node is not None)
    items = list(old.items[:cut]) + [it.with_seq(cut + k) for k, it in enumerate(new.items[first:])]
    planned = ([replace(w, t=old_t0 + w.t - t_start, node=None) for w in old.planned if w.seq < cut]
               + [replace(w, seq=w.seq - first + cut) for w in new.planned if w.seq >= first])
    return replace(new, items=items, planned=planned), cut


class _States:
    """The `states(wind)` view `rendezvous.workflows.replan.decide` asks for."""

    def __init__(self, telemetry: dict[int, Any], boot0: dict[int, float], home: Any) -> None:
        self.telemetry, self.boot0, self.home = telemetry, boot0, home

    def states(self, wind: tuple[float, float]) -> tuple[float, dict[int, np.ndarray]]:
        return live_states(self.telemetry, self.boot0, self.home, wind)


class LiveReplanner:
    """See the module docstring."""

    def __init__(self, plan: Plan, missions: dict[int, Any], mission_options: dict[int, Any],
                 vehicles: dict[int, Any], sessions: dict[int, Any], telemetry: dict[int, Any],
                 links: dict[str, Any], boot0: dict[int, float], home: Any, rate: float,
                 supervisor: Any = None, options: LiveReplanOptions | None = None,
                 quiet: bool = True) -> None:
        from rendezvous.mav.gcs.wind import FleetWindEstimator, WindOptions
        from rendezvous.planner.replan import ReplanOptions
        from rendezvous.workflows.replan import ReplanLoopOptions

        self.o = options or LiveReplanOptions()
        self.loop = self.o.loop or ReplanLoopOptions()
        self.latency = self.o.wall_budget * rate + self.o.margin
        base = self.o.replan_options or ReplanOptions(speed_headroom=LIVE_HEADROOM,
                                                      speed_headroom_ramp=LIVE_RAMP)
        self.ropts = replace(base, latency=self.latency)
        self.plan = plan  # the plan flown (the whole flight)
        self.first = plan
        self.missions = dict(missions)
        self.offsets = {u: 0.0 for u in missions}  # UAV id -> the time of its mission's time 0
        self.mission_options = mission_options
        self.vehicles, self.sessions, self.telemetry, self.links = vehicles, sessions, telemetry, links
        self.boot0, self.home, self.rate = boot0, home, rate
        self.supervisor = supervisor
        self.quiet = quiet
        self.records: list[dict[str, Any]] = []
        self.estimates: list[tuple[float, float, float, float]] = []
        self.segments: list[tuple[float, Plan]] = [(0.0, plan)]
        self.switched_at: dict[int, float] = {}  # UAV id -> vehicle time of its last switch
        self.partial_flown = False
        self.last_reports: list[Any] = []  # the upload reports of the last hand-over
        self.handovers: list[Handover] = []  # every hand-over made, for the output folder
        self._lock = threading.Lock()
        self.estimator = FleetWindEstimator(WindOptions(window=self.loop.wind_window,
                                                        wind_message_sigma=self.o.wind_message_sigma))
        self._view = _States(telemetry, boot0, home)
        self._next_check = self.loop.check_every
        self._last_replan = -math.inf
        self._worker: threading.Thread | None = None
        self._step: tuple[float, float] | None = None  # the last step of the air: (happened, seen)
        self._changed_at: float | None = None
        self._plan_after_step = False  # the plan flown was made after that step
        self._job: _Job | None = None
        self._stop = threading.Event()  # set: a worker still running stops before its next stage
        self._taps = []
        for u, s in sessions.items():
            tap = self._tap(u)
            s.channel.taps.append(tap)
            self._taps.append((s.channel, tap))

    def _tap(self, uav: int) -> Any:
        def observe(msg: Any) -> None:
            with self._lock:
                self.estimator.observe(uav, msg)
        return observe

    def close(self, timeout: float = 60.0) -> None:
        """Stop observing; wait for a replan or hand-over in progress (it must not be cut half
        way). One still running after `timeout` s is told to stop before its next stage and
        recorded as such; `records` and `switched_at` are then copies that it no longer changes."""
        if self._worker is not None:
            self._worker.join(timeout=timeout)
            if self._worker.is_alive():
                self._stop.set()
                job = self._job
                if job is not None:
                    job.record["error"] = "still running at the end of the flight"
                self.records = [dict(r) for r in self.records]
                self.switched_at = dict(self.switched_at)
                self.handovers = list(self.handovers)
                self._worker = self._job = None
            else:
                self._finish()
        for ch, tap in self._taps:
            if tap in ch.taps:
                ch.taps.remove(tap)

    @property
    def busy(self) -> bool:
        """A replan or hand-over is in progress (or finished and not yet applied by `step`)."""
        return self._worker is not None

    def _say(self, text: str) -> None:
        if not self.quiet:
            import sys

            print(text, file=sys.stderr, flush=True)

    def t_now(self, now: float) -> float:
        """The fleet's time since the common start (the slowest vehicle clock) at our `now`."""
        return min(tel.vehicle_time(now, self.rate) - self.boot0[u] for u, tel in self.telemetry.items())

    # -- the loop ----------------------------------------------------------------------------------
    def step(self, now: float | None = None) -> None:
        from rendezvous.workflows.replan import decide, settled

        now = time.monotonic() if now is None else now
        if self._worker is not None:
            if self._worker.is_alive():
                return
            self._finish()
        t = self.t_now(now)
        if not t >= self._next_check:
            return
        self._next_check = t + self.loop.check_every
        with self._lock:
            est = self.estimator.estimate()
        if est is None:
            return
        self.estimates.append((t, est.north, est.east, est.sigma))
        if est.changed_at is not None and (self._step is None or est.changed_at != self._changed_at):
            # a step of the air (on the vehicles' clocks): on ours, when it happened and when seen
            self._changed_at = est.changed_at
            self._step, self._plan_after_step = (t - (est.t - est.changed_at), t), False
        if (not self.loop.enabled or len(self.records) >= self.loop.max_replans
                or not settled(self.loop, self.estimates, self._step)):
            return
        trigger = decide(self.loop, t, self._last_replan, est, self.plan, self._view, self.partial_flown)
        if trigger is None:
            return
        self._last_replan = t
        self.start(trigger, est.vector, est.to_json(), t=t)

    def start(self, trigger: str, wind: tuple[float, float], estimate: dict[str, Any] | None = None,
              result: Any = None, t: float | None = None) -> dict[str, Any]:
        """Start a replan in the worker thread now (what `step` does once the rule triggers): in
        `wind`, or only the hand-over of `result` (a `ReplanResult` already made). Its record
        (appended to `records`) is returned; `step` or `close` applies what it did."""
        if self._worker is not None:
            raise RuntimeError("a replan is still in progress")
        t = self.t_now(time.monotonic()) if t is None else t
        job = _Job(record={"t_s": t, "trigger": trigger, "wind_estimate": estimate, "status": "running",
                           "solve_time_s": None, "vehicles_updated": [], "vehicles_refused": []},
                   number=len(self.records) + 1)
        self.records.append(job.record)
        self._job = job
        self._worker = threading.Thread(target=self._work, args=(job, wind, result), name="live replan",
                                        daemon=True)
        self._worker.start()
        return job.record

    def _finish(self) -> None:
        """Apply a finished job (in the loop's thread): each UAV's mission and switch time follow
        what its vehicle holds; the plan flown (and the supervisor's reference) the job's plan.
        What goes wrong applying the plan is recorded in the job's entry; the flight goes on."""
        job, self._job, self._worker = self._job, None, None
        if job is None:
            return
        self.switched_at.update(job.switched)
        for u, m in job.holds.items():  # what each vehicle holds after its last verified upload
            if m is not self.missions[u]:
                self.missions[u] = m
                self.offsets[u] = job.result.t_start
        if job.plan is None:
            return
        try:
            from rendezvous.workflows.replan import handover_segment, segments_track

            r = job.result
            segment = handover_segment(job.plan, r, job.refused + job.reverted)
            self.plan, self.segments = job.plan, [*self.segments, segment]
            self.partial_flown = bool(r.partial)
            self._plan_after_step = True
            if self.supervisor is not None:
                self.supervisor.follow(self.plan, segments_track(self.segments, 0.1))
        except Exception as exc:  # noqa: BLE001 - recorded; the vehicles fly what they hold
            what = f"applying the hand-over: {type(exc).__name__}: {exc}"
            job.record["error"] = f"{job.record['error']}; {what}" if job.record.get("error") else what

    # -- the worker --------------------------------------------------------------------------------
    def _work(self, job: _Job, wind: tuple[float, float], result: Any = None) -> None:
        rec = job.record
        try:
            r = result if result is not None else self._replan(job, wind)
            if r is not None:
                if result is not None:
                    job.result = r
                    rec.update(r.summary(), latency_s=self.latency)
                self._hand_over_replan(job, r)
        except Exception as exc:  # noqa: BLE001 - recorded; the fleet keeps flying what it has
            rec["error"] = f"{type(exc).__name__}: {exc}"
            self._after_error(job)
        finally:
            if rec.get("status") == "running":
                rec["status"] = "error"
            if job.handed_over:
                self.handovers.append(Handover(number=job.number,
                                               plan=job.plan if job.plan is not None else self.plan,
                                               missions=dict(job.missions), taken=tuple(job.taken)))

    def _after_error(self, job: _Job) -> None:
        """After an error part way through: each vehicle is taken to fly what it holds (its last
        verified upload), and the plan flown mixes the new trajectories of those holding their new
        missions with the old ones of the others; nothing more is uploaded."""
        rec = job.record
        new = [u for u in job.holds if job.holds_new(u)]
        offered = list(job.missions) if job.handed_over else []
        job.taken, job.refused, job.reverted = new, [u for u in offered if u not in new], []
        job.plan = None
        if job.result is None or not job.handed_over:
            return
        rec.update(vehicles_updated=list(new), vehicles_refused=list(job.refused))
        rec.pop("vehicles_reverted", None)
        if not new:
            return
        try:
            from rendezvous.workflows.replan import mixed_plan

            job.plan = mixed_plan(self.plan, job.result.plan, job.refused)
        except Exception as exc:  # noqa: BLE001 - the missions and switch times still follow the vehicles
            rec["error"] += f"; the plan flown after it: {type(exc).__name__}: {exc}"

    def _replan(self, job: _Job, wind: tuple[float, float]) -> Any:
        """The replan from the vehicles' states (None: not to be flown)."""
        from rendezvous.planner.replan import replan
        from rendezvous.workflows.replan import accept_replan

        rec = job.record
        t_meas, states = live_states(self.telemetry, self.boot0, self.home, wind)
        rec["measured_at_s"] = t_meas
        rec["measured_states"] = {str(u): [round(float(v), 4) for v in x] for u, x in states.items()}
        if self.supervisor is not None:  # it holds the plan's schedule until the hand-over
            t_h, predicted = supervised_states(self.plan, t_meas, states, wind, self.latency)
            r = replan(self.plan, t_h, predicted, wind, replace(self.ropts, latency=0.0))
        else:
            r = replan(self.plan, t_meas, states, wind, self.ropts)
        job.result = r
        rec.update(r.summary())
        # the replan starts from the states predicted to its first node (supervised: by the
        # plan's schedule to the hand-over node); the states were measured at t_meas
        rec["t_measured_s"] = t_meas
        rec["states_predicted_to_s"] = r.t_start
        rec["states_predicted_by"] = "supervisor" if self.supervisor is not None else "planner"
        rec["latency_s"] = self.latency
        self._say(f"t = {rec['t_s']:.1f} s: replan ({rec['trigger']}): {r.status}, "
                  f"{r.solve_time:.2f} s wall, {r.cpu_time:.2f} s CPU")
        accept = accept_replan(self.loop, r, self.plan, t_meas, states,
                               self._step is not None and not self._plan_after_step, rec)
        return r if accept and not self._stop.is_set() else None

    def _hand_over_replan(self, job: _Job, r: Any) -> None:
        """Build, splice, upload and switch the changed UAVs' missions of replan `r`, then the
        outcome (`rendezvous.workflows.replan.handover_outcome`)."""
        from rendezvous.mav.missions.build import timed_mission
        from rendezvous.workflows.replan import changed_uavs, handover_outcome

        rec = job.record
        changed = changed_uavs(self.plan, r.plan, r.k_start)
        rec["vehicles_changed"] = changed
        if not changed:
            return
        cuts = {}
        for u in changed:
            job.missions[u], cuts[u] = spliced(self.missions[u], self.offsets[u],
                                               timed_mission(r.sub, u, self.mission_options[u]), r.t_start)
        left = r.t_start - self.t_now(time.monotonic())
        rec["hand_over_lead_s"] = left
        if left < self.o.margin:  # the solve took longer than the latency: its start is gone
            rec["not_handed_over"] = f"too late: the hand-over node was {left:.1f} s ahead"
            return
        t_h = time.perf_counter()
        errors = self._hand_over({u: (job.missions[u], r.t_start, cuts[u]) for u in changed}, job)
        reports = {rep.uav: rep for rep in self.last_reports}
        rec["handover_wall_s"] = time.perf_counter() - t_h
        rec["switched_to"] = {str(u): rep.extra.get("switched_to") for u, rep in reports.items()}
        rec["handover_errors"] = {str(u): e for u, e in errors.items() if e}

        def restore(uavs: list[int]) -> dict[int, str]:
            # a vehicle whose new mission did not verify kept its old list (the autopilot keeps it
            # until a new one is complete); one that holds the new one gets its old one back
            back = [u for u in uavs if job.holds_new(u)]
            if not back:
                return {}
            return self._hand_over({u: (self.missions[u], self.offsets[u], None) for u in back}, job)

        outcome = handover_outcome(self.plan, r.plan, r.k_start, {u: not errors[u] for u in changed},
                                   self.plan.scenario.separation, restore, rec,
                                   holds_new=job.holds_new)
        job.taken, job.refused, job.reverted, job.plan = (outcome.taken, outcome.refused, outcome.reverted,
                                                          outcome.plan)

    def _hand_over(self, missions: dict[int, tuple[Any, float, int | None]], job: _Job) -> dict[int, str]:
        """Upload each UAV's (mission, its time 0, cut) on the run's links, verified. A vehicle
        whose current item is before `cut` (a `spliced` mission) flies on into the new part by
        itself; any other (or with cut None) is switched to its first NAV node still `margin` s
        ahead (or its first item of any kind still ahead). The vehicle time of each upload goes
        to `job.switched`, the mission each vehicle then holds (verified) to `job.holds`.
        UAV id -> "" or what went wrong."""
        from rendezvous.mav.gcs.upload import Missions, UploadJob, upload_all

        def item_ahead(u: int, mission: Any, t0: float, cut: int | None) -> Any:
            flown = job.holds.get(u, self.missions[u]).items  # what the vehicle flies now

            def pick() -> int | None:
                t = self.telemetry[u].vehicle_time(time.monotonic(), self.rate) - self.boot0[u]
                job.switched[u] = t
                current = getattr(self.sessions[u].channel.latest.get("MISSION_CURRENT"), "seq", None)
                if cut is not None and current is not None and (
                        current < cut or same_point(flown, mission.items, current)):
                    return None  # it flies on to the same points: no switch
                later = [w for w in mission.planned if t0 + w.t >= t + self.o.margin]
                nav = [w for w in later if w.node is not None]
                clean = [w for w in nav if self._clean_switch(u, flown, current, mission.items[w.seq])]
                if nav and not clean:  # none: the first node ahead all the same
                    job.record.setdefault("switch_unclean", []).append(u)
                elif clean and clean[0] is not nav[0]:
                    job.record.setdefault("switch_skipped", {}).setdefault(str(u), []).extend(
                        w.seq for w in nav[:nav.index(clean[0])])
                return (clean or nav or later or mission.planned[-1:])[0].seq
            return pick

        jobs = [UploadJob(self.vehicles[u], lambda _ap, items=m.items: Missions(list(items)),
                          switch_to=item_ahead(u, m, t0, cut))
                for u, (m, t0, cut) in missions.items()]
        job.handed_over = True
        reports = upload_all(jobs, attempts=2, links=self.links)
        for rep in reports:
            if rep.verified:
                job.holds[rep.uav] = missions[rep.uav][0]
        self.last_reports = reports
        return {r.uav: "" if r.ok else f"{r.stage}: {r.error}" for r in reports}

    def _clean_switch(self, u: int, flown: list[Any], current: int | None, item: Any) -> bool:
        """`clean_switch` for UAV `u` (flying `flown`, at item `current`) to mission item `item`,
        from its last position report; True when that is not known."""
        pos = self.sessions[u].channel.latest.get("GLOBAL_POSITION_INT")
        if pos is None:
            return True
        origin = self.plan.scenario.origin

        def local(lat: float, lon: float) -> np.ndarray:
            x, y, _ = geodetic_to_local(lat, lon, 0.0, (origin.lat, origin.lon, 0.0))
            return np.array([float(x), float(y)])

        target = None
        if current is not None and 0 <= current < len(flown) and (flown[current].x or flown[current].y):
            target = local(flown[current].lat, flown[current].lon)
        return clean_switch(local(pos.lat / 1e7, pos.lon / 1e7), target, local(item.lat, item.lon),
                            float(item.param2))

    # -- what it did -------------------------------------------------------------------------------
    def write_outputs(self, out: Path) -> dict[str, Any]:
        """Write into `out` (the run's folder) `replans/replan-NN/` for every hand-over made
        (NN: its entry in `records`, from 01): `plan.json`, the whole flight as flown from the
        hand-over on, and `missions/`, the missions sent (QGroundControl .plan, as the run's own
        `missions/`); and `replans/final/`: `plan.json`, the plan flown at the end, and
        `missions/`, every UAV's mission at the end. Each record with a hand-over gets its folder
        as `output_dir`; returns {"final_plan": path} (paths relative to `out`)."""
        from rendezvous.planner.plan_io import save_plan
        from rendezvous.workflows.export import write_missions

        for h in self.handovers:
            rel = f"replans/replan-{h.number:02d}"
            (out / rel).mkdir(parents=True, exist_ok=True)
            save_plan(h.plan, out / rel / "plan.json")
            write_missions(h.plan, h.missions, out / rel / "missions", "qgc")
            if 0 < h.number <= len(self.records):
                self.records[h.number - 1]["output_dir"] = rel
        final = out / "replans" / "final"
        final.mkdir(parents=True, exist_ok=True)
        save_plan(self.plan, final / "plan.json")
        write_missions(self.plan, self.missions, final / "missions", "qgc")
        return {"final_plan": "replans/final/plan.json"}

    def wind_estimates(self) -> list[dict[str, float]]:
        from rendezvous.workflows.replan import wind_estimates_json

        return wind_estimates_json(self.estimates)
