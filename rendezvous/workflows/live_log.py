"""The flight log (`rendezvous.sim.flightlog.FlightLog`, flight.csv columns) of a live flight, from
the telemetry the ground station received (`rendezvous.mav.gcs.telemetry.VehicleTelemetry`).

Every vehicle's positions are put on its own clock relative to the common start (vehicle clock
minus its clock at the start instant) and interpolated onto one grid at `rate` Hz from t = 0:
`positions` (the report's separation, arrival and formation figures use them) and one sample
row per UAV per grid time. speed_mps is the true airspeed (the autopilot's EAS airspeed at the
aircraft's altitude, ISA), course over ground, flight path angle over ground, roll/pitch and
heading from ATTITUDE, throttle from VFR_HUD, mission_seq from MISSION_CURRENT, and
reference_error_m the supervisor's along-track timing error in metres when it ran (NaN
otherwise). A telemetry gap is bridged by the interpolation (and shows in flight.csv as the
straight line it is); `reached` has the vehicles' reached events on the same clock.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rendezvous.mav.gcs.telemetry import FIX_FIELDS
from rendezvous.mav.missions.airspeed import tas_from_eas
from rendezvous.mav.missions.geodesy import geodetic_to_local
from rendezvous.sim.flightlog import FIELDS, FlightLog

_F = {n: i for i, n in enumerate(FIX_FIELDS)}


def flight_log(telemetry: dict[int, Any], boot0: dict[int, float], t_end: float, home: Any,
               rate: float = 10.0, reference_errors: dict[int, np.ndarray] | None = None) -> FlightLog:
    """The FlightLog of UAVs `telemetry` (by id) from t = 0 to `t_end` s (see the module docstring)."""
    uavs = tuple(sorted(telemetry))
    grid = np.arange(0.0, t_end + 1e-9, 1.0 / rate)
    positions = np.zeros((len(grid), len(uavs), 3))
    rows: list[np.ndarray] = []
    per_uav: list[np.ndarray] = []
    for j, u in enumerate(uavs):
        r = telemetry[u].rows(boot0[u] - 5.0)
        if len(r) < 2:
            raise ValueError(f"UAV {u}: no positions recorded")
        t = r[:, 0] - boot0[u]
        x, y, h = geodetic_to_local(r[:, _F["lat"]], r[:, _F["lon"]], r[:, _F["alt"]], home)
        positions[:, j, 0] = np.interp(grid, t, x)
        positions[:, j, 1] = np.interp(grid, t, y)
        positions[:, j, 2] = np.interp(grid, t, h)

        def at(name: str, t: np.ndarray = t, r: np.ndarray = r) -> np.ndarray:
            return np.interp(grid, t, r[:, _F[name]])

        vn, ve, vd = at("vn"), at("ve"), at("vd")
        gs = np.hypot(vn, ve)
        alt = at("alt")
        airspeed = np.asarray(tas_from_eas(at("airspeed"), alt))
        yaw = np.interp(grid, t, np.unwrap(np.nan_to_num(r[:, _F["yaw"]])))
        yaw = np.arctan2(np.sin(yaw), np.cos(yaw))
        seq = r[np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 1), _F["seq"]]
        lat = at("lat")
        lon = at("lon")
        err = np.full(len(grid), math.nan)
        if reference_errors is not None and u in reference_errors and len(reference_errors[u]):
            e = reference_errors[u]
            err = np.interp(grid, e[:, 0], e[:, 1], left=math.nan, right=math.nan)
        block = np.column_stack([grid, np.full(len(grid), u), lat, lon, alt, positions[:, j, 0],
                                 positions[:, j, 1], positions[:, j, 2], airspeed, np.arctan2(ve, vn),
                                 np.arctan2(-vd, gs), at("roll"), at("pitch"), seq, gs, yaw, at("throttle"),
                                 err])
        per_uav.append(block)
    for k in range(len(grid)):
        for block in per_uav:
            rows.append(block[k])
    samples = np.array(rows).reshape(len(rows), len(FIELDS))
    reached = {u: [(float(b - boot0[u]), int(s), math.nan) for b, s in telemetry[u].reached_since(boot0[u])]
               for u in uavs}
    return FlightLog(uavs=uavs, rate=rate, sample_rate=rate, samples=samples, t=grid, positions=positions,
                     reached=reached)
