"""The timed reference path carried by a mission: recovered from mission items alone.

A timed mission (see `mav.mission`) encodes the schedule in standard items: a DO_CHANGE_SPEED
before each leg whose ground speed makes the leg (the straight line between consecutive
waypoints) take its planned duration, then the NAV_WAYPOINT. `recover_schedule` reads only the
items (as uploaded or downloaded) plus the home position that relative altitudes refer to, and
returns the time at each waypoint and the speed on each leg. The SITL autopilot flies from this.
"""

from __future__ import annotations

from dataclasses import dataclass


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


@dataclass(frozen=True)
class Schedule:
    home: tuple[float, float, float]  # lat, lon (deg), alt AMSL (m)
    waypoints: tuple[TimedWaypoint, ...]

    @property
    def duration(self) -> float:
        """Time of the last timed waypoint (s)."""
        return self.waypoints[-1].t if self.waypoints else 0.0
