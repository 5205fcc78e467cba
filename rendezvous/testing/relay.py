"""A lossy UDP relay on loopback, to test and benchmark MAVLink over a bad link.

`LossyRelay(upstreams)` listens on 127.0.0.1:`port` (any free port); a ground station connects to
`relay.connection` (`udpout:127.0.0.1:PORT`) instead of the vehicle. Every datagram from a ground
station goes to every upstream vehicle endpoint (several upstreams make one shared link, as a
radio network would), every datagram from a vehicle goes back to every ground station seen.
Each datagram, in each direction independently, is dropped with probability `loss`, sent twice
with probability `duplicate`, and held back for a random time in `delay` (so later ones overtake
it) with probability `reorder`. MAVLink sends one message per datagram, so this drops,
duplicates and reorders whole messages. `loss`, `duplicate` and `reorder` may be changed while
it runs (e.g. `relay.loss = 1.0` to cut the link). Deterministic for a given `seed` and traffic.

It runs on a daemon thread and stops by itself after `max_seconds`, on `stop()`, or at the end
of its `with` block.
"""

from __future__ import annotations

import heapq
import random
import select
import socket
import threading
import time
from dataclasses import dataclass


@dataclass
class RelayStats:
    received: int = 0
    forwarded: int = 0
    dropped: int = 0
    duplicated: int = 0
    delayed: int = 0


class LossyRelay:
    """See the module docstring."""

    def __init__(self, upstreams: list[tuple[str, int]] | tuple[str, int], *, loss: float = 0.0,
                 duplicate: float = 0.0, reorder: float = 0.0,
                 delay: tuple[float, float] = (0.002, 0.03), seed: int = 0, host: str = "127.0.0.1",
                 max_seconds: float = 120.0) -> None:
        if isinstance(upstreams, tuple) and len(upstreams) == 2 and isinstance(upstreams[1], int):
            upstreams = [upstreams]  # type: ignore[list-item]
        self.upstreams: list[tuple[str, int]] = list(upstreams)  # type: ignore[arg-type]
        self.loss = loss
        self.duplicate = duplicate
        self.reorder = reorder
        self.delay = delay
        self.max_seconds = max_seconds
        self.rng = random.Random(seed)
        self.to_vehicle = RelayStats()
        self.to_ground = RelayStats()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, 0))
        self.sock.setblocking(False)
        self.host = host
        self.port = self.sock.getsockname()[1]
        self._up: list[socket.socket] = []
        for _ in self.upstreams:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((host, 0))
            s.setblocking(False)
            self._up.append(s)
        self._clients: list[tuple[str, int]] = []
        # (due time, order, socket index (-1: towards the ground), datagram, destination)
        self._queue: list[tuple[float, int, int, bytes, tuple[str, int]]] = []
        self._n = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def connection(self) -> str:
        return f"udpout:{self.host}:{self.port}"

    @property
    def clients(self) -> list[tuple[str, int]]:
        """The ground station addresses seen so far."""
        return list(self._clients)

    def start(self) -> LossyRelay:
        self._thread = threading.Thread(target=self._run, name="lossy-relay", daemon=True)
        self._thread.start()
        return self

    def _schedule(self, sock_index: int, data: bytes, to: tuple[str, int], stats: RelayStats,
                  now: float) -> None:
        copies = 2 if self.rng.random() < self.duplicate else 1
        if copies == 2:
            stats.duplicated += 1
        for _ in range(copies):
            if self.rng.random() < self.loss:
                stats.dropped += 1
                continue
            due = now
            if self.rng.random() < self.reorder:
                due = now + self.rng.uniform(*self.delay)
                stats.delayed += 1
            self._n += 1
            heapq.heappush(self._queue, (due, self._n, sock_index, data, to))

    def _flush(self, now: float) -> None:
        while self._queue and self._queue[0][0] <= now:
            _, _, index, data, to = heapq.heappop(self._queue)
            sock = self.sock if index < 0 else self._up[index]
            try:
                sock.sendto(data, to)
            except OSError:
                continue
            (self.to_ground if index < 0 else self.to_vehicle).forwarded += 1

    def _run(self) -> None:
        deadline = time.monotonic() + self.max_seconds
        socks = [self.sock, *self._up]
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                if now >= deadline:
                    break
                timeout = 0.05
                if self._queue:
                    timeout = min(timeout, max(0.0, self._queue[0][0] - now))
                try:
                    ready, _, _ = select.select(socks, [], [], timeout)
                except (OSError, ValueError):
                    break
                now = time.monotonic()
                for s in ready:
                    while True:
                        try:
                            data, addr = s.recvfrom(65535)
                        except (BlockingIOError, InterruptedError):
                            break
                        except ConnectionError:
                            continue
                        if s is self.sock:
                            if addr not in self._clients:
                                self._clients.append(addr)
                            self.to_vehicle.received += 1
                            for i, up in enumerate(self.upstreams):
                                self._schedule(i, data, up, self.to_vehicle, now)
                        else:
                            self.to_ground.received += 1
                            for client in self._clients:
                                self._schedule(-1, data, client, self.to_ground, now)
                self._flush(time.monotonic())
        finally:
            for s in socks:
                s.close()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        else:
            for s in [self.sock, *self._up]:
                s.close()

    def __enter__(self) -> LossyRelay:
        if self._thread is None:
            self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
