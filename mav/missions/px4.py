"""What PX4 requires of a fixed-wing mission, applied to our timed `--autopilot px4` missions.

PX4 checks a mission against MIS_TKO_LAND_REQ before it flies it (fixed-wing default 2:
"Mission rejected: Landing waypoint/pattern required"). `px4_mission` makes the mission pass,
by the operator's explicit choice:
- landing="pattern": after the final loiter (never reached while it loiters) a landing pattern
  is appended: DO_LAND_START, NAV_LOITER_TO_ALT down to `approach_altitude` around the loiter
  centre, NAV_LAND at home altitude on the formation's course, far enough out for the glide slope
  FW_LND_ANG. The touchdown point is where the pattern puts it, not a surveyed runway: an operator
  flying a real aircraft must check it.
- landing="param": the mission stays as it is, and the parameter change MIS_TKO_LAND_REQ = 0
  is returned (`param_changes`) for the operator to set; the notes say so.
MIS_TKO_LAND_REQ 1 and 3 also require a takeoff item, which a mission flown from the air cannot
have: only landing="param" passes then. 4 ("both or neither") passes as it is.

Speed items: PX4 flies param2 of every DO_CHANGE_SPEED as its cruise speed whatever param1 says
(navigator: "not differentiating ground and airspeed yet"); a fixed-wing takes it as the airspeed
setpoint, clamped to FW_AIRSPD_MIN..FW_AIRSPD_MAX. `px4_mission` clamps every speed item into
that band (read from the vehicle: `Px4Params`) so the mission says what PX4 will fly, and notes
how many items were clamped and by how much (a plan outside the band cannot be flown on time).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

from rendezvous.mav.missions.items import (
    CMD_DO_CHANGE_SPEED,
    CMD_NAV_LOITER_UNLIM,
    FRAME_GLOBAL_RELATIVE_ALT_INT,
    FRAME_MISSION,
    MissionItem,
)
from rendezvous.mav.wire import f32

CMD_NAV_LAND = 21
CMD_NAV_LOITER_TO_ALT = 31
CMD_DO_LAND_START = 189
LANDINGS = ("pattern", "param")
EARTH_RADIUS = 6378137.0


@dataclass(frozen=True)
class Px4Params:
    """The PX4 parameters a fixed-wing mission depends on (PX4's defaults for the SIH airplane)."""

    airspeed_min: float = 10.0  # FW_AIRSPD_MIN, m/s
    airspeed_trim: float = 15.0  # FW_AIRSPD_TRIM
    airspeed_max: float = 20.0  # FW_AIRSPD_MAX
    takeoff_land_req: int = 2  # MIS_TKO_LAND_REQ
    landing_angle: float = 5.0  # FW_LND_ANG, deg
    acceptance_radius: float = 10.0  # NAV_ACC_RAD, m
    loiter_radius: float = 80.0  # NAV_LOITER_RAD, m

    NAMES = {"airspeed_min": "FW_AIRSPD_MIN", "airspeed_trim": "FW_AIRSPD_TRIM",
             "airspeed_max": "FW_AIRSPD_MAX", "takeoff_land_req": "MIS_TKO_LAND_REQ",
             "landing_angle": "FW_LND_ANG", "acceptance_radius": "NAV_ACC_RAD",
             "loiter_radius": "NAV_LOITER_RAD"}

    @classmethod
    def from_values(cls, values: Mapping[str, float | int | None]) -> Px4Params:
        """From PX4 parameter values by name (missing ones keep the defaults)."""
        kwargs: dict[str, float | int] = {}
        for attr, name in cls.NAMES.items():
            v = values.get(name)
            if v is not None:
                kwargs[attr] = int(v) if attr == "takeoff_land_req" else float(v)
        p = cls(**kwargs)
        if not 0 < p.airspeed_min <= p.airspeed_trim <= p.airspeed_max:
            raise ValueError(f"FW_AIRSPD_MIN {p.airspeed_min:g} <= FW_AIRSPD_TRIM {p.airspeed_trim:g} <= "
                             f"FW_AIRSPD_MAX {p.airspeed_max:g} does not hold")
        return p


@dataclass
class Px4Mission:
    items: list[MissionItem]
    notes: list[str] = field(default_factory=list)  # what was changed and why, for the output
    param_changes: dict[str, float | int] = field(default_factory=dict)  # for the operator to set
    clamped: int = 0  # speed items moved into the airspeed band
    largest_clamp: float = 0.0  # m/s


def landing_required(takeoff_land_req: int) -> bool:
    return takeoff_land_req in (2, 3)


def takeoff_required(takeoff_land_req: int) -> bool:
    return takeoff_land_req in (1, 3)


def _offset(lat: float, lon: float, north: float, east: float) -> tuple[int, int]:
    dlat = math.degrees(north / EARTH_RADIUS)
    dlon = math.degrees(east / (EARTH_RADIUS * math.cos(math.radians(lat))))
    return round((lat + dlat) * 1e7), round((lon + dlon) * 1e7)


def landing_pattern(loiter: MissionItem, course: float, params: Px4Params, seq: int,
                    approach_altitude: float = 30.0) -> list[MissionItem]:
    """DO_LAND_START, NAV_LOITER_TO_ALT (around the final loiter's centre, down to
    `approach_altitude` m above home) and NAV_LAND (home altitude) on `course` (rad, from north),
    the touchdown point 1.5 x the glide distance at FW_LND_ANG beyond the loiter circle."""
    radius = abs(loiter.param3) if loiter.param3 else params.loiter_radius
    glide = approach_altitude / math.tan(math.radians(params.landing_angle))
    distance = radius + 1.5 * glide
    lat, lon = loiter.x / 1e7, loiter.y / 1e7
    x, y = _offset(lat, lon, distance * math.cos(course), distance * math.sin(course))
    frame = loiter.frame if loiter.frame == FRAME_GLOBAL_RELATIVE_ALT_INT else FRAME_GLOBAL_RELATIVE_ALT_INT
    return [
        MissionItem(seq=seq, frame=FRAME_MISSION, command=CMD_DO_LAND_START),
        MissionItem(seq=seq + 1, frame=frame, command=CMD_NAV_LOITER_TO_ALT, param1=1.0,
                    param2=f32(loiter.param3 or radius), x=loiter.x, y=loiter.y, z=f32(approach_altitude)),
        MissionItem(seq=seq + 2, frame=frame, command=CMD_NAV_LAND, param4=math.nan, x=x, y=y, z=0.0),
    ]


def px4_mission(items: list[MissionItem], params: Px4Params | None = None, landing: str | None = None,
                course: float = 0.0, approach_altitude: float = 30.0) -> Px4Mission:
    """`items` (a timed `--autopilot px4` mission) made acceptable to PX4 with `params`.

    landing: "pattern" or "param" (see the module docstring); None chooses "pattern" when a landing
    is required and nothing else is (MIS_TKO_LAND_REQ 2), and fails (ValueError naming the choices)
    when a takeoff is required too. `course` (rad) is the formation's final course, along which the
    landing runs out; frame-6 missions only (touchdown at home altitude)."""
    p = params or Px4Params()
    if landing is not None and landing not in LANDINGS:
        raise ValueError(f"landing must be one of {LANDINGS}, got {landing!r}")
    out = Px4Mission(items=[])
    req = p.takeoff_land_req
    for it in items:
        if it.command == CMD_DO_CHANGE_SPEED and it.param2 > 0:
            v = min(max(it.param2, p.airspeed_min), p.airspeed_max)
            if f32(v) != it.param2:
                out.clamped += 1
                out.largest_clamp = max(out.largest_clamp, abs(v - it.param2))
                it = replace(it, param2=f32(v))
        out.items.append(it)
    if out.clamped:
        out.notes.append(f"{out.clamped} speed items clamped into FW_AIRSPD_MIN..MAX = {p.airspeed_min:g}.."
                         f"{p.airspeed_max:g} m/s (largest change {out.largest_clamp:.1f} m/s): PX4 flies "
                         "every DO_CHANGE_SPEED as airspeed inside that band, so the timing is not met there")
    needs_landing, needs_takeoff = landing_required(req), takeoff_required(req)
    if not needs_landing and not needs_takeoff:
        return out
    if landing is None:
        if needs_takeoff:
            raise ValueError(f"MIS_TKO_LAND_REQ = {req} requires a takeoff item, which a mission started in "
                             "the air cannot have: choose landing='param' (set MIS_TKO_LAND_REQ = 0)")
        landing = "pattern"
    if landing == "param" or needs_takeoff:
        if landing == "pattern":
            raise ValueError(f"MIS_TKO_LAND_REQ = {req} requires a takeoff item too; a landing pattern is "
                             "not enough: choose landing='param'")
        out.param_changes["MIS_TKO_LAND_REQ"] = 0
        out.notes.append(f"no landing in the mission: the operator chose to set MIS_TKO_LAND_REQ = 0 "
                         f"(was {req}); PX4 rejects the mission until it is set")
        return out
    last = out.items[-1]
    if last.command != CMD_NAV_LOITER_UNLIM:
        raise ValueError("expected the mission to end with its NAV_LOITER_UNLIM (a timed mission)")
    out.items.extend(landing_pattern(last, course, p, len(out.items), approach_altitude))
    land = out.items[-1]
    out.notes.append(f"landing pattern appended after the final loiter (MIS_TKO_LAND_REQ = {req}): "
                     f"DO_LAND_START, loiter down to {approach_altitude:g} m, NAV_LAND at home altitude at "
                     f"{land.x / 1e7:.6f}, {land.y / 1e7:.6f} (not flown while the aircraft loiters; check "
                     "the touchdown point before flying it)")
    return out
