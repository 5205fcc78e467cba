"""What a vehicle streams, kept with its history: the ground station's view of a live aircraft.

`VehicleTelemetry(channel)` taps a `rendezvous.mav.gcs.protocol.Channel` (every message, in the
link's reader thread) and keeps:
- every GLOBAL_POSITION_INT as a row of `FIX_FIELDS` (vehicle clock `boot_s` from time_boot_ms,
  our `time.monotonic()` at arrival, lat/lon deg, alt AMSL m, ground velocity north/east/down m/s,
  and the latest ATTITUDE roll/pitch/yaw, VFR_HUD airspeed (the autopilot's, EAS on ArduPilot)
  and throttle, and MISSION_CURRENT seq at that moment);
- the latest WIND (ArduPilot's estimate; `wind` as the north/east vector it blows towards);
- reached events (vehicle clock, seq): MISSION_ITEM_REACHED for positional items, and the
  STATUSTEXT "Reached waypoint #N" / "Passed waypoint #N" that ArduPlane sends (its
  MISSION_ITEM_REACHED names the DO item after the waypoint).
`clock_rate()` is the vehicle clock's rate against ours (a SITL speed-up), `vehicle_time(now)`
its clock at one of our instants, `gap()` the seconds since the last position.
"""

from __future__ import annotations

import math
import re
import threading
import time
from typing import Any

import numpy as np

FIX_FIELDS = ("boot_s", "wall_s", "lat", "lon", "alt", "vn", "ve", "vd", "roll", "pitch", "yaw",
              "airspeed", "throttle", "seq")
_REACHED = re.compile(r"(?:Reached|Passed) waypoint #(\d+)")


class VehicleTelemetry:
    """The stream of one vehicle (see the module docstring)."""

    def __init__(self, channel: Any, positional: frozenset[int] | None = None) -> None:
        self.channel = channel
        self._lock = threading.Lock()
        self._rows: list[tuple[float, ...]] = []
        self.reached: list[tuple[float, int]] = []
        self.wind: tuple[float, float] | None = None  # north, east m/s (where it blows to)
        self.wind_at: float | None = None
        self.statustexts: list[tuple[float, str]] = []
        self._att = (math.nan, math.nan, math.nan)
        self._hud = (math.nan, math.nan)
        self._seq = -1
        self._boot = math.nan
        channel.taps.append(self._on)

    def close(self) -> None:
        if self._on in self.channel.taps:
            self.channel.taps.remove(self._on)

    # -- reader thread -----------------------------------------------------------------------------
    def _on(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "GLOBAL_POSITION_INT":
            boot = msg.time_boot_ms * 1e-3
            row = (boot, time.monotonic(), msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3, msg.vx * 1e-2,
                   msg.vy * 1e-2, msg.vz * 1e-2, *self._att, *self._hud, float(self._seq))
            with self._lock:
                if self._rows and boot <= self._rows[-1][0]:
                    if boot < self._rows[-1][0] - 5.0:  # the vehicle rebooted: a new clock
                        self._rows.clear()
                    else:
                        return
                self._rows.append(row)
                self._boot = boot
        elif kind == "ATTITUDE":
            self._att = (float(msg.roll), float(msg.pitch), float(msg.yaw))
        elif kind == "VFR_HUD":
            self._hud = (float(msg.airspeed), float(msg.throttle) / 100.0)
        elif kind == "MISSION_CURRENT":
            self._seq = int(msg.seq)
        elif kind == "WIND":
            d = math.radians(float(msg.direction))  # where it comes from
            self.wind = (-float(msg.speed) * math.cos(d), -float(msg.speed) * math.sin(d))
            self.wind_at = time.monotonic()
        elif kind == "MISSION_ITEM_REACHED":
            with self._lock:
                self.reached.append((self._boot, int(msg.seq)))
        elif kind == "STATUSTEXT":
            text = str(msg.text)
            with self._lock:
                self.statustexts.append((self._boot, text))
                m = _REACHED.search(text)
                if m:
                    self.reached.append((self._boot, int(m.group(1))))

    # -- readers -----------------------------------------------------------------------------------
    def rows(self, since_boot: float = -math.inf) -> np.ndarray:
        """(M, len(FIX_FIELDS)) positions with boot_s >= since_boot."""
        with self._lock:
            if not self._rows:
                return np.zeros((0, len(FIX_FIELDS)))
            arr = np.array(self._rows, dtype=float)
        return arr[arr[:, 0] >= since_boot]

    def last(self) -> np.ndarray | None:
        with self._lock:
            return np.array(self._rows[-1], dtype=float) if self._rows else None

    def count(self) -> int:
        with self._lock:
            return len(self._rows)

    def gap(self, now: float | None = None) -> float:
        """Seconds (ours) since the last position arrived (inf: none yet)."""
        with self._lock:
            if not self._rows:
                return math.inf
            return (time.monotonic() if now is None else now) - self._rows[-1][1]

    def clock_rate(self, window: float = 10.0) -> float:
        """Vehicle seconds per second of ours over the last `window` s of ours (1 if unknown)."""
        with self._lock:
            rows = self._rows[-2000:]
        if len(rows) < 5:
            return 1.0
        arr = np.array([(r[1], r[0]) for r in rows])
        arr = arr[arr[:, 0] >= arr[-1, 0] - window]
        if len(arr) < 5 or arr[-1, 0] - arr[0, 0] < 0.5:
            return 1.0
        # the lower envelope of (wall, boot): arrival delays only ever add
        slope = (arr[-1, 1] - arr[0, 1]) / (arr[-1, 0] - arr[0, 0])
        return float(slope) if slope > 0 else 1.0

    def vehicle_time(self, now: float, rate: float | None = None) -> float:
        """The vehicle's clock (s since its boot) at our instant `now`."""
        last = self.last()
        if last is None:
            return math.nan
        r = self.clock_rate() if rate is None else rate
        return float(last[0] + (now - last[1]) * r)

    def reached_since(self, boot: float) -> list[tuple[float, int]]:
        with self._lock:
            return [(t, s) for t, s in self.reached if t >= boot]
