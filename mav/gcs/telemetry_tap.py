"""A ground station's telemetry tap: one pymavlink connection per vehicle, polled without blocking.

`TelemetryTap([(uav, connection), ...])` opens each link (`rendezvous.mav.links`), announces itself
with a GCS heartbeat so that the vehicle starts streaming to it, and `poll(handler)` hands every
message that has arrived to `handler(uav, msg)`. Used by the replanning loop to feed the wind
estimator (`rendezvous.mav.gcs.wind`); it sends nothing but heartbeats.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from rendezvous.mav.links import open_mavlink, parse_link

HEARTBEAT_PERIOD = 1.0  # s of wall time


class TelemetryTap:
    """Non-blocking readers of several vehicles' telemetry (see the module docstring)."""

    def __init__(self, vehicles: list[tuple[int, str]], source_system: int = 254) -> None:
        self._conns: list[tuple[int, Any]] = []
        try:
            for uav, connection in vehicles:
                self._conns.append((uav, open_mavlink(parse_link(connection),
                                                      source_system=source_system)))
        except Exception:
            self.close()
            raise
        self._last_beat = -1e9
        self.received = 0
        self.heartbeat()

    def heartbeat(self) -> None:
        from rendezvous.mav.links import mavlink_module

        ml = mavlink_module()
        for _, c in self._conns:
            c.mav.heartbeat_send(ml.MAV_TYPE_GCS, ml.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self._last_beat = time.monotonic()

    def poll(self, handler: Callable[[int, Any], None], max_messages: int = 1000) -> int:
        """Hand every message waiting on every link to `handler(uav, msg)`; returns how many."""
        if time.monotonic() - self._last_beat > HEARTBEAT_PERIOD:
            self.heartbeat()
        n = 0
        for uav, c in self._conns:
            for _ in range(max_messages):
                msg = c.recv_match(blocking=False)
                if msg is None:
                    break
                if msg.get_type() == "BAD_DATA":
                    continue
                handler(uav, msg)
                n += 1
        self.received += n
        return n

    def close(self) -> None:
        for _, c in self._conns:
            try:
                c.close()
            except OSError:
                pass
        self._conns = []

    def __enter__(self) -> TelemetryTap:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
