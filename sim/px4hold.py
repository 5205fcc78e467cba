"""Take a PX4 SITL fleet off and hold each aircraft over its scenario start (PX4's own commands).

Per aircraft, on its control link (rendezvous.sim.px4control): arm (MAV_CMD_COMPONENT_ARM_DISARM)
and MAV_CMD_NAV_TAKEOFF with param5/param6 = the start's latitude/longitude and param7 = its
altitude AMSL: a PX4 fixed-wing takes off on the runway, climbs out and then establishes on a
loiter (NAV_LOITER_RAD) over that point, in Hold (AUTO.LOITER). `hold_states` says where each
aircraft is against its start; docs/px4.md has what the SIH airplane really does.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rendezvous.mav.missions.geodesy import geodetic_to_local, home_of, local_to_geodetic

CMD_ARM = 400
CMD_NAV_TAKEOFF = 22
MAV_RESULT_ACCEPTED = 0
ARM_AGAIN = (1, 4, None)  # MAV_RESULT_TEMPORARILY_REJECTED, MAV_RESULT_FAILED, no answer
ARM_WAIT = 60.0  # s (ours) of asking before a refusal to arm is final


@dataclass(frozen=True)
class HoldState:
    uav: int
    mode: str
    armed: bool
    distance: float  # m, horizontal from the start point
    height_error: float  # m, altitude above home minus the start's h
    airspeed: float
    holding: bool  # in Hold within 2 loiter radii of the start and 20 m of its height

    def line(self) -> str:
        what = "holding" if self.holding else "not holding"
        return (f"UAV {self.uav}: {self.mode or '?'} {'armed' if self.armed else 'disarmed'}, "
                f"{self.distance:6.0f} m from its start, height {self.height_error:+6.1f} m, "
                f"airspeed {self.airspeed:4.1f} m/s: {what}")


def start_point(scenario: Any, uav: int) -> tuple[float, float, float]:
    """(lat, lon, alt AMSL) of the UAV's scenario start."""
    u = next(u for u in scenario.uavs if u.id == uav)
    lat, lon, alt = local_to_geodetic(*u.position, home_of(scenario.origin))
    return float(lat), float(lon), float(alt)


def arm(control: Any, uav: int, wait: float = ARM_WAIT) -> None:
    """Arm, asking again while PX4 answers TEMPORARILY_REJECTED or FAILED (or nothing): right
    after boot its preflight checks may not have passed yet. Raises with PX4's last messages."""
    t0 = time.monotonic()
    while True:
        result = control.command(CMD_ARM, 1)
        if result == MAV_RESULT_ACCEPTED:
            return
        if result not in ARM_AGAIN or time.monotonic() - t0 > wait:
            said = "; ".join(control.texts_since(t0)[-3:])
            raise RuntimeError(f"UAV {uav}: PX4 refused to arm (MAV_RESULT {result})"
                               + (f": {said}" if said else ""))
        time.sleep(1.0)


def take_off(control: Any, scenario: Any, uav: int) -> None:
    """Arm and send the takeoff towards (and a loiter over) the UAV's start; raises on refusal."""
    lat, lon, alt = start_point(scenario, uav)
    arm(control, uav)
    result = control.command(CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, lat, lon, alt)
    if result != MAV_RESULT_ACCEPTED:
        raise RuntimeError(f"UAV {uav}: PX4 refused the takeoff (MAV_RESULT {result})")


def hold_state(control: Any, scenario: Any, uav: int, loiter_radius: float = 80.0) -> HoldState:
    s = control.snapshot()
    u = next(u for u in scenario.uavs if u.id == uav)
    if math.isnan(s.lat):
        return HoldState(uav, s.mode, s.armed, math.inf, math.nan, s.airspeed, False)
    x, y, _ = geodetic_to_local(s.lat, s.lon, scenario.origin.alt, home_of(scenario.origin))
    distance = math.hypot(float(x) - u.position[0], float(y) - u.position[1])
    dh = s.relative_alt - u.position[2]
    holding = s.mode == "AUTO.LOITER" and distance <= 2 * loiter_radius and abs(dh) <= 20.0
    return HoldState(uav, s.mode, s.armed, distance, dh, s.airspeed, holding)


def hold_fleet_at_starts(fleet: Any, timeout: float = 300.0,
                         progress: Callable[[list[HoldState]], None] | None = None,
                         every: float = 5.0) -> list[HoldState]:
    """Take every aircraft of `fleet` off towards its start and wait (up to `timeout` s) until all
    hold there; the last states (check `.holding`)."""
    for uav, control in fleet.controls.items():
        take_off(control, fleet.scenario, uav)
    end = time.monotonic() + timeout
    last = 0.0
    while True:
        states = [hold_state(c, fleet.scenario, uav) for uav, c in fleet.controls.items()]
        now = time.monotonic()
        if progress is not None and now - last >= every:
            progress(states)
            last = now
        if all(s.holding for s in states) or now > end:
            return states
        time.sleep(0.5)
