"""The SITL fleet in a child process, with a small control channel, that stops by itself.

`FleetProcess(scenario, options)` spawns a process that builds a `rendezvous.sim.fleet.Fleet` and runs it:
with `hold=True` the clock stays at t = 0 until every vehicle has been started over MAVLink,
then it flies `duration` simulated seconds (as fast as possible unless `speed` is set), or less
when `finish_after` / `finish_reached` are set and met (`FleetStatus.reason` "finished"), and
keeps answering MAVLink (clock frozen at the end) until told to stop. The parent talks to it
through a pipe:
- `start(timeout)` waits until the vehicles listen and returns their (uav, connection, system
  id); `status()` -> `FleetStatus` (phase "hold" / "flying" / "done", simulated time, wall
  times, the UAVs that reached their `finish_reached` item); `wait(timeout)` blocks until the
  flight is done; `flight_log()` fetches the `FlightLog`; `stop()` ends the child (also on
  leaving the `with` block).
The child ends by itself when the parent process is gone or the pipe is closed, after
`max_wall` seconds of wall time in total, and on any error (reported to the parent).
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import traceback
from dataclasses import dataclass, replace
from multiprocessing.connection import Connection
from typing import Any

from rendezvous.planner.scenario import Scenario
from rendezvous.sim.fleet import FleetOptions
from rendezvous.sim.flightlog import FlightLog

DEFAULT_MAX_WALL = 600.0  # s: the child never outlives this


class FleetProcessError(RuntimeError):
    """The fleet process failed, or did not answer in time."""


@dataclass(frozen=True)
class FleetStatus:
    phase: str  # "hold", "flying", "done"
    t: float  # simulated time (s)
    started: tuple[int, ...]  # UAV ids that have been started
    wall_build: float  # s to build the fleet (load, trim)
    wall_hold: float  # s held at t = 0
    wall_flight: float  # s of wall time flying (so far)
    steps: int
    arrived: tuple[int, ...] = ()  # UAV ids that reached their FleetOptions.finish_reached item
    reason: str = ""  # why the flight ended: "until" (duration flown) or "finished"


class FleetProcess:
    """A fleet running in a child process (see the module docstring)."""

    def __init__(self, scenario: Scenario, options: FleetOptions | None = None,
                 max_wall: float = DEFAULT_MAX_WALL) -> None:
        self.scenario = scenario
        self.options = options or FleetOptions(speed=None, hold=True)
        self.max_wall = float(max_wall)
        self._conn: Any = None
        self._proc: Any = None
        self.connections: list[tuple[int, str, int]] = []
        self._done: FleetStatus | None = None

    # -- life cycle ---------------------------------------------------------------------------

    def start(self, timeout: float = 60.0) -> list[tuple[int, str, int]]:
        """Launch the child (`python -m rendezvous.sim.fleetproc FD` on a socket pair) and wait until its
        vehicles listen; returns their (uav, connection, system id)."""
        ours, theirs = socket.socketpair()
        env = dict(os.environ)
        env.setdefault("JSBSIM_DEBUG", "0")
        try:
            self._proc = subprocess.Popen([sys.executable, "-m", "rendezvous.sim.fleetproc",
                                           str(theirs.fileno())],
                                          pass_fds=(theirs.fileno(),), env=env,
                                          stdin=subprocess.DEVNULL)
        finally:
            theirs.close()
        self._conn = Connection(ours.detach())
        self._conn.send(("config", self.scenario, self.options, self.max_wall, os.getpid()))
        _, value = self._receive(timeout, "ready")
        self.connections = [tuple(c) for c in value]
        return list(self.connections)

    def _receive(self, timeout: float, want: str) -> tuple[str, Any]:
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0 or not self._conn.poll(min(left, 0.5)):
                if left <= 0:
                    raise FleetProcessError(f"the SITL fleet did not answer {want!r} within {timeout:g} s")
                if self._proc is not None and self._proc.poll() is not None:
                    raise FleetProcessError(f"the SITL fleet process ended (exit code "
                                            f"{self._proc.returncode}) before {want!r}")
                continue
            try:
                kind, value = self._conn.recv()
            except (EOFError, OSError) as exc:
                raise FleetProcessError(f"the SITL fleet process is gone ({exc})") from None
            if kind == "error":
                raise FleetProcessError(f"the SITL fleet failed: {str(value).splitlines()[0]}")
            if kind == "done":
                self._done = value
                if want == "done":
                    return kind, value
                continue
            if kind == want:
                return kind, value

    def _ask(self, what: str, timeout: float, *args: Any) -> Any:
        if self._conn is None:
            raise FleetProcessError("the SITL fleet is not running (call start() first)")
        try:
            self._conn.send((what, *args))
        except (OSError, EOFError):  # the child has ended: say what it said, not a broken pipe
            raise FleetProcessError(self._last_words() or "the SITL fleet process is gone") from None
        return self._receive(timeout, what)[1]

    def _last_words(self) -> str | None:
        """The error the child sent before it ended, if any (first line)."""
        try:
            while self._conn.poll(0.2):
                kind, value = self._conn.recv()
                if kind == "error":
                    return f"the SITL fleet failed: {str(value).splitlines()[0]}"
        except (OSError, EOFError):
            pass
        return None

    def status(self, timeout: float = 10.0) -> FleetStatus:
        return self._ask("status", timeout)

    def wait(self, timeout: float) -> FleetStatus:
        """Block until the flight is done (duration flown); FleetProcessError on timeout."""
        if self._done is not None:
            return self._done
        return self._receive(timeout, "done")[1]

    def flight_log(self, timeout: float = 30.0) -> FlightLog:
        return self._ask("log", timeout)

    def stop(self, timeout: float = 5.0) -> None:
        if self._conn is not None:
            try:
                self._conn.send(("stop",))
            except (OSError, EOFError):
                pass
        if self._proc is not None:
            try:
                self._proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self._proc.terminate()
                try:
                    self._proc.wait(2.0)
                except subprocess.TimeoutExpired:
                    self._proc.kill()
                    self._proc.wait()
        if self._conn is not None:
            self._conn.close()
        self._conn = None
        self._proc = None

    def __enter__(self) -> FleetProcess:
        if self._proc is None:
            self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


# -- the child ----------------------------------------------------------------------------------


class _Gone(Exception):
    pass


def _child_main(conn: Any, scenario: Scenario, options: FleetOptions, max_wall: float,
                parent_pid: int) -> None:
    from rendezvous.sim.fleet import Fleet

    wall0 = time.monotonic()
    fleet = None
    times = {"build": 0.0, "hold": 0.0, "flight": 0.0}
    phase = "hold"

    reason = ""

    def status() -> FleetStatus:
        started = tuple(v.uav_id for v in fleet.vehicles if v.started) if fleet else ()
        return FleetStatus(phase, fleet.t if fleet else 0.0, started, times["build"], times["hold"],
                           times["flight"], fleet.steps if fleet else 0,
                           fleet.arrived if fleet else (), reason)

    stopping = False

    def poll() -> bool:
        """Serve the parent's requests; True when the child must stop."""
        nonlocal stopping
        if os.getppid() != parent_pid or time.monotonic() - wall0 > max_wall:
            return True
        try:
            while conn.poll():
                msg = conn.recv()
                if msg[0] == "stop":
                    stopping = True
                elif msg[0] == "status":
                    conn.send(("status", status()))
                elif msg[0] == "log":
                    conn.send(("log", fleet.flight_log()))
        except (EOFError, OSError):
            return True
        return stopping

    try:
        fleet = Fleet(scenario, replace(options, max_wall=None))
        times["build"] = time.monotonic() - wall0
        conn.send(("ready", fleet.connections))
        t_hold = time.monotonic()
        if fleet.holding and not fleet.hold(should_stop=poll):
            return
        times["hold"] = time.monotonic() - t_hold
        phase = "flying"
        t_fly = time.monotonic()

        def progress(f: Fleet) -> None:
            times["flight"] = time.monotonic() - t_fly

        reason = fleet.run(should_stop=poll, progress=progress)
        times["flight"] = time.monotonic() - t_fly
        if reason not in ("until", "finished"):
            return
        phase = "done"
        fleet.freeze()
        conn.send(("done", status()))
        # keep answering MAVLink with the clock frozen at the end, until told to stop
        while not poll():
            fleet.service()
            fleet.wait_sockets(0.02)
    except Exception as exc:  # report, then end: the parent decides
        try:
            conn.send(("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=5)}"))
        except (OSError, EOFError):
            pass
    finally:
        if fleet is not None:
            fleet.close()
        try:
            conn.close()
        except OSError:
            pass


def main(argv: list[str] | None = None) -> int:
    """Child entry point: `python -m rendezvous.sim.fleetproc FD` (FD: our end of the socket pair)."""
    args = sys.argv[1:] if argv is None else argv
    conn = Connection(int(args[0]))
    try:
        if not conn.poll(30.0):
            return 1
        kind, scenario, options, max_wall, parent_pid = conn.recv()
    except (EOFError, OSError, ValueError):
        return 1
    import rendezvous.sim.fleetproc as module  # not __main__: what it sends must unpickle in the parent

    module._child_main(conn, scenario, options, max_wall, parent_pid)
    return 0


if __name__ == "__main__":
    sys.exit(main())
