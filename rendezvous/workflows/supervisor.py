"""The time-on-target supervisor: a ground station keeping stock autopilots on the plan's schedule.

No stock autopilot has a "be here at time t" item; ArduPlane flies each leg's airspeed, late or
early as wind, EAS/TAS, lag and waypoint switching make it. `Supervisor.step(now)`, called several
times a second (`period`, vehicle clock), does for every vehicle:
1. its timed reference: the plan's trajectory (controls re-integrated,
   `rendezvous.sim.report.planned_track`) then the formation leg after the rendezvous, as a
   polyline with its planned time at every point;
2. where it is along that reference: its position (GLOBAL_POSITION_INT) projected on the polyline
   near where it was last (so loops and corner cutting do not make it jump), giving the planned
   time tau of the point it is at, and its lateness d = t - tau (t: its clock since the common
   start). Early waypoint switching and corner cutting do not bias it: it is measured on the
   path, not on the mission's waypoint events;
3. the lag: ArduPlane's airspeed follows a step in about 10 s (first order, `lag` = 4.5 s): the
   lateness it will still pick up while its airspeed settles, lag * (1 - v_along / g_ref), is added
   (a lead term), and the reference speed is taken `lag` s ahead so planned speed changes are
   commanded before they are due;
4. the ground speed that removes that lateness over `horizon` s, g = g_ref (1 + d_eff / horizon),
   turned into an airspeed with the wind the vehicle reports (WIND: crab to hold the track,
   airspeed = |g t - w_along, -w_cross|, t the reference's course where the aircraft is, or with
   `wind_ahead` the course `lag` s ahead),
   into EAS at its altitude (VFR_HUD-free ISA), kept inside its AIRSPEED_MIN..MAX less `margin`
   and the scenario's speed limits, and changed by at most `slew` m/s per second (the energy-rate
   limits: no step the aircraft cannot fly); with `integral` set, the lateness integrated over
   that time is added to d_eff (at most `integral_limit`);
5. MAV_CMD_DO_CHANGE_SPEED (airspeed) over COMMAND_LONG, without waiting for its COMMAND_ACK (the
   acks are counted): when the command moved by more than `deadband`, when the vehicle moved to
   another mission item (its DO_CHANGE_SPEED items reset the airspeed), or every `refresh` s; at
   most one per `min_interval` s per vehicle.
A vehicle without an airspeed band (our own SITL vehicles keep their own time) is only watched:
its lateness is recorded, nothing is sent, so the two never fight. A telemetry gap (no position
for `gap` s of ours) stops the commands to that vehicle until positions come back, and is
reported (count, longest). Whatever it does, the vehicles keep flying their missions: it never
changes a mode or an item; after the formation leg it stops commanding. After an in-flight replan
(`rendezvous.workflows.live_replan`) it follows the new plan (`follow`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rendezvous.mav.links import mavlink_module
from rendezvous.mav.missions.airspeed import AirspeedBand, eas_from_tas
from rendezvous.mav.missions.build import final_ground_velocity
from rendezvous.mav.missions.geodesy import geodetic_to_local
from rendezvous.planner.plan_io import Plan

MAV_CMD_DO_CHANGE_SPEED = 178


@dataclass(frozen=True)
class SupervisorOptions:
    period: float = 0.25  # s (vehicle clock) between steps
    horizon: float = 12.0  # s over which a lateness is removed
    lag: float = 4.5  # s, the autopilot's airspeed time constant (10-90 % in about 10 s)
    margin: float = 0.5  # m/s kept inside the airspeed band
    slew: float = 1.0  # m/s per second of vehicle time, largest change of the command
    deadband: float = 0.25  # m/s
    refresh: float = 2.0  # s (vehicle clock)
    min_interval: float = 0.25  # s (vehicle clock)
    gap: float = 1.5  # s (ours) without a position: a telemetry gap
    wind_ahead: bool = False  # the wind triangle on the reference's course `lag` s ahead instead of
    # the current one (off by default: docs/arduplane.md has what it measured)
    integral: float | None = None  # s, integral time of the lateness (None: proportional only)
    integral_limit: float = 1.0  # s, largest lateness the integral may add


@dataclass
class _Track:
    uav: int
    t: np.ndarray  # (M,) planned times
    p: np.ndarray  # (M, 3) planned positions
    g: np.ndarray  # (M,) planned ground speed along the path
    speed_limits: tuple[float, float]
    band: AirspeedBand | None
    index: int = 0
    command: float | None = None  # last EAS sent
    sent_at: float = -math.inf  # vehicle clock since the start
    sent_seq: int = -1
    sent: int = 0
    acked: int = 0
    refused: int = 0
    in_gap: bool = False
    integral: float = 0.0  # s, the integral term's lateness
    stepped_at: float | None = None  # vehicle clock since the start of the last step
    gaps: int = 0
    longest_gap: float = 0.0
    history: list[tuple[float, float, float, float]] = field(default_factory=list)  # t, d, ref error, cmd


def reference_tracks(plan: Plan, ahead_time: float, dt: float = 0.1,
                     track: tuple[np.ndarray, np.ndarray] | None = None) -> dict[int, tuple[np.ndarray, ...]]:
    """UAV id -> (times, positions (M, 3), ground speeds) of the plan's trajectory then the formation
    leg (`ahead_time` s along the final ground velocity). `track`: the planned (times, states
    (N, M, 6)) to use instead of the plan's re-integrated one (a flight replanned in flight: each
    plan flown from its hand-over on, each in its own air: the ground speeds are then those of
    its positions)."""
    from rendezvous.sim.report import planned_track

    t, states = planned_track(plan, dt) if track is None else track
    vf = final_ground_velocity(plan.scenario)
    step = float(t[1] - t[0]) if len(t) > 1 else dt
    extra = np.arange(step, ahead_time + 1e-9, step)
    wind = np.asarray(plan.scenario.wind, dtype=float)
    out = {}
    for i, tr in enumerate(plan.trajectories):
        s = states[i]
        p = np.vstack([s[:, :3], s[-1, :3] + extra[:, None] * vf[None, :]])
        if track is None:
            gv = np.column_stack([s[:, 3] * np.cos(s[:, 4]) * np.cos(s[:, 5]) + wind[0],
                                  s[:, 3] * np.sin(s[:, 4]) * np.cos(s[:, 5]) + wind[1]])
        else:  # plans flown in different air: the ground speed of the positions themselves
            gv = np.gradient(s[:, :2], t, axis=0)
        g = np.concatenate([np.hypot(gv[:, 0], gv[:, 1]), np.full(len(extra), math.hypot(vf[0], vf[1]))])
        out[tr.id] = (np.concatenate([t, t[-1] + extra]), p, g)
    return out


class Supervisor:
    """See the module docstring."""

    def __init__(self, plan: Plan, missions: dict[int, Any], sessions: dict[int, Any],
                 telemetry: dict[int, Any], boot0: dict[int, float], home: Any,
                 bands: dict[int, AirspeedBand | None], rates: dict[int, float],
                 options: SupervisorOptions | None = None) -> None:
        self.o = options or SupervisorOptions()
        self.period = self.o.period
        self.sessions = sessions
        self.telemetry = telemetry
        self.boot0 = boot0
        self.home = home
        self.rates = rates
        ahead = max(m.options.ahead_time or 0.0 for m in missions.values())
        refs = reference_tracks(plan, ahead)
        lim = plan.scenario.limits.speed
        self.tracks = {u: _Track(u, *refs[u], speed_limits=lim, band=bands.get(u)) for u in missions}
        self.tf = plan.scenario.rendezvous_time
        self.end = self.tf + ahead
        self._ml = mavlink_module()

    def follow(self, plan: Plan, track: tuple[np.ndarray, np.ndarray]) -> None:
        """Take `plan` (the whole flight as replanned in flight) and its planned `track` (times,
        states (N, M, 6): each plan flown from its hand-over on) as every vehicle's reference from
        now on; what was sent and recorded is kept."""
        refs = reference_tracks(plan, self.end - self.tf, track=track)
        for u, tr in self.tracks.items():
            tr.t, tr.p, tr.g = refs[u]
            tr.index = min(tr.index, len(tr.t) - 2)

    # -- the loop ----------------------------------------------------------------------------------
    def step(self, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        for u, tr in self.tracks.items():
            self._drain(u, tr)
            tel = self.telemetry[u]
            gap = tel.gap(now)
            if gap > self.o.gap:
                if not tr.in_gap:
                    tr.in_gap, tr.gaps = True, tr.gaps + 1
                tr.longest_gap = max(tr.longest_gap, gap)
                tr.stepped_at = None  # the integral does not count the gap
                continue
            tr.in_gap = False
            last = tel.last()
            t = float(last[0] - self.boot0[u])
            if t < 0.0 or t > self.end:
                continue
            self._step(u, tr, t, last, tel.wind)

    def _step(self, u: int, tr: _Track, t: float, last: np.ndarray, wind: tuple[float, float] | None) -> None:
        o = self.o
        x, y, h = (float(v) for v in geodetic_to_local(last[2], last[3], last[4], self.home))
        pos = np.array([x, y, h])
        tau, k, tangent = self._project(tr, pos, t)
        late = t - tau
        ref_now = tr.p[min(int(np.searchsorted(tr.t, t)), len(tr.t) - 1)]
        v_along = float(np.dot(last[5:7], tangent))
        g_ref = float(np.interp(tau + o.lag, tr.t, tr.g))
        g_now = float(np.interp(tau, tr.t, tr.g))
        late_eff = late + o.lag * (1.0 - v_along / max(g_now, 1.0))
        cmd_tas = None
        if o.integral is not None and tr.stepped_at is not None and t > tr.stepped_at:
            tr.integral += (t - tr.stepped_at) * late / o.integral
            tr.integral = min(max(tr.integral, -o.integral_limit), o.integral_limit)
        tr.stepped_at = t
        if tr.band is not None:
            g = g_ref * (1.0 + (late_eff + tr.integral) / o.horizon)
            w = np.array(wind if wind is not None else (0.0, 0.0))
            ahead = self._tangent_at(tr, tau + o.lag) if o.wind_ahead else tangent
            normal = np.array([-ahead[1], ahead[0]])
            cmd_tas = math.hypot(g - float(w @ ahead), float(w @ normal))
            lo, hi = tr.speed_limits
            cmd_tas = min(max(cmd_tas, lo), hi)
            eas = float(eas_from_tas(cmd_tas, last[4]))
            eas = tr.band.clip(eas, o.margin)
            if tr.command is not None:
                step = o.slew * max(t - tr.sent_at, o.period)
                eas = min(max(eas, tr.command - step), tr.command + step)
            seq = int(last[13])
            due = (tr.command is None or abs(eas - tr.command) > o.deadband or seq != tr.sent_seq
                   or t - tr.sent_at >= o.refresh)
            if due and t - tr.sent_at >= o.min_interval:
                self._send(u, eas)
                tr.command, tr.sent_at, tr.sent_seq = eas, t, seq
        tr.history.append((t, late, float(np.linalg.norm(pos - ref_now)), tr.command or math.nan))

    @staticmethod
    def _tangent_at(tr: _Track, tau: float) -> np.ndarray:
        """Unit horizontal tangent of the reference at its planned time `tau`."""
        k = min(max(int(np.searchsorted(tr.t, tau)) - 1, 0), len(tr.t) - 2)
        d = tr.p[k + 1, :2] - tr.p[k, :2]
        n = float(np.hypot(d[0], d[1]))
        return d / n if n > 1e-9 else np.array([1.0, 0.0])

    def _project(self, tr: _Track, pos: np.ndarray, t: float) -> tuple[float, int, np.ndarray]:
        """(planned time, segment index, unit tangent) of the point of the reference nearest to
        `pos`, among the segments within -10..+20 s of the last one found (and of t)."""
        lo_t = min(tr.t[tr.index], t) - 10.0
        hi_t = max(tr.t[tr.index], t) + 20.0
        a = max(int(np.searchsorted(tr.t, lo_t)) - 1, 0)
        b = min(int(np.searchsorted(tr.t, hi_t)) + 1, len(tr.t) - 1)
        p0, p1 = tr.p[a:b, :2], tr.p[a + 1:b + 1, :2]
        d = p1 - p0
        L2 = np.maximum(np.einsum("ij,ij->i", d, d), 1e-9)
        s = np.clip(np.einsum("ij,ij->i", pos[:2] - p0, d) / L2, 0.0, 1.0)
        dist = np.linalg.norm(p0 + s[:, None] * d - pos[:2], axis=1)
        j = int(np.argmin(dist))
        k = a + j
        tr.index = k
        tau = float(tr.t[k] + s[j] * (tr.t[k + 1] - tr.t[k]))
        tangent = d[j] / math.sqrt(L2[j])
        return tau, k, tangent

    def _send(self, u: int, eas: float) -> None:
        ch = self.sessions[u].channel
        ch.send(self._ml.MAVLink_command_long_message(ch.system_id, ch.component_id, MAV_CMD_DO_CHANGE_SPEED,
                                                      0, 0.0, float(eas), -1.0, 0.0, 0.0, 0.0, 0.0))
        self.tracks[u].sent += 1

    def _drain(self, u: int, tr: _Track) -> None:
        ch = self.sessions[u].channel
        while True:
            ack = ch.recv(frozenset({"COMMAND_ACK"}), 0.0,
                          lambda m: int(m.command) == MAV_CMD_DO_CHANGE_SPEED)
            if ack is None:
                return
            if int(ack.result) == 0:
                tr.acked += 1
            else:
                tr.refused += 1

    # -- what it did -------------------------------------------------------------------------------
    def status(self) -> str:
        parts = []
        for u, tr in self.tracks.items():
            if tr.history:
                t, late, _, cmd = tr.history[-1]
                parts.append(f"{u}:{late:+.1f}s" + ("" if math.isnan(cmd) else f"@{cmd:.1f}"))
        return "late " + " ".join(parts)

    def errors(self) -> dict[int, np.ndarray]:
        """UAV id -> (K, 2) rows (t, distance to the timed reference in m) for flight.csv."""
        return {u: np.array([(h[0], h[2]) for h in tr.history]).reshape(-1, 2)
                for u, tr in self.tracks.items()}

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {"options": self.o.__dict__.copy(), "uavs": {}}
        for u, tr in self.tracks.items():
            hist = np.array(tr.history).reshape(-1, 4)
            after = hist[hist[:, 0] >= 30.0] if len(hist) else hist
            out["uavs"][str(u)] = {
                "commanding": tr.band is not None, "commands": tr.sent, "acked": tr.acked,
                "refused": tr.refused, "telemetry_gaps": tr.gaps, "longest_gap_s": tr.longest_gap,
                "lateness_s_max_after_30s": float(np.abs(after[:, 1]).max()) if len(after) else None,
                "lateness_s_at_rendezvous": (float(np.interp(self.tf, hist[:, 0], hist[:, 1]))
                                             if len(hist) else None),
                # once a second: t (s since the start), lateness (s), last EAS command (m/s, None: none)
                "history": [[round(float(h[0]), 2), round(float(h[1]), 3),
                             None if math.isnan(h[3]) else round(float(h[3]), 2)]
                            for h in _every(hist, 1.0)],
            }
        return out


def _every(hist: np.ndarray, step: float) -> np.ndarray:
    """The rows of `hist` (time in column 0) at most one per `step` s."""
    if not len(hist):
        return hist
    keep = np.diff(np.floor(hist[:, 0] / step), prepend=-np.inf) > 0
    return hist[keep]
