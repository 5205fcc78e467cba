"""The right mission on the right vehicle: where a vehicle says it is (GLOBAL_POSITION_INT) against
where its UAV's plan starts, before an upload and again before a start.

`ExpectedStart.for_uav(plan, uav)` is the planned start of a UAV in geodetic terms with the
scenario's tolerances (`[verify] start_position`, `start_altitude`, `start_course`);
`mismatch(fix)` says in one sentence how a vehicle's fix misses it, naming the UAV whose start the
vehicle is nearest when that is another one (a vehicles file with swapped endpoints).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rendezvous.mav.missions.geodesy import geodetic_to_local, local_to_geodetic


@dataclass(frozen=True)
class Fix:
    """A vehicle's reported position: lat, lon (deg), altitude AMSL (m), course (rad, None when it
    does not move enough to have one)."""

    lat: float
    lon: float
    alt_amsl: float
    course: float | None


@dataclass(frozen=True)
class ExpectedStart:
    uav: int
    lat: float
    lon: float
    alt_amsl: float
    course: float  # rad, clockwise from north
    position_tolerance: float  # m
    altitude_tolerance: float  # m
    course_tolerance: float  # rad; pi or more accepts any course
    origin: tuple[float, float, float]
    others: tuple[tuple[int, float, float], ...] = ()  # (uav, x, y) of every planned start

    @classmethod
    def for_uav(cls, plan: object, uav: int) -> ExpectedStart:
        """The start of `uav`'s trajectory in `plan`."""
        starts = {tr.id: tr.states[0] for tr in plan.trajectories}  # type: ignore[attr-defined]
        return cls.at(plan.scenario, uav, starts)  # type: ignore[attr-defined]

    @classmethod
    def for_scenario(cls, scenario: object, uav: int) -> ExpectedStart:
        """The initial state of `uav` in `scenario` (where a SITL vehicle is held at t = 0)."""
        return cls.at(scenario, uav, {u.id: u.state for u in scenario.uavs})  # type: ignore[attr-defined]

    @classmethod
    def at(cls, scenario: object, uav: int, starts: dict[int, object]) -> ExpectedStart:
        """From local start states (x, y, h, V, chi, gamma) by UAV id."""
        s = scenario
        origin = (s.origin.lat, s.origin.lon, s.origin.alt)  # type: ignore[attr-defined]
        st = starts[uav]
        lat, lon, alt = local_to_geodetic(st[0], st[1], st[2], origin)
        v = s.verify  # type: ignore[attr-defined]
        wind = getattr(s, "wind", (0.0, 0.0)) or (0.0, 0.0)
        vn = st[3] * math.cos(st[5]) * math.cos(st[4]) + wind[0]  # the ground track a GPS reports
        ve = st[3] * math.cos(st[5]) * math.sin(st[4]) + wind[1]
        return cls(uav=uav, lat=float(lat), lon=float(lon), alt_amsl=float(alt),
                   course=float(math.atan2(ve, vn)),
                   position_tolerance=v.start_position, altitude_tolerance=v.start_altitude,
                   course_tolerance=v.start_course, origin=origin,
                   others=tuple((u, float(x[0]), float(x[1])) for u, x in starts.items()))

    def mismatch(self, fix: Fix) -> str | None:
        """None when `fix` is within every tolerance of this start, else what is wrong."""
        x, y, h = (float(c) for c in geodetic_to_local(fix.lat, fix.lon, fix.alt_amsl, self.origin))
        x0, y0, h0 = (float(c) for c in geodetic_to_local(self.lat, self.lon, self.alt_amsl, self.origin))
        dist = math.hypot(x - x0, y - y0)
        nearest = min(self.others, key=lambda o: math.hypot(x - o[1], y - o[2]), default=None)
        hint = ""
        if nearest is not None and nearest[0] != self.uav:
            hint = (f"; it is {math.hypot(x - nearest[1], y - nearest[2]):.0f} m from UAV {nearest[0]}'s "
                    "start (swapped connections in the vehicles file?)")
        if dist > self.position_tolerance:
            return (f"is {dist:.0f} m from UAV {self.uav}'s planned start (tolerance "
                    f"{self.position_tolerance:g} m, [verify] start_position){hint}")
        if abs(h - h0) > self.altitude_tolerance:
            return (f"is at {fix.alt_amsl:.0f} m AMSL, {h - h0:+.0f} m from UAV {self.uav}'s planned start "
                    f"altitude (tolerance {self.altitude_tolerance:g} m, [verify] start_altitude)")
        if fix.course is not None and self.course_tolerance < math.pi:
            dchi = abs(math.remainder(fix.course - self.course, 2 * math.pi))
            if dchi > self.course_tolerance:
                return (f"flies a course of {math.degrees(fix.course) % 360:.0f} deg, "
                        f"{math.degrees(dchi):.0f} deg from UAV {self.uav}'s planned start course "
                        f"(tolerance {math.degrees(self.course_tolerance):g} deg, [verify] start_course)")
        return None


def fix_from_global_position(msg: object) -> Fix:
    """A GLOBAL_POSITION_INT as a `Fix` (course from the ground velocity above 1 m/s)."""
    vx, vy = msg.vx / 100.0, msg.vy / 100.0  # type: ignore[attr-defined]
    course = math.atan2(vy, vx) if math.hypot(vx, vy) > 1.0 else None
    return Fix(lat=msg.lat * 1e-7, lon=msg.lon * 1e-7, alt_amsl=msg.alt * 1e-3, course=course)  # type: ignore[attr-defined]



