"""A SITL vehicle: a JSBSim aircraft flown by the tracking autopilot, as a MAVLink vehicle that
behaves like ArduPlane where a ground station can tell.

`SitlVehicle` implements `rendezvous.mav.vehicle.endpoint.VehicleHooks`, so a `VehicleEndpoint` in
front of it is what a ground station talks to. It flies only what it received over MAVLink: when
a mission is started it recovers the schedule with
`rendezvous.mav.missions.schedule.recover_schedule(items, home)` (home = the scenario origin) and
builds the timed reference from it (`rendezvous.sim.reference`), with its own velocity as the
start velocity when it is at the first waypoint. With `home_item` (ArduPilot, set by the fleet)
mission item 0 is the home position and is never flown. A mission without any DO_CHANGE_SPEED is
flown at AIRSPEED_CRUISE along its waypoints, from where the aircraft is (ArduPlane flies the
first leg from its position).

Parameters (`parameters()`, ArduPlane names, `rendezvous.sim.parameters`) act at once on what the
autopilot uses: the airspeed band and cruise, bank and pitch limits, waypoint and loiter radii,
the RTL circle, the fence.

Modes (ArduPlane's meaning): AUTO (fly the mission), LOITER (circle tangent to the current
course), RTL (fly to the nearest rally point or home and circle it at RTL_ALTITUDE), GUIDED
(circle where it is until DO_REPOSITION or a guided "fly to" gives a point, then circle that).
MANUAL, FBWA and the other stick modes need a pilot and are refused. Every mode change returns
the airspeed to AIRSPEED_CRUISE. MISSION_START, AUTO or DO_SET_MISSION_CURRENT in AUTO start the
timed path at the current item, at that item's scheduled time; a MISSION_START while the mission
already runs resumes it. A new mission accepted while flying AUTO is flown on at once from the
current item (clamped to the new mission), without leaving AUTO. DO_CHANGE_SPEED in AUTO flies
the rest of the mission from where the aircraft is at that speed (until the mission's next speed
item); in the other modes it sets the circling speed until the next mode change. It starts
airborne and armed; disarming in flight needs the force flag and cuts the engine.

Fence: fence items (circles, polygons: `rendezvous.sim.geofence`) are checked while FENCE_ENABLE
is 1 (or DO_FENCE_ENABLE 1); a breach is reported (STATUSTEXT, SYS_STATUS fence health,
FENCE_STATUS) and acted on by FENCE_ACTION: 0 report only, 1 RTL, 6/7 GUIDED to home.

Progress: every NAV item of the path is reported once, in order, with MISSION_ITEM_REACHED (and
a STATUSTEXT) as ArduPlane does: when the aircraft comes within the item's acceptance radius
(param2, or WP_RADIUS when 0), or passes it: crosses the line through it perpendicular to the leg
that leads to it while it is on the timed path (within ON_PATH of the path's point) and the path
is past it too; the first one at the start when the aircraft is there. So an aircraft flying
towards a far first waypoint (or towards the path from elsewhere) reports nothing until it gets
there. After the last timed waypoint it loiters on the
mission's final loiter circle (reported reached when it enters it) or, without one, on a circle
tangent to its course. The simulated clock is the fleet's (`step(t)` is told the time); the
endpoint's clock is only used for the protocol.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rendezvous.mav.missions.items import (
    CMD_DO_CHANGE_SPEED,
    FRAME_GLOBAL,
    FRAME_MISSION,
    MISSION_TYPE_FENCE,
    MISSION_TYPE_MISSION,
    MISSION_TYPE_RALLY,
    MissionItem,
)
from rendezvous.mav.missions.schedule import (
    LOITERS,
    POSITIONAL_NAV,
    RELATIVE_FRAMES,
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
    FenceState,
    NavOutput,
    RepositionTarget,
    VehicleHooks,
    VehicleState,
)
from rendezvous.mav.vehicle.params import ParameterTable
from rendezvous.sim.aircraft import Aircraft, AircraftSample
from rendezvous.sim.autopilot import TRACK, Autopilot
from rendezvous.sim.geofence import Geofence
from rendezvous.sim.localframe import LocalFrame
from rendezvous.sim.parameters import FENCE_REPORT, FENCE_RTL, sitl_parameters
from rendezvous.sim.reference import TimedReference, reference_from_schedule, timed_waypoints

MODES = ("AUTO", "LOITER", "RTL", "GUIDED")
DEFAULT_LOITER_RADIUS = 150.0  # m, when WP_LOITER_RAD is 0
START_NEAR = 50.0  # m: within this of the first waypoint at start, our velocity starts the path
ON_PATH = 60.0  # m: within this of the timed path's point the aircraft is on the path
FENCE_CHECK_STEPS = 10  # the fence is checked every this many simulation steps
SEVERITY_WARNING = mavlink2.MAV_SEVERITY_WARNING
SEVERITY_CRITICAL = mavlink2.MAV_SEVERITY_CRITICAL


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
    dx: float = 0.0  # horizontal unit direction of the leg that leads to the point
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
                 home: tuple[float, float, float], home_item: bool = False) -> None:
        self.uav_id = uav_id
        self.aircraft = aircraft
        self.autopilot = autopilot
        self.frame = frame
        self.home = home
        self.home_item = home_item  # mission item 0 is the home position (ArduPilot)
        self.dt = aircraft.dt
        self.sample = AircraftSample()
        self.t = 0.0
        self.steps = 0
        self.x = self.y = self.h = 0.0
        self.controls = (0.0, 0.0, 0.0, aircraft.trimmed.throttle)
        self.mode = "LOITER"
        self.armed = True
        self.items: list[MissionItem] = []
        self.rally: list[MissionItem] = []
        self.schedule: Schedule | None = None
        self.reference: TimedReference | None = None
        self.nav: list[NavPoint] = []
        self.next_nav = 0
        self.mission_state = MISSION_STATE_NO_MISSION
        self.started = False  # a start was received for the current mission
        self.start_time: float | None = None
        self.speed_cmd: float | None = None  # DO_CHANGE_SPEED outside AUTO, until the next mode change
        self.pending_current: int | None = None  # set current before the mission was started
        self.target: tuple[float, float, float] | None = None  # RTL / GUIDED circle centre, local
        self.fence = Geofence()
        self.fence_breached = False
        self.fence_breaches = 0
        self.fence_breach_time = 0.0
        self._now = 0.0  # endpoint clock of the last hook call
        self.log = VehicleLog()
        self.params = ParameterTable(sitl_parameters(autopilot.cfg, uav_id), on_set=self._param_changed)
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
        """The aircraft has stepped to time t: sense and update mission progress and the fence."""
        self.t = t
        self.steps += 1
        self.sense()
        if self.mode == "AUTO" and self.mission_state == MISSION_STATE_ACTIVE:
            self._progress()
        if self.steps % FENCE_CHECK_STEPS == 0 and self.params["FENCE_ENABLE"] >= 1:
            self._check_fence()

    # -- speeds and radii from the parameters -----------------------------------------------------

    def _cruise(self) -> float:
        return self.params["AIRSPEED_CRUISE"]

    def _mode_speed(self) -> float:
        return self.speed_cmd if self.speed_cmd is not None else self._cruise()

    def _loiter_radius(self, radius: float = 0.0) -> tuple[float, int]:
        """(radius, direction) of a circle: `radius` if set (signed), else WP_LOITER_RAD."""
        r = radius if radius else self.params["WP_LOITER_RAD"]
        return (abs(r) or DEFAULT_LOITER_RADIUS), (-1 if r < 0 else 1)

    def _param_changed(self, name: str, value: float) -> None:
        ap = self.autopilot
        self.log.events.append((self.t, "param", (name, value)))
        if name == "AIRSPEED_MIN":
            ap.cfg = replace(ap.cfg, speed_min=value)
        elif name == "AIRSPEED_MAX":
            ap.cfg = replace(ap.cfg, speed_max=value)
        elif name == "ROLL_LIMIT_DEG":
            ap.cfg = replace(ap.cfg, bank_max=math.radians(value))
        elif name == "PTCH_LIM_MAX_DEG":
            ap.cfg = replace(ap.cfg, pitch_max=math.radians(value))
        elif name == "PTCH_LIM_MIN_DEG":
            ap.cfg = replace(ap.cfg, pitch_min=math.radians(value))
        elif name == "FENCE_ENABLE" and value < 1 and self.fence_breached:
            self.fence_breached = False
        if ap.mode != TRACK and name in ("AIRSPEED_MIN", "AIRSPEED_MAX", "AIRSPEED_CRUISE"):
            ap.loiter(ap.loiter_center, ap.loiter_altitude, airspeed=self._mode_speed())
        if ap.mode != TRACK and name == "WP_LOITER_RAD" and self.mode in ("LOITER", "GUIDED"):
            r, d = self._loiter_radius()
            ap.loiter(ap.loiter_center, ap.loiter_altitude, r, d)
        if name in ("RTL_RADIUS", "RTL_ALTITUDE", "WP_LOITER_RAD") and self.mode == "RTL":
            self._fly_rtl()

    def parameters(self) -> ParameterTable:
        return self.params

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
            if math.hypot(self.x - p.x, self.y - p.y) > p.acceptance and not self._passed(p):
                return
            self._reach(p)
            if self.next_nav >= len(self.nav):  # the path ended with a waypoint
                self.mission_state = MISSION_STATE_COMPLETE
                self.loiter_here()

    def _passed(self, p: NavPoint) -> bool:
        """Outside its radius, the current waypoint counts as passed when the aircraft is on the
        timed path (within ON_PATH of the path's point), the path is past the waypoint (the
        reference clock), and the aircraft is past the line through it or the path already on a
        later leg. An aircraft still flying towards the path from far away has passed nothing."""
        ap = self.autopilot
        if ap.mode != TRACK or ap.reference is None or ap.tau < p.t - 1e-9:
            return False
        r = ap.reference.at(ap.tau)
        if math.hypot(r[0] - self.x, r[1] - self.y) > ON_PATH:
            return False
        if (self.x - p.x) * p.dx + (self.y - p.y) * p.dy >= 0.0:
            return True
        later = self.nav[self.next_nav + 1] if self.next_nav + 1 < len(self.nav) else None
        return later is not None and later.timed and ap.tau >= later.t

    def _reach(self, p: NavPoint) -> None:
        dist = math.hypot(self.x - p.x, self.y - p.y)
        if not p.timed:  # a loiter: how far from its circle
            dist = abs(dist - self._loiter_radius(p.loiter_radius)[0])
        self.log.reached.append(ReachedEvent(self.t, p.seq, dist))
        self.next_nav += 1
        if self.endpoint is not None:
            self.endpoint.item_reached(p.seq)
            self.endpoint.statustext(f"Reached waypoint #{p.seq} dist {dist:.0f}m")

    def _enter_final_loiter(self, p: NavPoint) -> None:
        radius, direction = self._loiter_radius(p.loiter_radius)
        wps = timed_waypoints(self.schedule) if self.schedule is not None else []
        speed = None
        if wps:
            speed = wps[-1].airspeed or wps[-1].groundspeed or None
        self.autopilot.loiter((p.x, p.y), p.h, radius, direction, speed)

    def loiter_here(self) -> None:
        """Circle tangent to the current course (WP_LOITER_RAD), at the current altitude and the
        mode's airspeed."""
        s = self.sample
        chi = math.atan2(s.ve, s.vn)
        r, d = self._loiter_radius()
        center = (self.x - d * r * math.sin(chi), self.y + d * r * math.cos(chi))
        self.target = None
        self.autopilot.loiter(center, self.h, r, d, self._mode_speed())

    # -- missions ------------------------------------------------------------------------------

    def _mission(self) -> list[MissionItem]:
        """The mission items that can be flown, in seq order (ArduPilot's home item left out)."""
        mission = sorted((it for it in self.items if it.mission_type == MISSION_TYPE_MISSION),
                         key=lambda it: it.seq)
        return [it for it in mission if not (self.home_item and it.seq == 0)]

    def _here_items(self, speed_type: int, speed: float) -> list[MissionItem]:
        """A waypoint where the aircraft is and a speed item: the start of a path flown from here."""
        s = self.sample
        here = MissionItem(seq=-1, frame=FRAME_GLOBAL, command=mavlink2.MAV_CMD_NAV_WAYPOINT,
                           x=int(round(s.lat * 1e7)), y=int(round(s.lon * 1e7)), z=float(s.alt))
        change = MissionItem(seq=-1, frame=FRAME_MISSION, command=CMD_DO_CHANGE_SPEED,
                             param1=float(speed_type), param2=float(speed), param3=-1.0)
        return [here, change]

    def _schedule_of(self, items: list[MissionItem], first_seq: int | None = None,
                     speed: tuple[int, float] | None = None) -> tuple[Schedule | None, bool]:
        """(schedule, from_here). A timed mission's own schedule unless `speed` is given; an
        untimed one (or with `speed`) flown from the aircraft's position along the items from
        `first_seq` at that speed (default: AIRSPEED_CRUISE)."""
        mission = [it for it in items if it.mission_type == MISSION_TYPE_MISSION]
        if speed is None:
            try:
                return recover_schedule(mission, self.home), False
            except ScheduleError:
                pass
        rest = [it for it in mission if first_seq is None or it.seq >= first_seq]
        if not any(it.command in POSITIONAL_NAV for it in rest):
            return None, False
        kind, value = speed if speed is not None else (mavlink2.SPEED_TYPE_AIRSPEED, self._cruise())
        try:
            return recover_schedule([*self._here_items(kind, value), *rest], self.home), True
        except ScheduleError:
            return None, False

    def _nav_points(self, schedule: Schedule, reference: TimedReference | None) -> list[NavPoint]:
        out: list[NavPoint] = []
        ref_seqs = set(reference.seqs) if reference is not None else set()
        prev: tuple[float, float] | None = None
        for w in schedule.waypoints:
            x, y, h = self.frame.to_local(w.lat, w.lon, w.alt_amsl)
            loiter = w.command in LOITERS
            if reference is not None and not loiter and w.seq not in ref_seqs:
                continue  # a waypoint the reference dropped (same time or place as the previous)
            if w.seq < 0:  # where a path flown from here starts
                prev = (x, y)
                continue
            radius = w.acceptance_radius if w.acceptance_radius > 0 else self.params["WP_RADIUS"]
            p = NavPoint(w.seq, w.command, x, y, h, w.t, max(radius, 1.0), w.loiter_radius,
                         timed=not loiter)
            if not loiter:
                if prev is not None and math.hypot(x - prev[0], y - prev[1]) > 1e-6:
                    n = math.hypot(x - prev[0], y - prev[1])
                    p.dx, p.dy = (x - prev[0]) / n, (y - prev[1]) / n
                elif reference is not None:
                    r = reference.at(w.t)
                    n = math.hypot(r[3], r[4])
                    if n > 1e-6:
                        p.dx, p.dy = r[3] / n, r[4] / n
            prev = (x, y)
            out.append(p)
            if loiter:
                break
        return out

    def _start(self, first_seq: int | None, speed: tuple[int, float] | None = None) -> int:
        """Start (or restart) the path at NAV item `first_seq` (None: the first); with `speed`,
        fly the rest of the mission from here at that (speed type, speed)."""
        mission = self._mission()
        if not mission:
            return MAV_RESULT_DENIED
        if not self.armed:
            return MAV_RESULT_DENIED
        schedule, from_here = self._schedule_of(mission, first_seq, speed)
        if schedule is None or not schedule.waypoints:
            return MAV_RESULT_FAILED
        wps = timed_waypoints(schedule)
        s = self.sample
        start_velocity = None  # from here: the path starts towards the first waypoint
        if not from_here and wps:
            x0, y0, h0 = self.frame.to_local(wps[0].lat, wps[0].lon, wps[0].alt_amsl)
            if math.hypot(self.x - x0, self.y - y0) < START_NEAR and (first_seq is None
                                                                      or first_seq <= wps[0].seq):
                start_velocity = (s.vn, s.ve, -s.vd)
        reference = reference_from_schedule(schedule, self.frame, start_velocity)
        nav = self._nav_points(schedule, reference)
        if not nav:
            return MAV_RESULT_FAILED
        self.schedule = schedule
        self.reference = reference
        self.nav = nav
        index = 0
        if first_seq is not None and not from_here:
            later = [i for i, p in enumerate(self.nav) if p.seq >= first_seq]
            index = later[0] if later else len(self.nav) - 1
        self.next_nav = index
        self.mode = "AUTO"
        self.mission_state = MISSION_STATE_ACTIVE
        self.started = True
        self.start_time = self.t
        self.target = None
        p = self.nav[index]
        at_start = start_velocity is not None and index == 0
        self.log.events.append((self.t, "start", p.seq))
        if reference is None:  # a single waypoint: circle it (no timed path to report along)
            last = self.nav[-1]
            if last.timed and math.hypot(self.x - last.x, self.y - last.y) <= last.acceptance:
                self._reach(last)  # it is there already
                self.mission_state = MISSION_STATE_COMPLETE
            self._enter_final_loiter(last if not last.timed else replace(last, loiter_radius=0.0))
            return MAV_RESULT_ACCEPTED
        if from_here:  # the path's clock starts here, at its start point (t = 0)
            self.autopilot.track(reference, self.t, tau=0.0)
        elif p.timed:
            self.autopilot.track(reference, self.t - p.t, tau=p.t)
            if at_start:
                self._reach(p)  # it is at the first waypoint now
        self._progress()
        return MAV_RESULT_ACCEPTED

    def _pause(self) -> None:
        if self.mode == "AUTO" and self.mission_state == MISSION_STATE_ACTIVE:
            self.mission_state = MISSION_STATE_PAUSED

    # -- RTL, GUIDED, fence ------------------------------------------------------------------------

    def _rtl_point(self) -> tuple[float, float, float | None]:
        """Local (x, y) of the nearest rally point, or home; its altitude (None: RTL_ALTITUDE)."""
        best: tuple[float, float, float | None] = (0.0, 0.0, None)
        best_d = math.hypot(self.x, self.y)
        for it in self.rally:
            alt = float(it.z) + (self.home[2] if it.frame in RELATIVE_FRAMES else 0.0)
            x, y, h = self.frame.to_local(it.lat, it.lon, alt)
            d = math.hypot(self.x - x, self.y - y)
            if d < best_d:
                best, best_d = (x, y, h), d
        return best

    def _fly_rtl(self) -> None:
        x, y, h = self._rtl_point()
        if h is None:
            alt = self.params["RTL_ALTITUDE"]
            h = self.h if alt < 0 else alt
        r, d = self._loiter_radius(self.params["RTL_RADIUS"])
        self.target = (x, y, h)
        self.autopilot.loiter((x, y), h, r, d, self._mode_speed())

    def _fly_to(self, x: float, y: float, h: float, radius: float = 0.0) -> None:
        r, d = self._loiter_radius(radius)
        self.target = (x, y, h)
        self.autopilot.loiter((x, y), h, r, d, self._mode_speed())

    def _check_fence(self) -> None:
        if self.fence.empty:
            return
        breached = self.fence.breached(self.x, self.y)
        if breached == self.fence_breached:
            return
        self.fence_breached = breached
        if not breached:
            self._say("Fence breach cleared", SEVERITY_WARNING)
            return
        self.fence_breaches += 1
        self.fence_breach_time = self._now
        self.log.events.append((self.t, "fence_breach", self.mode))
        action = int(self.params["FENCE_ACTION"])
        self._say("Fence breached", SEVERITY_CRITICAL)
        if action == FENCE_REPORT:
            return
        self._pause()
        self.speed_cmd = None
        if action == FENCE_RTL:
            if self.mode != "RTL":
                self.mode = "RTL"
                self._fly_rtl()
        else:  # guided to home (ArduPlane: the fence return point, home without one)
            self.mode = "GUIDED"
            alt = self.params["RTL_ALTITUDE"]
            self._fly_to(0.0, 0.0, self.h if alt < 0 else alt)

    def _say(self, text: str, severity: int = mavlink2.MAV_SEVERITY_INFO) -> None:
        if self.endpoint is not None:
            self.endpoint.statustext(text, severity)

    # -- VehicleHooks --------------------------------------------------------------------------

    def vehicle_state(self, now: float) -> VehicleState:
        self._now = now
        s = self.sample
        wn, we = self.autopilot.wind
        return VehicleState(lat=s.lat, lon=s.lon, alt_amsl=s.alt, vn=s.vn, ve=s.ve, vd=s.vd,
                            roll=s.phi, pitch=s.theta, yaw=s.psi, rollspeed=s.p, pitchspeed=s.q,
                            yawspeed=s.r, airspeed=s.airspeed, throttle=self.controls[3],
                            mode=self.mode, armed=self.armed, mission_current=self.mission_seq,
                            mission_state=self.mission_state, home=self.home,
                            in_air=self.h > 2.0 or math.hypot(s.vn, s.ve) > 5.0,
                            wind=(wn, we, 0.0))

    def current_item(self, now: float) -> int:
        return self.mission_seq

    def fence_state(self, now: float) -> FenceState:
        return FenceState(present=not self.fence.empty, enabled=self.params["FENCE_ENABLE"] >= 1,
                          breached=self.fence_breached, breach_count=self.fence_breaches,
                          breach_time=self.fence_breach_time, breach_type=mavlink2.FENCE_BREACH_BOUNDARY)

    def nav_output(self, now: float) -> NavOutput:
        ap = self.autopilot
        s = self.sample
        if ap.mode == TRACK and ap.reference is not None:
            r = ap.reference.at(ap.tau)
            p = self.nav[min(self.next_nav, len(self.nav) - 1)] if self.nav else None
            tx, ty, th = (p.x, p.y, p.h) if p is not None else (r[0], r[1], r[2])
            ex, ey = r[0] - self.x, r[1] - self.y
            vr = math.hypot(r[3], r[4])
            xtrack = (-ex * r[4] + ey * r[3]) / vr if vr > 1e-6 else 0.0
            return NavOutput(ap.bank_cmd, ap.gamma_cmd, math.atan2(r[4], r[3]),
                             math.atan2(ty - self.y, tx - self.x), math.hypot(tx - self.x, ty - self.y),
                             th - self.h, vr - math.hypot(s.vn, s.ve), xtrack)
        cx, cy = ap.loiter_center
        rho = math.hypot(self.x - cx, self.y - cy)
        bearing = math.atan2(self.y - cy, self.x - cx)
        return NavOutput(ap.bank_cmd, ap.gamma_cmd, bearing + ap.loiter_direction * 0.5 * math.pi,
                         math.atan2(cy - self.y, cx - self.x), rho, ap.loiter_altitude - self.h,
                         ap.loiter_speed - s.airspeed, rho - ap.loiter_radius)

    def _first_nav_seq(self) -> int:
        for it in self.items:
            if it.current and not (self.home_item and it.seq == 0):
                return it.seq
        return 1 if self.home_item and len(self.items) > 1 else 0

    def on_mission_changed(self, mission_type: int, items: list[MissionItem], now: float) -> None:
        self._now = now
        if mission_type == MISSION_TYPE_FENCE:
            self.fence = Geofence.from_items(items, self.frame)
            self.fence_breached = False
            if self.params["FENCE_ENABLE"] >= 1:
                self._check_fence()
            return
        if mission_type == MISSION_TYPE_RALLY:
            self.rally = list(items)
            return
        if mission_type != MISSION_TYPE_MISSION:
            return
        flying = self.mode == "AUTO" and self.mission_state == MISSION_STATE_ACTIVE
        current = self.mission_seq
        self.items = list(items)
        self.log.events.append((self.t, "mission", len(items)))
        self.nav, self.next_nav, self.reference = [], 0, None
        self.pending_current = None
        self.schedule = self._schedule_of(self._mission())[0] if items else None
        self.started = False
        self.mission_state = MISSION_STATE_NOT_STARTED if items else MISSION_STATE_NO_MISSION
        if flying and items:
            # ArduPlane carries on in AUTO with the new mission, from the current item
            seq = current if 0 <= current < len(items) else self._first_nav_seq()
            if self._start(seq) == MAV_RESULT_ACCEPTED:
                self._say(f"New mission: flying on from #{self.mission_seq}")
                return
        if self.mode == "AUTO":
            self.mode = "LOITER"
            self.loiter_here()

    def on_set_mode(self, mode: str, now: float) -> bool:
        self._now = now
        if mode not in MODES:
            self._say(f"Mode {mode} not available in SITL", SEVERITY_WARNING)
            return False
        self.log.events.append((self.t, "mode", mode))
        if mode == "AUTO":
            if self.mode == "AUTO" and self.mission_state == MISSION_STATE_ACTIVE:
                return True
            self.speed_cmd = None
            first = self.nav[self.next_nav].seq if self.nav and self.next_nav < len(self.nav) \
                else self.pending_current
            return self._start(first) == MAV_RESULT_ACCEPTED
        if mode == self.mode and mode != "RTL":
            return True
        self._pause()
        self.speed_cmd = None
        self.mode = mode
        if mode == "RTL":
            self._fly_rtl()
        elif self.autopilot.mode == TRACK or mode == "GUIDED" or self.target is not None:
            self.loiter_here()
        else:
            ap = self.autopilot
            ap.loiter(ap.loiter_center, ap.loiter_altitude, airspeed=self._mode_speed())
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
        self._now = now
        if self.mode == "AUTO" and self.mission_state == MISSION_STATE_ACTIVE and (
                first <= 0 or first == self.mission_seq):
            return MAV_RESULT_ACCEPTED  # already flying it: carry on (start or resume)
        self.speed_cmd = None
        return self._start(first if first > 0 else None)

    def on_set_current(self, seq: int, now: float) -> bool:
        self._now = now
        if not any(it.seq == seq for it in self.items):
            return False
        if self.home_item and seq == 0:
            seq = self._first_nav_seq()  # ArduPlane: item 0 (home) means the first item
        self.log.events.append((self.t, "current", seq))
        if self.mode == "AUTO":
            return self._start(seq) == MAV_RESULT_ACCEPTED
        if self.nav:
            later = [i for i, p in enumerate(self.nav) if p.seq >= seq]
            self.next_nav = later[0] if later else len(self.nav) - 1
        else:
            self.pending_current = seq
        return True

    def on_reposition(self, target: RepositionTarget, now: float) -> int:
        self._now = now
        if self.mode != "GUIDED" and not target.change_mode:
            return MAV_RESULT_FAILED  # ArduPlane: only in GUIDED unless asked to change mode
        x, y, h = self.frame.to_local(target.lat, target.lon,
                                      target.alt_amsl if target.alt_amsl is not None else self.sample.alt)
        if target.alt_amsl is None:
            h = self.h
        if self.mode != "GUIDED":
            self._pause()
            self.speed_cmd = None
            self.mode = "GUIDED"
        if target.speed > 0:
            cfg = self.autopilot.cfg
            self.speed_cmd = min(max(target.speed, cfg.speed_min), cfg.speed_max)
        self.log.events.append((self.t, "reposition", (target.lat, target.lon, h)))
        self._fly_to(x, y, h, target.radius)
        return MAV_RESULT_ACCEPTED

    def on_change_speed(self, speed_type: int, speed: float, now: float) -> int:
        self._now = now
        if speed_type not in (mavlink2.SPEED_TYPE_AIRSPEED, mavlink2.SPEED_TYPE_GROUNDSPEED):
            return MAV_RESULT_DENIED
        if speed < 0:
            return MAV_RESULT_ACCEPTED  # -1: no change
        cfg = self.autopilot.cfg
        if not cfg.speed_min <= speed <= cfg.speed_max:
            self._say(f"Speed {speed:g} outside AIRSPEED_MIN..MAX", SEVERITY_WARNING)
            return MAV_RESULT_FAILED
        self.log.events.append((self.t, "speed", (speed_type, speed)))
        if self.mode == "AUTO" and self.mission_state == MISSION_STATE_ACTIVE:
            return self._start(self.mission_seq, speed=(speed_type, speed))
        self.speed_cmd = float(speed)
        ap = self.autopilot
        ap.loiter(ap.loiter_center, ap.loiter_altitude, airspeed=self.speed_cmd)
        return MAV_RESULT_ACCEPTED

    def on_fence_enable(self, value: int, now: float) -> int:
        self._now = now
        if value == 2:  # disable the floor only: there is no altitude floor here
            return MAV_RESULT_ACCEPTED
        self.params.set("FENCE_ENABLE", float(value))
        self.log.events.append((self.t, "fence_enable", value))
        if value:
            self._check_fence()
        return MAV_RESULT_ACCEPTED

    @property
    def mission_seq(self) -> int:
        """The current mission item (what MISSION_CURRENT reports)."""
        if self.nav:
            return self.nav[min(self.next_nav, len(self.nav) - 1)].seq
        return self._first_nav_seq()
