"""Helpers for the SITL tests: timed missions built by hand (generic encoding, like
rendezvous.mav.missions.build)."""

from __future__ import annotations

import contextlib
import math

import numpy as np
import pytest
from rendezvous.mav.missions.geodesy import horizontal_distances
from rendezvous.mav.missions.items import (
    CMD_DO_CHANGE_SPEED,
    CMD_NAV_LOITER_UNLIM,
    CMD_NAV_WAYPOINT,
    FRAME_GLOBAL,
    FRAME_GLOBAL_RELATIVE_ALT_INT,
    FRAME_MISSION,
    SPEED_GROUNDSPEED,
    MissionItem,
)
from rendezvous.sim.localframe import LocalFrame


def timed_items(points: np.ndarray, times: list[float], home: tuple[float, float, float],
                loiter_radius: float = 150.0, acceptance: float = 10.0,
                home_item: bool = True) -> list[MissionItem]:
    """NAV_WAYPOINTs at local `points` (M, 3) reached at `times`, a DO_CHANGE_SPEED (ground
    speed = leg length / duration) before each leg, then a clockwise loiter tangent to the last
    leg. Coordinates rounded as on the wire (deg * 1e7, float32 altitudes). With `home_item`
    (the SITL vehicles announce ArduPilot) seq 0 is the home position, as the vehicle stores it."""
    frame = LocalFrame(*home)
    geo = [frame.to_geodetic(*p) for p in points]
    lat = [round(g[0] * 1e7) for g in geo]
    lon = [round(g[1] * 1e7) for g in geo]
    alt = [float(np.float32(g[2] - home[2])) for g in geo]
    legs = horizontal_distances(np.array(lat) / 1e7, np.array(lon) / 1e7, np.array(alt) + home[2])
    items: list[MissionItem] = []
    if home_item:
        items.append(MissionItem(seq=0, frame=FRAME_GLOBAL, command=CMD_NAV_WAYPOINT,
                                 x=round(home[0] * 1e7), y=round(home[1] * 1e7), z=float(home[2])))
    for k in range(len(points)):
        if k > 0:
            speed = float(np.float32(legs[k - 1] / (times[k] - times[k - 1])))
            items.append(MissionItem(seq=len(items), frame=FRAME_MISSION, command=CMD_DO_CHANGE_SPEED,
                                     param1=float(SPEED_GROUNDSPEED), param2=speed, param3=-1.0))
        items.append(MissionItem(seq=len(items), frame=FRAME_GLOBAL_RELATIVE_ALT_INT,
                                 command=CMD_NAV_WAYPOINT, current=1 if k == 0 else 0,
                                 param2=float(acceptance), x=lat[k], y=lon[k], z=alt[k]))
    d = points[-1, :2] - points[-2, :2]
    chi = math.atan2(d[1], d[0])
    c = points[-1] + np.array([-loiter_radius * math.sin(chi), loiter_radius * math.cos(chi), 0.0])
    g = frame.to_geodetic(*c)
    items.append(MissionItem(seq=len(items), frame=FRAME_GLOBAL_RELATIVE_ALT_INT,
                             command=CMD_NAV_LOITER_UNLIM, param3=float(loiter_radius),
                             x=round(g[0] * 1e7), y=round(g[1] * 1e7),
                             z=float(np.float32(g[2] - home[2]))))
    return items


def square_path(start: tuple[float, float, float], side: float = 600.0,
                speeds: tuple[float, ...] = (27.0, 31.0, 26.0, 30.0, 28.0), climb: float = 10.0
                ) -> tuple[np.ndarray, list[float]]:
    """A square flown clockwise from `start` heading north, one leg per speed (the fifth leg
    repeats the first side), climbing `climb` m on the second leg and back on the third."""
    x0, y0, h0 = start
    corners = [(0, 0, 0), (side, 0, 0), (side, side, climb), (0, side, 0), (0, 0, 0), (side, 0, 0)]
    pts = np.array([(x0 + c[0], y0 + c[1], h0 + c[2]) for c in corners[: len(speeds) + 1]], dtype=float)
    times = [0.0]
    for k in range(1, len(pts)):
        times.append(times[-1] + math.dist(pts[k - 1][:2], pts[k][:2]) / speeds[k - 1])
    return pts, times


@pytest.fixture
def timed_mission_items():
    return timed_items


@pytest.fixture
def square():
    return square_path


@contextlib.contextmanager
def _mavsdk_autopilot(connection: str):
    """MAVSDK (as a ground station) connected to a SITL vehicle's `udpout:HOST:PORT`: its System."""
    from mavsdk import ComponentType, Configuration, Mavsdk

    port = int(connection.rsplit(":", 1)[1])
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        mavsdk.add_any_connection(f"udpout://127.0.0.1:{port}")
        system = mavsdk.first_autopilot(10.0)
        assert system is not None, "MAVSDK found no autopilot"
        yield system
    finally:
        mavsdk.destroy()


@pytest.fixture
def mavsdk_autopilot():
    return _mavsdk_autopilot
