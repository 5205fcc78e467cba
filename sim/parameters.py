"""The SITL vehicle's parameters, under ArduPlane 4.7's names, each one acting on what it names.

`sitl_parameters(config, system_id)` gives the `rendezvous.mav.vehicle.params.Param` list a
`rendezvous.sim.vehicle.SitlVehicle` serves (PARAM_* protocol through its endpoint). Defaults are
the values the SITL autopilot flies with (`AutopilotConfig`, the scenario's speed band), not
ArduPlane's, so that a vehicle nobody configures flies exactly as before; the types are
ArduPlane's. What each does is in its `doc` and in docs/sitl-vehicles.md.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rendezvous.mav.vehicle.params import Param
from rendezvous.sim.autopilot import AutopilotConfig

INT8 = mavlink2.MAV_PARAM_TYPE_INT8
INT16 = mavlink2.MAV_PARAM_TYPE_INT16
REAL32 = mavlink2.MAV_PARAM_TYPE_REAL32

LOITER_RADIUS = 150.0  # m: WP_LOITER_RAD default (the SITL's loiter circle; ArduPlane's 60 m is
# tighter than a J3Cub turns at the 40 deg bank limit)
WAYPOINT_RADIUS = 90.0  # m: WP_RADIUS, ArduPlane's default
RTL_ALTITUDE = 100.0  # m above home, ArduPlane's default
# FENCE_ACTION values ArduPlane knows and the SITL acts on: report only, RTL, guided, guided with
# throttle pass-through (flown as guided)
FENCE_ACTIONS = (0, 1, 6, 7)
FENCE_REPORT, FENCE_RTL = 0, 1


def cruise_speed(config: AutopilotConfig) -> float:
    """AIRSPEED_CRUISE default: the middle of the speed band."""
    return 0.5 * (config.speed_min + config.speed_max)


def sitl_parameters(config: AutopilotConfig, system_id: int, cruise: float | None = None) -> list[Param]:
    """The parameter list, in index order (see the module docstring)."""
    c = config
    v_cruise = cruise_speed(c) if cruise is None else float(cruise)
    return [
        Param("AIRSPEED_CRUISE", v_cruise, REAL32, 5.0, 100.0,
              doc="m/s: untimed missions, LOITER, RTL and GUIDED; every mode change returns to it"),
        Param("AIRSPEED_MIN", c.speed_min, INT16, 5.0, 100.0,
              doc="m/s: lowest airspeed the autopilot commands; DO_CHANGE_SPEED below is refused"),
        Param("AIRSPEED_MAX", c.speed_max, INT16, 5.0, 100.0,
              doc="m/s: highest airspeed the autopilot commands; DO_CHANGE_SPEED above is refused"),
        Param("WP_RADIUS", WAYPOINT_RADIUS, INT16, 1.0, 32767.0,
              doc="m: acceptance radius of waypoints whose param2 is 0"),
        Param("WP_LOITER_RAD", LOITER_RADIUS, INT16, -32767.0, 32767.0,
              doc="m: LOITER/GUIDED/RTL circle and loiter items with radius 0; < 0 counter-clockwise"),
        Param("RTL_RADIUS", 0.0, INT16, -32767.0, 32767.0, doc="m: RTL circle (0: WP_LOITER_RAD)"),
        Param("RTL_ALTITUDE", RTL_ALTITUDE, REAL32, -1.0, 10000.0,
              doc="m above home of the RTL circle (-1: the altitude RTL started at)"),
        Param("ROLL_LIMIT_DEG", math.degrees(c.bank_max), REAL32, 5.0, 89.0, doc="deg: bank limit"),
        Param("PTCH_LIM_MAX_DEG", math.degrees(c.pitch_max), REAL32, 0.0, 90.0, doc="deg: pitch-up limit"),
        Param("PTCH_LIM_MIN_DEG", math.degrees(c.pitch_min), REAL32, -90.0, 0.0, doc="deg: pitch-down limit"),
        Param("FENCE_ENABLE", 0.0, INT8, 0.0, 1.0,
              doc="1: the uploaded fence (circles, polygons) is checked; also set by DO_FENCE_ENABLE"),
        Param("FENCE_ACTION", 1.0, INT8, 0.0, 7.0,
              doc="on a breach: 0 report only, 1 RTL, 6/7 GUIDED to home (others refused)",
              values=tuple(float(v) for v in FENCE_ACTIONS)),
        Param("MAV_SYSID", float(system_id), INT16, 1.0, 255.0, read_only=True,
              doc="this vehicle's MAVLink system id (read-only: set at start)"),
        Param("SYSID_THISMAV", float(system_id), INT16, 1.0, 255.0, read_only=True,
              doc="the same, under its name before ArduPilot 4.7 (read-only)"),
    ]
