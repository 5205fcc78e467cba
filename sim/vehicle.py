"""A SITL vehicle: a JSBSim aircraft flown by the tracking autopilot, as a MAVLink vehicle.

`SitlVehicle` implements `rendezvous.mav.vehicle.endpoint.VehicleHooks`, so a `VehicleEndpoint` in front of
it is
what a ground station talks to. It flies only what it received over MAVLink: when a mission is
accepted it recovers the schedule with `rendezvous.mav.missions.schedule.recover_schedule(items, home)`
(home = the
scenario origin) and, when started, builds the timed reference from it (`rendezvous.sim.reference`), with
its own velocity as the start velocity when it is at the first waypoint. Missions without any
DO_CHANGE_SPEED are flown at the speed the vehicle has when they are started.

Modes: LOITER (the default, also without a mission: a circle tangent to the current course) and
AUTO (fly the mission). MISSION_START, DO_SET_MODE AUTO, or DO_SET_MISSION_CURRENT in AUTO start
the timed path at the current item, at that item's scheduled time (item 1 -> t = 0); a
MISSION_START while the mission is already running (from its first or current item) resumes it. A new
mission arriving while flying AUTO makes it loiter until started again. It starts airborne and
armed; disarming in flight needs the force flag and cuts the engine.

Progress: every NAV item of the timed path is reported once, in order, with MISSION_ITEM_REACHED
(and a STATUSTEXT) when the aircraft passes it: when it crosses the plane through the waypoint
normal to the path, or starts moving away from it inside its acceptance radius (the closest
approach, not the edge of the radius: the report says when it was there); the first one at the
start. After the last
timed waypoint it loiters on the mission's final loiter circle (reported reached when it enters
it) or, without one, on a circle tangent to its course. The simulated clock is the fleet's
(`step(t)` is told the time); the endpoint's clock is only used for the protocol.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from rendezvous.mav.missions.items import (
    CMD_DO_CHANGE_SPEED,
    FRAME_MISSION,
    MISSION_TYPE_MISSION,
    SPEED_GROUNDSPEED,
    MissionItem,
)
from rendezvous.mav.missions.schedule import (
    LOITERS,
    POSITIONAL_NAV,
    Schedule,
    ScheduleError,
    recover_schedule,
)
from rendezvous.mav.vehicle.endpoint import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MISSION_STATE_ACTIVE,
    MISSION_STATE_COMPLETE,
    MISSION_STATE_NO_MISSION,
    MISSION_STATE_NOT_STARTED,
    MISSION_STATE_PAUSED,
    VehicleHooks,
    VehicleState,
)
from rendezvous.sim.aircraft import Aircraft, AircraftSample
from rendezvous.sim.autopilot import TRACK, Autopilot
from rendezvous.sim.localframe import LocalFrame
from rendezvous.sim.reference import TimedReference, reference_from_schedule, timed_waypoints

MODES = ("AUTO", "LOITER")
DEFAULT_LOITER_RADIUS = 150.0  # m
START_NEAR = 50.0  # m: within this of the first waypoint at start, our velocity starts the path


@dataclass
class NavPoint:
    """A NAV item of the timed path, in local coordinates."""

    seq: int
    command: int
    x: float
    y: float
    h: float
    t: float  # scheduled time (s)
    acceptance: float  # m
    loiter_radius: float = 0.0  # signed, > 0 clockwise
    dx: float = 0.0  # horizontal unit direction of the path at the point
    dy: float = 0.0
    timed: bool = True  # on the timed reference (a waypoint), not a loiter


@dataclass
class ReachedEvent:
    t: float  # simulated time (s)
    seq: int
    distance: float  # m from the item's position when reported (horizontal)


@dataclass
class VehicleLog:
    reached: list[ReachedEvent] = field(default_factory=list)
    events: list[tuple[float, str, object]] = field(default_factory=list)  # (t, kind, value)


class SitlVehicle(VehicleHooks):
    """One simulated UAV behind a MAVLink endpoint (see the module docstring)."""

    def __init__(self, uav_id: int, aircraft: Aircraft, autopilot: Autopilot, frame: LocalFrame,
                 home: tuple[float, float, float]) -> None:
        self.uav_id = uav_id
        self.aircraft = aircraft
        self.autopilot = autopilot
        self.frame = frame
        self.home = home
        self.dt = aircraft.dt
        self.sample = AircraftSample()
        self.t = 0.0
        self.x = self.y = self.h = 0.0
        self.controls = (0.0, 0.0, 0.0, aircraft.trimmed.throttle)
        self.mode = "LOITER"
        self.armed = True
        self.items: list[MissionItem] = []
        self.schedule: Schedule | None = None
        self.reference: TimedReference | None = None
        self.nav: list[NavPoint] = []
        self.next_nav = 0
        self.mission_state = MISSION_STATE_NO_MISSION
        self.started = False  # a start was received for the current mission
        self.start_time: float | None = None
        self.log = VehicleLog()
        self._last_dist = math.inf  # distance to the next waypoint at the previous step
        self.sense()
        self.loiter_here()

    # -- per step ------------------------------------------------------------------------------

    def sense(self) -> None:
        s = self.aircraft.sense(self.sample)
        self.x, self.y, self.h = self.frame.to_local(s.lat, s.lon, s.alt)

    def control(self) -> None:
        """Compute and apply the controls for the current state (before the aircraft steps)."""
        s = self.sample
        c = self.autopilot.update(self.t, self.x, self.y, self.h, s.vn, s.ve, -s.vd, s)
        if not self.armed:
            c = (c[0], c[1], c[2], 0.0)
        self.controls = c
        self.aircraft.command(*c)

    def advance(self, t: float) -> None:
        """The aircraft has stepped to time t: sense and update mission progress."""
        self.t = t
        self.sense()
        if self.mode == "AUTO" and self.mission_state == MISSION_STATE_ACTIVE:
            self._progress()

    # -- mission progress --------------------------------------------------------------------

    def _progress(self) -> None:
        if self.reference is None:
            return
        while self.next_nav < len(self.nav):
            p = self.nav[self.next_nav]
            if not p.timed:  # the final loiter: entered once the timed path is done
                self._reach(p)
                self._enter_final_loiter(p)
                return
            ex, ey = self.x - p.x, self.y - p.y
            dist = math.hypot(ex, ey)
            closest = dist <= p.acceptance and dist > self._last_dist  # moving away inside the radius
            self._last_dist = dist
            if not closest and ex * p.dx + ey * p.dy < 0.0:
                return
            self._reach(p)
            self._last_dist = math.inf
            if self.next_nav >= len(self.nav):  # the path ended with a waypoint
                self.mission_state = MISSION_STATE_COMPLETE
                self.loiter_here()

    def _reach(self, p: NavPoint) -> None:
        dist = math.hypot(self.x - p.x, self.y - p.y)
        if not p.timed:  # a loiter: how far from its circle
            dist = abs(dist - (abs(p.loiter_radius) or DEFAULT_LOITER_RADIUS))
        self.log.reached.append(ReachedEvent(self.t, p.seq, dist))
        self.next_nav += 1
        if self.endpoint is not None:
            self.endpoint.item_reached(p.seq)
            self.endpoint.statustext(f"Reached waypoint #{p.seq} dist {dist:.0f}m")

    def _enter_final_loiter(self, p: NavPoint) -> None:
        radius = abs(p.loiter_radius) if p.loiter_radius else DEFAULT_LOITER_RADIUS
        direction = -1 if p.loiter_radius < 0 else 1
        wps = timed_waypoints(self.schedule) if self.schedule is not None else []
        speed = None
        if wps:
            speed = wps[-1].airspeed or wps[-1].groundspeed or None
        self.autopilot.loiter((p.x, p.y), p.h, radius, direction, speed)

    def loiter_here(self) -> None:
        """Circle tangent to the current course (clockwise), at the current altitude and speed."""
        s = self.sample
        chi = math.atan2(s.ve, s.vn)
        r = DEFAULT_LOITER_RADIUS
        center = (self.x - r * math.sin(chi), self.y + r * math.cos(chi))
        self.autopilot.loiter(center, self.h, r, 1, s.airspeed)

    # -- missions ------------------------------------------------------------------------------

    def _schedule_of(self, items: list[MissionItem]) -> Schedule | None:
        try:
            return recover_schedule(items, self.home)
        except ScheduleError:
            pass
        # an untimed mission: fly it at the current ground speed
        mission = sorted((it for it in items if it.mission_type == MISSION_TYPE_MISSION),
                         key=lambda it: it.seq)
        first = next((i for i, it in enumerate(mission) if it.command in POSITIONAL_NAV), None)
        if first is None:
            return None
        speed = max(math.hypot(self.sample.vn, self.sample.ve), 1.0)
        timed = [*mission[:first + 1],
                 MissionItem(seq=mission[first].seq, frame=FRAME_MISSION, command=CMD_DO_CHANGE_SPEED,
                             param1=float(SPEED_GROUNDSPEED), param2=speed, param3=-1.0),
                 *mission[first + 1:]]
        try:
            return recover_schedule(timed, self.home)
        except ScheduleError:
            return None

    def _nav_points(self, schedule: Schedule, reference: TimedReference | None) -> list[NavPoint]:
        out = []
        ref_seqs = set(reference.seqs) if reference is not None else set()
        for w in schedule.waypoints:
            x, y, h = self.frame.to_local(w.lat, w.lon, w.alt_amsl)
            loiter = w.command in LOITERS
            if reference is not None and not loiter and w.seq not in ref_seqs:
                continue  # a waypoint the reference dropped (same time or place as the previous)
            p = NavPoint(w.seq, w.command, x, y, h, w.t, max(w.acceptance_radius, 1.0),
                         w.loiter_radius, timed=not loiter)
            if reference is not None and not loiter:
                r = reference.at(w.t)
                n = math.hypot(r[3], r[4])
                if n > 1e-6:
                    p.dx, p.dy = r[3] / n, r[4] / n
            out.append(p)
            if loiter:
                break
        return out

    def _start(self, first_seq: int | None) -> int:
        """Start (or restart) the timed path at NAV item `first_seq` (None: the first)."""
        if not self.items:
            return MAV_RESULT_DENIED
        if not self.armed:
            return MAV_RESULT_DENIED
        schedule = self._schedule_of(self.items)
        if schedule is None or not schedule.waypoints:
            return MAV_RESULT_FAILED
        wps = timed_waypoints(schedule)
        s = self.sample
        start_velocity = None
        if wps:
            x0, y0, h0 = self.frame.to_local(wps[0].lat, wps[0].lon, wps[0].alt_amsl)
            if math.hypot(self.x - x0, self.y - y0) < START_NEAR and (first_seq is None
                                                                      or first_seq <= wps[0].seq):
                start_velocity = (s.vn, s.ve, -s.vd)
        reference = reference_from_schedule(schedule, self.frame, start_velocity)
        self.schedule = schedule
        self.reference = reference
        self.nav = self._nav_points(schedule, reference)
        if not self.nav:
            return MAV_RESULT_FAILED
        index = 0
        if first_seq is not None:
            later = [i for i, p in enumerate(self.nav) if p.seq >= first_seq]
            index = later[0] if later else len(self.nav) - 1
        self.next_nav = index
        self.mode = "AUTO"
        self.mission_state = MISSION_STATE_ACTIVE
        self.started = True
        self.start_time = self.t
        self._last_dist = math.inf
        p = self.nav[index]
        self.log.events.append((self.t, "start", p.seq))
        if reference is None:  # a single waypoint: circle it (no timed path to report along)
            last = self.nav[-1]
            self._enter_final_loiter(last if not last.timed else replace(last, loiter_radius=0.0))
            return MAV_RESULT_ACCEPTED
        if p.timed:
            self.autopilot.track(reference, self.t - p.t, tau=p.t)
            if index == 0 and start_velocity is not None:
                self._reach(p)  # it is at the first waypoint now
        self._progress()
        return MAV_RESULT_ACCEPTED

    # -- VehicleHooks --------------------------------------------------------------------------

    def vehicle_state(self, now: float) -> VehicleState:
        s = self.sample
        current = self.nav[min(self.next_nav, len(self.nav) - 1)].seq if self.nav else \
            self._first_nav_seq()
        return VehicleState(lat=s.lat, lon=s.lon, alt_amsl=s.alt, vn=s.vn, ve=s.ve, vd=s.vd,
                            roll=s.phi, pitch=s.theta, yaw=s.psi, rollspeed=s.p, pitchspeed=s.q,
                            yawspeed=s.r, airspeed=s.airspeed, throttle=self.controls[3],
                            mode=self.mode, armed=self.armed, mission_current=current,
                            mission_state=self.mission_state, home=self.home)

    def _first_nav_seq(self) -> int:
        for it in self.items:
            if it.current:
                return it.seq
        return 0

    def on_mission_changed(self, mission_type: int, items: list[MissionItem], now: float) -> None:
        if mission_type != MISSION_TYPE_MISSION:
            return
        self.items = list(items)
        self.log.events.append((self.t, "mission", len(items)))
        self.nav, self.next_nav, self.reference = [], 0, None
        self.schedule = self._schedule_of(self.items) if items else None
        self.started = False
        self.mission_state = MISSION_STATE_NOT_STARTED if items else MISSION_STATE_NO_MISSION
        if self.mode == "AUTO":
            self.mode = "LOITER"
            self.loiter_here()

    def on_set_mode(self, mode: str, now: float) -> bool:
        if mode not in MODES:
            return False
        self.log.events.append((self.t, "mode", mode))
        if mode == "AUTO":
            if self.mode == "AUTO" and self.mission_state == MISSION_STATE_ACTIVE:
                return True
            first = self.nav[self.next_nav].seq if self.nav and self.next_nav < len(self.nav) else None
            return self._start(first) == MAV_RESULT_ACCEPTED
        if self.mode == "AUTO" and self.mission_state == MISSION_STATE_ACTIVE:
            self.mission_state = MISSION_STATE_PAUSED
        self.mode = "LOITER"
        if self.autopilot.mode == TRACK:
            self.loiter_here()
        return True

    def on_arm(self, arm: bool, force: bool, now: float) -> int:
        if arm:
            self.armed = True
            return MAV_RESULT_ACCEPTED
        if not force:
            return MAV_RESULT_DENIED  # flying: disarming needs the force flag
        self.armed = False
        self.log.events.append((self.t, "disarm", True))
        return MAV_RESULT_ACCEPTED

    def on_mission_start(self, first: int, last: int, now: float) -> int:
        if self.mode == "AUTO" and self.mission_state == MISSION_STATE_ACTIVE and (
                first <= 0 or first == self.mission_seq):
            return MAV_RESULT_ACCEPTED  # already flying it: carry on (start or resume)
        return self._start(first if first > 0 else None)

    def on_set_current(self, seq: int, now: float) -> bool:
        if not any(it.seq == seq for it in self.items):
            return False
        self.log.events.append((self.t, "current", seq))
        if self.mode == "AUTO":
            return self._start(seq) == MAV_RESULT_ACCEPTED
        if self.nav:
            later = [i for i, p in enumerate(self.nav) if p.seq >= seq]
            self.next_nav = later[0] if later else len(self.nav) - 1
        return True

    @property
    def mission_seq(self) -> int:
        """The current mission item (what MISSION_CURRENT reports)."""
        if self.nav:
            return self.nav[min(self.next_nav, len(self.nav) - 1)].seq
        return self._first_nav_seq()

