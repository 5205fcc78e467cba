"""Timed MAVLink missions from a plan: one list of `MissionItem` per UAV that flies the planned
trajectory on time, using only standard items.

Encoding (every autopilot):
- the first NAV_WAYPOINT is node 0, where the UAV is at t = 0 (it is the item with current = 1,
  the only one);
- then, for every following waypoint, a DO_CHANGE_SPEED with param1 = 1 (ground speed) whose
  param2 is the leg's horizontal length, computed from the stored (rounded) lat/lon/alt of the two
  waypoints with `rendezvous.mav.missions.geodesy.horizontal_distances`, divided by the planned leg
  duration: this
  item carries the timing, `rendezvous.mav.missions.schedule.recover_schedule` turns it back into waypoint
  times;
- then the NAV_WAYPOINT: pass-through (param3 = 0), param2 the acceptance radius
  max(min_acceptance, min(ground speed * acceptance_time, acceptance_fraction * shorter adjacent
  leg)), param1 = param4 = 0;
- the last planned waypoint is the UAV's rendezvous point; after it a waypoint `ahead_time` s
  further along the scenario's final course at the final speed (plus planned wind), timed the same
  way, then a NAV_LOITER_UNLIM whose circle (param3 = radius, > 0 clockwise; default radius
  1.25 V_final^2 / lateral acceleration limit) is tangent to the course at that waypoint. Every
  UAV gets the same final leg and a congruent circle turning the same way, so the formation holds
  as a rigid translation after arrival. Unless set, the ahead time (30, 20 or 10 s) and the side
  are chosen once for the formation so that legs and circles clear the obstacles
  (`resolve_formation_leg`).
- DO items use frame MAV_FRAME_MISSION with param3 = -1 (throttle unchanged), param4 = 0,
  x = y = z = 0, the encoding that worked on a real ArduPlane.
- Waypoint altitudes are in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT (6, above home = the scenario
  origin) by default or MAV_FRAME_GLOBAL_INT (5, AMSL) with altitude="amsl". Every stored value is
  already rounded as on the wire (lat/lon integers deg * 1e7, floats float32), so a mission read
  back from any file or vehicle compares equal.

What each autopilot gets:
- "ardupilot": ArduPilot's home item at seq 0 (NAV_WAYPOINT, GLOBAL_INT, the origin AMSL; it
  overwrites it with its own home), and per leg the ground-speed item followed by an airspeed item
  (param1 = 0, param2 = the plan's mean airspeed V on the leg). ArduPlane flies the airspeed; it
  takes a ground speed as its minimum ground speed, which helps in a headwind.
  With `MissionOptions.airspeed_band` (a real ArduPlane's AIRSPEED_MIN..MAX, read from its
  parameters by the uploader): per leg only the airspeed item, as equivalent airspeed at the leg's
  mean altitude (what ArduPlane flies), a leg outside the band refused with ValueError; no
  ground-speed item, because ArduPlane keeps it as its MIN_GROUNDSPEED parameter after the mission.
- "px4": no home item (seq 0 is node 0); per leg the same two items. PX4 uses param2 of every
  DO_CHANGE_SPEED as its cruise speed whatever the speed type, so the airspeed item, coming last,
  is what it flies; the ground-speed item still carries the timing.
- "generic": no home item and only the ground-speed item per leg: the minimal standard encoding.

With `max_error` (m) fewer waypoints than nodes are used: see `rendezvous.mav.missions.fit.select_nodes`; the
timing bound is `max_time_error` (s). The achieved errors are reported on `TimedMission`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from rendezvous.mav.missions.airspeed import AirspeedBand, eas_from_tas
from rendezvous.mav.missions.fit import hermite, node_velocities, polyline_errors, select_nodes
from rendezvous.mav.missions.geodesy import (
    Home,
    deg_to_e7,
    geodetic_to_local,
    home_of,
    horizontal_distances,
    local_to_geodetic,
)
from rendezvous.mav.missions.items import (
    AUTOPILOTS,
    CMD_DO_CHANGE_SPEED,
    CMD_NAV_LOITER_UNLIM,
    CMD_NAV_WAYPOINT,
    FRAME_GLOBAL_INT,
    FRAME_GLOBAL_RELATIVE_ALT_INT,
    FRAME_MISSION,
    SPEED_AIRSPEED,
    SPEED_GROUNDSPEED,
    MissionItem,
)
from rendezvous.planner.plan_io import Plan

AHEAD_TIMES = (30.0, 20.0, 10.0)  # s, tried in this order when MissionOptions.ahead_time is None
ALTITUDES = ("relative", "amsl")


def f32(value: float) -> float:
    """A value as it is stored in a MAVLink float field."""
    return float(np.float32(value))


@dataclass(frozen=True)
class MissionOptions:
    autopilot: str = "ardupilot"  # ardupilot | px4 | generic
    altitude: str = "relative"  # relative (frame 6, above home) | amsl (frame 5)
    max_error: float | None = None  # m cross-track; None: a waypoint at every node
    max_time_error: float = 0.5  # s, timing bound used with max_error
    ahead_time: float | None = None  # s flown in formation after the rendezvous before the loiter;
    # None: the longest of AHEAD_TIMES whose leg and circles clear the obstacles (see build_missions)
    acceptance_time: float = 1.0  # s of flight in the acceptance radius ...
    acceptance_fraction: float = 0.5  # ... but at most this fraction of the shorter adjacent leg
    min_acceptance: float = 2.0  # m
    loiter_radius: float | None = None  # m; None: 1.25 * V_final^2 / lateral acceleration limit
    loiter_clockwise: bool | None = None  # None: the side whose circles clear the obstacles more
    # ArduPlane's airspeed rules (rendezvous.mav.missions.airspeed): with a band (its AIRSPEED_MIN..MAX,
    # EAS), "ardupilot" missions carry one airspeed item per leg, converted to EAS at the leg's
    # altitude and refused outside the band, and no ground-speed items
    airspeed_band: AirspeedBand | None = None

    def check(self) -> None:
        if self.autopilot not in AUTOPILOTS:
            raise ValueError(f"autopilot must be one of {AUTOPILOTS}, got {self.autopilot!r}")
        if self.altitude not in ALTITUDES:
            raise ValueError(f"altitude must be one of {ALTITUDES}, got {self.altitude!r}")
        if self.max_error is not None and not self.max_error > 0:
            raise ValueError(f"max_error must be > 0 m, got {self.max_error}")
        if not self.max_time_error > 0:
            raise ValueError(f"max_time_error must be > 0 s, got {self.max_time_error}")
        if self.ahead_time is not None and not self.ahead_time > 0:
            raise ValueError(f"ahead_time must be > 0 s, got {self.ahead_time}")
        if self.loiter_radius is not None and not self.loiter_radius > 0:
            raise ValueError(f"loiter_radius must be > 0 m, got {self.loiter_radius}")


@dataclass(frozen=True)
class PlannedWaypoint:
    """A NAV item of the timed path with its planned time (from the plan, not the mission)."""

    seq: int
    t: float  # s since the common start
    node: int | None  # trajectory node, None for the formation leg and the loiter
    kind: str  # "start", "waypoint", "rendezvous", "ahead", "loiter"


@dataclass
class TimedMission:
    uav: int
    items: list[MissionItem]
    home: Home
    autopilot: str
    altitude: str
    planned: list[PlannedWaypoint]
    cross_track_error: float  # m, largest over the planned span (rendezvous.mav.missions.fit.polyline_errors)
    timing_error: float  # s
    clearance: float  # m from the formation leg and loiter circle to the nearest obstacle edge
    options: MissionOptions = field(default_factory=MissionOptions)
    unsimplified: str | None = None  # why --max-error was not applied (None: applied or not asked)

    @property
    def nodes(self) -> list[int]:
        return [w.node for w in self.planned if w.node is not None]

    @property
    def rendezvous_seq(self) -> int:
        return next(w.seq for w in self.planned if w.kind == "rendezvous")

    def metadata(self) -> dict[str, Any]:
        o = self.options
        return {"uav": self.uav, "autopilot": self.autopilot, "altitude": self.altitude,
                "waypoints": len(self.nodes), "items": len(self.items),
                "max_error": o.max_error, "max_time_error": o.max_time_error,
                "cross_track_error": self.cross_track_error, "timing_error": self.timing_error,
                "rendezvous_seq": self.rendezvous_seq, "ahead_time": o.ahead_time,
                "after_rendezvous_clearance": self.clearance,
                **({"unsimplified": self.unsimplified} if self.unsimplified else {})}


def _speed_item(seq: int, kind: int, speed: float) -> MissionItem:
    return MissionItem(seq=seq, frame=FRAME_MISSION, command=CMD_DO_CHANGE_SPEED, param1=float(kind),
                       param2=f32(speed), param3=-1.0, param4=0.0)


def _acceptance(o: MissionOptions, speed: float, spacing: float) -> float:
    return f32(max(o.min_acceptance, min(speed * o.acceptance_time, o.acceptance_fraction * spacing)))


def _eas_airspeeds(uav_id: int, tas: list[float], alt_amsl: np.ndarray, band: AirspeedBand) -> list[float]:
    """Each leg's airspeed as EAS at the leg's mean altitude; ValueError naming the first leg outside
    the band."""
    out = []
    for m, v in enumerate(tas):
        alt = 0.5 * (float(alt_amsl[m]) + float(alt_amsl[m + 1]))
        eas = float(eas_from_tas(v, alt))
        if not band.contains(eas):
            raise ValueError(f"UAV {uav_id}: leg {m + 1} needs an airspeed of {eas:.1f} m/s EAS ({v:.1f} m/s "
                             f"true at {alt:.0f} m AMSL), outside the vehicle's AIRSPEED_MIN..AIRSPEED_MAX "
                             f"{band}: widen the band or plan with narrower speed limits")
        out.append(eas)
    return out


def timed_mission(plan: Plan, uav_id: int, options: MissionOptions | None = None) -> TimedMission:
    """The timed mission of one UAV, with its planned waypoint times and achieved errors."""
    o = resolve_formation_leg(plan, options or MissionOptions())
    s = plan.scenario
    tr = plan.trajectory(uav_id)
    home = home_of(s.origin)
    t = np.asarray(tr.t, dtype=float)
    if np.any(np.diff(t) <= 0):
        raise ValueError(f"UAV {uav_id}: node times must increase")
    st = tr.states
    frame = FRAME_GLOBAL_RELATIVE_ALT_INT if o.altitude == "relative" else FRAME_GLOBAL_INT
    zoff = home[2] if o.altitude == "relative" else 0.0

    p_ahead, p_loiter, radius, side = formation_leg(s, st[-1, :3], o)
    clearance = after_rendezvous_clearance(s, st[-1, :3], p_ahead, p_loiter, radius)
    fin = s.final
    vf = final_ground_velocity(s)

    # stored (rounded) geodetic positions of every node and of the two final points
    pts = np.vstack([st[:, :3], p_ahead, p_loiter])
    lat, lon, alt = local_to_geodetic(pts[:, 0], pts[:, 1], pts[:, 2], home)
    x, y = deg_to_e7(lat), deg_to_e7(lon)
    z = np.array([f32(a - zoff) for a in alt])
    lat_s, lon_s, alt_s = x / 1e7, y / 1e7, z + zoff
    p_s = np.column_stack(geodetic_to_local(lat_s, lon_s, alt_s, home))

    k = len(t) - 1
    fine = hermite(t, st[:, :3], node_velocities(st, s.wind))
    nodes = select_nodes(t, p_s[: k + 1], fine, o.max_error, o.max_time_error)
    cross, timing = polyline_errors(t[nodes], p_s[nodes], fine)

    path = [*nodes, k + 1]  # indices into pts: planned waypoints, then the formation waypoint
    times = [*t[nodes], t[-1] + o.ahead_time]
    legs = horizontal_distances(lat_s[path], lon_s[path], alt_s[path])
    ground = np.hypot(*node_velocities(st, s.wind)[:, :2].T)
    speeds = [*ground[nodes], float(np.hypot(vf[0], vf[1]))]
    airspeed = []
    for a, b in zip(nodes[:-1], nodes[1:], strict=True):
        airspeed.append(float(np.trapezoid(st[a:b + 1, 3], t[a:b + 1]) / (t[b] - t[a])))
    airspeed.append(fin.speed)
    eas_rules = o.airspeed_band is not None and o.autopilot == "ardupilot"
    if eas_rules:
        airspeed = _eas_airspeeds(uav_id, airspeed, alt_s[path], o.airspeed_band)

    items: list[MissionItem] = []
    if o.autopilot == "ardupilot":
        hx, hy = deg_to_e7([home[0], home[1]])
        items.append(MissionItem(seq=0, frame=FRAME_GLOBAL_INT, command=CMD_NAV_WAYPOINT,
                                 x=int(hx), y=int(hy), z=f32(home[2])))
    planned: list[PlannedWaypoint] = []
    for m, idx in enumerate(path):
        if m > 0:
            duration = times[m] - times[m - 1]
            if legs[m - 1] <= 1e-3:
                raise ValueError(f"UAV {uav_id}: zero-length leg before node {idx}")
            if not eas_rules:
                items.append(_speed_item(len(items), SPEED_GROUNDSPEED, legs[m - 1] / duration))
            if o.autopilot in ("ardupilot", "px4"):
                items.append(_speed_item(len(items), SPEED_AIRSPEED, airspeed[m - 1]))
        spacing = min(legs[max(m - 1, 0)], legs[min(m, len(legs) - 1)])
        items.append(MissionItem(seq=len(items), frame=frame, command=CMD_NAV_WAYPOINT,
                                 current=1 if m == 0 else 0,
                                 param2=_acceptance(o, speeds[m], spacing),
                                 x=int(x[idx]), y=int(y[idx]), z=float(z[idx])))
        kind = ("start" if m == 0 else "ahead" if idx == k + 1 else
                "rendezvous" if idx == k else "waypoint")
        planned.append(PlannedWaypoint(items[-1].seq, float(times[m]),
                                       None if idx > k else int(idx), kind))
    items.append(MissionItem(seq=len(items), frame=frame, command=CMD_NAV_LOITER_UNLIM,
                             param3=f32(side * radius), x=int(x[k + 2]), y=int(y[k + 2]),
                             z=float(z[k + 2])))
    planned.append(PlannedWaypoint(items[-1].seq, float(times[-1]), None, "loiter"))
    return TimedMission(uav=uav_id, items=items, home=home, autopilot=o.autopilot,
                        altitude=o.altitude, planned=planned, cross_track_error=cross,
                        timing_error=timing, clearance=clearance, options=o)


def build_mission(plan: Plan, uav_id: int, autopilot: str = "ardupilot", altitude: str = "relative",
                  max_error: float | None = None, options: MissionOptions | None = None
                  ) -> list[MissionItem]:
    """The mission items of UAV `uav_id` (see the module docstring for the encoding).

    `autopilot`, `altitude` and `max_error` always apply; `options` sets the other knobs.
    """
    o = replace(options or MissionOptions(), autopilot=autopilot, altitude=altitude,
                max_error=max_error)
    return timed_mission(plan, uav_id, o).items


def final_ground_velocity(scenario: Any) -> np.ndarray:
    """(3,) ground velocity of the formation after the rendezvous (final state plus planned wind)."""
    fin = scenario.final
    return node_velocities(np.array([[0, 0, 0, fin.speed, fin.course, fin.flight_path_angle]]),
                           scenario.wind)[0]


def formation_leg(scenario: Any, p_rdv: np.ndarray, o: MissionOptions
                  ) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Ahead waypoint, loiter centre (local), loiter radius and side (+1 clockwise) of a UAV whose
    rendezvous point is `p_rdv`, for options with ahead_time and loiter_clockwise set."""
    assert o.ahead_time is not None and o.loiter_clockwise is not None
    vf = final_ground_velocity(scenario)
    p_ahead = np.asarray(p_rdv, dtype=float) + o.ahead_time * vf
    track = math.atan2(vf[1], vf[0])
    radius = o.loiter_radius or 1.25 * scenario.final.speed**2 / scenario.limits.accel_max[1]
    side = 1.0 if o.loiter_clockwise else -1.0
    p_loiter = p_ahead + side * radius * np.array([-math.sin(track), math.cos(track), 0.0])
    return p_ahead, p_loiter, float(radius), side


def after_rendezvous_clearance(scenario: Any, p_rdv: np.ndarray, p_ahead: np.ndarray,
                               p_loiter: np.ndarray, radius: float) -> float:
    """Smallest horizontal distance (m) from the formation leg (rendezvous point -> ahead waypoint)
    and the loiter circle to an obstacle's edge; negative when they cross one; inf without obstacles."""
    best = math.inf
    a, b, c = p_rdv[:2], p_ahead[:2], p_loiter[:2]
    d = b - a
    for ob in scenario.obstacles:
        q = np.asarray(ob.center, dtype=float)
        s = float(np.clip((q - a) @ d / max(float(d @ d), 1e-12), 0.0, 1.0))
        leg = float(np.linalg.norm(q - (a + s * d))) - ob.radius
        circle = abs(float(np.linalg.norm(q - c)) - radius) - ob.radius
        best = min(best, leg, circle)
    return best


def resolve_formation_leg(plan: Plan, options: MissionOptions) -> MissionOptions:
    """Options with ahead_time and loiter_clockwise set. Those left None are chosen for the whole
    formation (every UAV gets the same, so the formation stays a rigid translation): the longest
    ahead time of `AHEAD_TIMES` and the side (clockwise first) for which every UAV's formation leg
    and loiter circle clear the obstacles; if none does, the pair with the largest clearance."""
    options.check()
    if options.ahead_time is not None and options.loiter_clockwise is not None:
        return options
    aheads = [options.ahead_time] if options.ahead_time is not None else list(AHEAD_TIMES)
    sides = [options.loiter_clockwise] if options.loiter_clockwise is not None else [True, False]
    s = plan.scenario
    best, best_clearance = None, -math.inf
    for ahead in aheads:
        for side in sides:
            trial = replace(options, ahead_time=ahead, loiter_clockwise=side)
            clearance = math.inf
            for tr in plan.trajectories:
                p_ahead, p_loiter, radius, _ = formation_leg(s, tr.states[-1, :3], trial)
                clearance = min(clearance, after_rendezvous_clearance(s, tr.states[-1, :3], p_ahead,
                                                                      p_loiter, radius))
            if clearance >= 0:
                return trial
            if clearance > best_clearance:
                best, best_clearance = trial, clearance
    assert best is not None
    return best


def build_missions(plan: Plan, options: MissionOptions | None = None) -> dict[int, TimedMission]:
    """Every UAV's timed mission, by UAV id, in the plan's order (formation leg chosen once, see
    `resolve_formation_leg`). With `max_error`, a simplified mission must keep the plan's margins
    (`simplification_faults`); a UAV whose simplified path would not is given a waypoint at every
    node instead, and its mission says why (`TimedMission.unsimplified`)."""
    o = resolve_formation_leg(plan, options or MissionOptions())
    missions = {tr.id: timed_mission(plan, tr.id, o) for tr in plan.trajectories}
    if o.max_error is None:
        return missions
    every_node = replace(o, max_error=None)
    for _ in range(len(missions)):
        faults = simplification_faults(plan, missions)  # only UAVs that are still simplified
        if not faults:
            break
        for uav, why in faults.items():
            missions[uav] = replace(timed_mission(plan, uav, every_node), unsimplified=why)
    return missions


SIMPLIFICATION_DT = 0.1  # s between the samples of a simplified path
SIMPLIFICATION_TOLERANCE = 0.05  # m


def simplification_faults(plan: Plan, missions: dict[int, TimedMission]) -> dict[int, str]:
    """UAV id -> why its mission's timed polyline (straight legs between its waypoints, flown on
    their planned times) comes closer to another UAV than the plan's separation (R plus margin),
    or closer to an obstacle than its margin. Empty when every mission keeps them."""
    from rendezvous.planner.separation import required_separation

    s = plan.scenario
    trs = plan.trajectories
    t = np.arange(0.0, s.rendezvous_time + 1e-9, SIMPLIFICATION_DT)
    paths = []
    for tr in trs:
        nodes = missions[tr.id].nodes
        paths.append(np.column_stack([np.interp(t, tr.t[nodes], tr.states[nodes, c]) for c in range(3)]))
    p = np.array(paths)  # (N, M, 3)
    out: dict[int, str] = {}
    margin = s.limits.obstacle_margin
    for o_index, ob in enumerate(s.obstacles):
        clr = np.linalg.norm(p[:, :, :2] - np.array(ob.center), axis=-1) - ob.radius
        for i in range(len(trs)):
            m = int(np.argmin(clr[i]))
            if (clr[i, m] < margin - SIMPLIFICATION_TOLERANCE and trs[i].id not in out
                    and missions[trs[i].id].options.max_error is not None):
                out[trs[i].id] = (f"the simplified path comes {clr[i, m]:.1f} m from obstacle {o_index + 1} "
                                  f"at t = {t[m]:.1f} s (margin {margin:g} m)")
    need = required_separation(s, tuple(tr.point - 1 for tr in trs))
    for i in range(len(trs)):
        for j in range(i + 1, len(trs)):
            d = np.linalg.norm(p[i] - p[j], axis=-1)
            m = int(np.argmin(d))
            if d[m] < need[i, j] - SIMPLIFICATION_TOLERANCE:
                why = (f"the simplified paths of UAVs {trs[i].id} and {trs[j].id} come {d[m]:.1f} m apart "
                       f"at t = {t[m]:.1f} s (planned {need[i, j]:.1f} m)")
                for u in (trs[i].id, trs[j].id):
                    if missions[u].options.max_error is not None:
                        out.setdefault(u, why)
    return out
