"""The timed reference path carried by a mission: recovered from mission items alone.

A timed mission (see `rendezvous.mav.missions.build`) encodes the schedule in standard items: a
DO_CHANGE_SPEED
before each leg whose ground speed makes the leg (the straight line between consecutive
waypoints) take its planned duration, then the NAV_WAYPOINT. `recover_schedule` reads only the
items (as uploaded or downloaded) plus the home position that relative altitudes refer to, and
returns the time at each waypoint and the speed on each leg. The SITL autopilot flies from this.

Rules (`recover_schedule`):
- Only mission items (mission_type 0) count, in seq order. Positional NAV items (waypoint,
  loiters, takeoff, land, spline waypoint) are the waypoints; altitudes in MAV_FRAME_GLOBAL(_INT)
  are AMSL, in MAV_FRAME_GLOBAL_RELATIVE_ALT(_INT) above home (resolved with the home altitude).
- The first waypoint (t = 0) is the NAV item right before the first DO_CHANGE_SPEED that sets a
  speed; NAV items before it are not part of the timed path (ArduPilot's home at seq 0, which it
  overwrites with its own home on download).
- A leg's length is the horizontal distance between the two waypoints
  (`rendezvous.mav.missions.geodesy.horizontal_distances`, the same function the builder uses) and its
  duration is
  length / ground speed, the ground speed being the last DO_CHANGE_SPEED with param1 = 1 and
  param2 > 0 before the leg's end (param2 = -1 means "no change"). When a mission carries only
  airspeed items (param1 = 0), their speed is read as equivalent airspeed (what ArduPlane flies,
  and what missions built for an airspeed band carry), converted to true airspeed at the leg's
  mean altitude (ISA, `rendezvous.mav.missions.airspeed.tas_from_eas`) and used as the ground
  speed, i.e. calm air is assumed, and `Schedule.timing` is "airspeed". The airspeed last
  commanded is reported on each waypoint.
- A loiter is reached when its circle is: the leg to it ends |radius| before its centre; a
  NAV_LOITER_TIME holds param1 seconds before the next leg starts; the path ends with a
  NAV_LOITER_UNLIM or a NAV item without a position (e.g. return to launch).
Missions the rules cannot time raise `ScheduleError` (an `InputError`: one clear line in the CLI).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from rendezvous.mav.dialect import (
    AMSL_FRAMES,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TO_ALT,
    MAV_CMD_NAV_LOITER_TURNS,
    MAV_CMD_NAV_SPLINE_WAYPOINT,
    MAV_CMD_NAV_TAKEOFF,
    RELATIVE_FRAMES,
)
from rendezvous.mav.missions.airspeed import tas_from_eas
from rendezvous.mav.missions.geodesy import geodetic_to_local, home_of, horizontal_distances
from rendezvous.mav.missions.items import (
    CMD_DO_CHANGE_SPEED,
    CMD_NAV_LOITER_TIME,
    CMD_NAV_LOITER_UNLIM,
    CMD_NAV_WAYPOINT,
    MISSION_TYPE_MISSION,
    SPEED_AIRSPEED,
    SPEED_GROUNDSPEED,
    MissionItem,
)

from rendezvous.infra.errors import InputError

CMD_NAV_LOITER_TURNS = MAV_CMD_NAV_LOITER_TURNS
CMD_NAV_LAND = MAV_CMD_NAV_LAND
CMD_NAV_TAKEOFF = MAV_CMD_NAV_TAKEOFF
CMD_NAV_LOITER_TO_ALT = MAV_CMD_NAV_LOITER_TO_ALT
CMD_NAV_SPLINE_WAYPOINT = MAV_CMD_NAV_SPLINE_WAYPOINT
POSITIONAL_NAV = {CMD_NAV_WAYPOINT, CMD_NAV_LOITER_UNLIM, CMD_NAV_LOITER_TURNS, CMD_NAV_LOITER_TIME,
                  CMD_NAV_LAND, CMD_NAV_TAKEOFF, CMD_NAV_LOITER_TO_ALT, CMD_NAV_SPLINE_WAYPOINT}
LOITERS = {CMD_NAV_LOITER_UNLIM, CMD_NAV_LOITER_TURNS, CMD_NAV_LOITER_TIME, CMD_NAV_LOITER_TO_ALT}


class ScheduleError(InputError):
    """A mission that carries no recoverable schedule."""


@dataclass(frozen=True)
class TimedWaypoint:
    seq: int  # seq of the NAV item in the mission
    command: int  # MAV_CMD of the NAV item (NAV_WAYPOINT, NAV_LOITER_UNLIM, ...)
    lat: float  # deg
    lon: float  # deg
    alt_amsl: float  # m above mean sea level (relative altitudes resolved with the home altitude)
    t: float  # scheduled time since mission start (s); the first waypoint is at t = 0
    groundspeed: float  # ground speed on the leg that ends here (m/s); 0 for the first waypoint
    airspeed: float | None  # commanded airspeed on that leg when the mission carries one
    acceptance_radius: float  # m (param2 of NAV_WAYPOINT)
    loiter_radius: float = 0.0  # m, for loiter items (signed as in MAVLink: < 0 counter-clockwise)
    hold: float = 0.0  # s held at this waypoint before the next leg (NAV_LOITER_TIME param1)


@dataclass(frozen=True)
class Schedule:
    home: tuple[float, float, float]  # lat, lon (deg), alt AMSL (m)
    waypoints: tuple[TimedWaypoint, ...]
    timing: str = "groundspeed"  # "airspeed" when only airspeed items carried it (calm air)

    @property
    def duration(self) -> float:
        """Time of the last timed waypoint (s)."""
        return self.waypoints[-1].t if self.waypoints else 0.0

    @property
    def times(self) -> np.ndarray:
        return np.array([w.t for w in self.waypoints])

    @property
    def seqs(self) -> list[int]:
        return [w.seq for w in self.waypoints]

    def local_positions(self, origin: Any = None) -> np.ndarray:
        """(N, 3) waypoint positions x north, y east, h up around `origin` (default: home)."""
        o = self.home if origin is None else origin
        x, y, h = geodetic_to_local([w.lat for w in self.waypoints], [w.lon for w in self.waypoints],
                                    [w.alt_amsl for w in self.waypoints], o)
        return np.column_stack([x, y, h])

    def reference(self, t: Any, origin: Any = None) -> np.ndarray:
        """Where the timed path is at time(s) t: straight legs at constant speed, held still at
        loiter holds, clamped to the first / last waypoint outside the schedule. Shape (..., 3)."""
        p = self.local_positions(origin)
        knots_t, knots_p = [], []
        for w, q in zip(self.waypoints, p, strict=True):
            knots_t.append(w.t)
            knots_p.append(q)
            if w.hold > 0:
                knots_t.append(w.t + w.hold)
                knots_p.append(q)
        kt, kp = np.array(knots_t), np.array(knots_p)
        tt = np.asarray(t, dtype=float)
        return np.stack([np.interp(tt, kt, kp[:, c]) for c in range(3)], axis=-1)


def _position(item: MissionItem, home_alt: float) -> tuple[float, float, float]:
    if item.frame in AMSL_FRAMES:
        alt = float(item.z)
    elif item.frame in RELATIVE_FRAMES:
        alt = float(item.z) + home_alt
    else:
        raise ScheduleError("mission", f"item {item.seq}", f"frame {item.frame} is not supported "
                            f"(expected a global frame: 0, 3, 5 or 6)")
    return item.x * 1e-7, item.y * 1e-7, alt


def _sets_speed(item: MissionItem) -> bool:
    return (item.command == CMD_DO_CHANGE_SPEED and item.param2 > 0
            and int(item.param1) in (SPEED_AIRSPEED, SPEED_GROUNDSPEED))


def recover_schedule(items: Iterable[MissionItem], home: Any = None) -> Schedule:
    """The timed reference path of a mission (see the module docstring for the rules).

    `home` is (lat, lon, alt AMSL) or an `Origin`-like object; relative altitudes refer to it.
    Without a home (None) a mission whose waypoints are all AMSL is timed around its first
    waypoint; one with relative altitudes raises `ScheduleError`.
    """
    mission = sorted((it for it in items if it.mission_type == MISSION_TYPE_MISSION),
                     key=lambda it: it.seq)
    if home is None:
        nav = [it for it in mission if it.command in POSITIONAL_NAV]
        if any(it.frame not in AMSL_FRAMES for it in nav):
            raise ScheduleError("mission", "home", "relative altitudes need a home position, and the "
                                                   "mission file has none")
        home = (nav[0].lat, nav[0].lon, float(nav[0].z)) if nav else (0.0, 0.0, 0.0)
    h = home_of(home)
    first_speed = next((i for i, it in enumerate(mission) if _sets_speed(it)), None)
    if first_speed is None:
        raise ScheduleError("mission", None, "carries no timing: no DO_CHANGE_SPEED item with a "
                                             "speed (param2 > 0)")
    start = next((i for i in range(first_speed - 1, -1, -1) if mission[i].command in POSITIONAL_NAV),
                 None)
    if start is None:
        start = next((i for i in range(first_speed, len(mission))
                      if mission[i].command in POSITIONAL_NAV), None)
    if start is None:
        raise ScheduleError("mission", None, "has no waypoint (no positional NAV item)")

    ground: float | None = None
    air: float | None = None
    for it in mission[:start]:
        if _sets_speed(it):
            if int(it.param1) == SPEED_GROUNDSPEED:
                ground = float(it.param2)
            else:
                air = float(it.param2)
    used_air = False
    out: list[TimedWaypoint] = []
    prev: tuple[float, float, float] | None = None
    t = 0.0
    for it in mission[start:]:
        if _sets_speed(it):
            if int(it.param1) == SPEED_GROUNDSPEED:
                ground = float(it.param2)
            else:
                air = float(it.param2)
            continue
        if it.command >= 100:  # other DO / CONDITION items do not move the vehicle
            continue
        if it.command not in POSITIONAL_NAV:
            break  # e.g. return to launch: the timed path ends
        pos = _position(it, h[2])
        radius = 0.0
        if it.command in LOITERS:
            radius = float(it.param2 if it.command == CMD_NAV_LOITER_TO_ALT else it.param3)
        speed = 0.0
        if prev is not None:
            if ground is not None:
                speed = ground
            else:
                speed = float(tas_from_eas(air, 0.5 * (prev[2] + pos[2]))) if air else 0.0
                used_air = True
            if not speed > 0:
                raise ScheduleError("mission", f"item {it.seq}", "no speed is set for the leg "
                                    "that ends here (a DO_CHANGE_SPEED must come before it)")
            length = float(horizontal_distances([prev[0], pos[0]], [prev[1], pos[1]],
                                                [prev[2], pos[2]])[0])
            if it.command in LOITERS:
                length = max(0.0, length - abs(radius))
            t += out[-1].hold + length / speed
        hold = float(it.param1) if it.command == CMD_NAV_LOITER_TIME else 0.0
        accept = float(it.param2) if it.command == CMD_NAV_WAYPOINT else 0.0
        out.append(TimedWaypoint(seq=it.seq, command=it.command, lat=pos[0], lon=pos[1],
                                 alt_amsl=pos[2], t=t, groundspeed=speed, airspeed=air,
                                 acceptance_radius=accept, loiter_radius=radius,
                                 hold=max(hold, 0.0)))
        prev = pos
        if it.command == CMD_NAV_LOITER_UNLIM:
            break
    if not all(math.isfinite(w.t) for w in out):
        raise ScheduleError("mission", None, "waypoint times are not finite")
    return Schedule(home=h, waypoints=tuple(out), timing="airspeed" if used_air else "groundspeed")
