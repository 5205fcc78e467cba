"""The recorded flight: samples per UAV at >= 10 Hz, full-rate positions, reached waypoints.

`FlightRecorder` is fed by the fleet after every simulation step; `FlightLog` is what it hands
over (plain numpy arrays, picklable, so a fleet in a child process can send it back):
- `samples` (M, len(FIELDS)) rows, one per UAV per sample, columns `FIELDS`: the contract
  columns of flight.csv (t_s, uav, lat, lon, alt_m, x_m, y_m, h_m, speed_mps, course_rad,
  gamma_rad, roll_rad, pitch_rad, mission_seq) then extras. speed_mps is the true airspeed (the
  plan's V), course_rad the course over ground (atan2(v_east, v_north)), gamma_rad the flight
  path angle over ground; extras: groundspeed_mps, heading_rad, throttle, reference_error_m (3D
  distance to the autopilot's own timed reference, NaN when not tracking);
- `t` (K,) and `positions` (K, N, 3): every simulation step's local x, y, h of every UAV, for
  separation checks at the simulation rate;
- `reached`: per UAV, (t_s, seq, distance_m) of every MISSION_ITEM_REACHED it sent.
`FlightLog.write_csv(path)` writes flight.csv atomically.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rendezvous.infra.output import write_text_atomic

CONTRACT_FIELDS = ("t_s", "uav", "lat", "lon", "alt_m", "x_m", "y_m", "h_m", "speed_mps",
                   "course_rad", "gamma_rad", "roll_rad", "pitch_rad", "mission_seq")
EXTRA_FIELDS = ("groundspeed_mps", "heading_rad", "throttle", "reference_error_m")
FIELDS = CONTRACT_FIELDS + EXTRA_FIELDS
_FORMATS = {"t_s": "%.3f", "uav": "%d", "lat": "%.8f", "lon": "%.8f", "mission_seq": "%d"}


@dataclass
class FlightLog:
    uavs: tuple[int, ...]
    rate: float  # simulation rate (Hz)
    sample_rate: float  # rate of `samples` (Hz)
    samples: np.ndarray  # (M, len(FIELDS))
    t: np.ndarray  # (K,)
    positions: np.ndarray  # (K, N, 3)
    reached: dict[int, list[tuple[float, int, float]]] = field(default_factory=dict)
    fields: tuple[str, ...] = FIELDS

    def column(self, name: str, uav: int | None = None) -> np.ndarray:
        col = self.samples[:, self.fields.index(name)]
        if uav is None:
            return col
        return col[self.samples[:, self.fields.index("uav")] == uav]

    def track(self, uav: int) -> np.ndarray:
        """(K, 3) full-rate local positions of one UAV."""
        return self.positions[:, self.uavs.index(uav), :]

    def csv_text(self, fields: tuple[str, ...] | None = None) -> str:
        names = fields or self.fields
        cols = [self.fields.index(n) for n in names]
        buf = io.StringIO()
        buf.write(",".join(names) + "\n")
        fmts = [_FORMATS.get(n, "%.4f") for n in names]
        for row in self.samples[:, cols]:
            buf.write(",".join("" if not math.isfinite(v) else (f % v) for f, v in zip(fmts, row,
                                                                                      strict=True)))
            buf.write("\n")
        return buf.getvalue()

    def write_csv(self, path: str | Path, fields: tuple[str, ...] | None = None) -> None:
        """flight.csv: one row per UAV per sample (contract columns first, then the extras)."""
        write_text_atomic(path, self.csv_text(fields))

    def to_dict(self) -> dict[str, Any]:
        return {"uavs": list(self.uavs), "rate": self.rate, "sample_rate": self.sample_rate,
                "samples": self.samples, "t": self.t, "positions": self.positions,
                "reached": self.reached, "fields": list(self.fields)}


class FlightRecorder:
    """Collects samples from `rendezvous.sim.vehicle.SitlVehicle`s; `log()` returns the `FlightLog`."""

    def __init__(self, vehicles: list[Any], rate: float, sample_rate: float = 10.0) -> None:
        self.vehicles = vehicles
        self.rate = float(rate)
        self.every = max(1, int(round(self.rate / max(sample_rate, 1e-9))))
        self.sample_rate = self.rate / self.every
        self._t: list[float] = []
        self._pos: list[tuple[float, ...]] = []
        self._rows: list[tuple[float, ...]] = []
        self._count = 0

    def record(self, t: float) -> None:
        """After a step (and once at the start): full-rate positions, a sample every n steps."""
        vs = self.vehicles
        self._t.append(t)
        pos: list[float] = []
        for v in vs:
            pos += (v.x, v.y, v.h)
        self._pos.append(tuple(pos))
        if self._count % self.every == 0:
            for v in vs:
                self._rows.append(_row(t, v))
        self._count += 1

    def log(self) -> FlightLog:
        n = len(self.vehicles)
        positions = np.array(self._pos, dtype=float).reshape(len(self._pos), n, 3)
        samples = np.array(self._rows, dtype=float).reshape(len(self._rows), len(FIELDS))
        reached = {v.uav_id: [(e.t, e.seq, e.distance) for e in v.log.reached] for v in self.vehicles}
        return FlightLog(uavs=tuple(v.uav_id for v in self.vehicles), rate=self.rate,
                         sample_rate=self.sample_rate, samples=samples,
                         t=np.array(self._t, dtype=float), positions=positions, reached=reached)


def _row(t: float, v: Any) -> tuple[float, ...]:
    s = v.sample
    vu = -s.vd
    gs = math.hypot(s.vn, s.ve)
    ap = v.autopilot
    err = ap.position_error if ap.mode == "track" else math.nan
    return (t, v.uav_id, s.lat, s.lon, s.alt, v.x, v.y, v.h, s.airspeed, math.atan2(s.ve, s.vn),
            math.atan2(vu, gs), s.phi, s.theta, v.mission_seq, gs, s.psi, v.controls[3], err)
