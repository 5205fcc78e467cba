"""PX4 SITL fleet: one PX4 (fixed-wing SIH airframe 10041) per UAV, each in its own working folder.

The runtime is PX4's `px4_sitl_default` build (`bin/px4` with its `px4-*` symlinks and `etc/`):
either the build folder itself or a .tgz of it, found from the `--px4` option or the
`RENDEZVOUS_PX4` environment variable (`resolve_runtime`). A .tgz is unpacked per instance into
that instance's temporary folder, symlinks kept. PX4's instance number `-i N` is global on the
machine (PX4 keeps a lock and a socket per instance in /tmp) and shifts every UDP port by N
(`Px4Ports`): the fleet picks instances whose ports are free. MAV_SYS_ID is the UAV id, the SIH
home is the scenario origin (`SIH_LOC_*`), logging is off. See docs/px4.md for the measured
behaviour (ports, takeoff, hold, speeds).

`Px4Fleet` starts the instances (a context manager; `close` stops what it started), gives the
(uav, connection, system id) triples and writes the vehicles file; `takeoff_and_hold` arms
each aircraft, takes it off and sends it to hold (loiter) over its scenario start.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import tarfile
import tempfile
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rendezvous.mav.gcs.vehicles import save_vehicles

from rendezvous.infra.errors import InputError

PX4_ENV = "RENDEZVOUS_PX4"
AIRFRAME = 10041  # sihsim_airplane: "Plane SITL for SIH"
MAX_INSTANCES = 10  # PX4 shares the onboard remote port above instance 9


@dataclass(frozen=True)
class Px4Ports:
    """The UDP ports of PX4 SITL instance `-i N` (etc/init.d-posix/px4-rc.mavlink, measured)."""

    instance: int

    @property
    def gcs(self) -> int:  # ground-station link: listens here, sends to 127.0.0.1:14550
        return 18570 + self.instance

    @property
    def gcs_remote(self) -> int:  # where our copy of px4-rc.mavlink makes the GCS link send
        return 18670 + self.instance

    @property
    def onboard(self) -> int:  # API/offboard link: listens here, sends to onboard_remote
        return 14580 + self.instance

    @property
    def onboard_remote(self) -> int:
        return 14540 + self.instance

    @property
    def listening(self) -> tuple[int, ...]:
        """Every UDP port the instance binds (on all interfaces)."""
        i = self.instance
        return (18570 + i, 14580 + i, 14280 + i, 13030 + i, 19450 + i)

    @property
    def connection(self) -> str:
        """How a ground station reaches it: listen where the GCS link sends. PX4 answers only the
        first address that spoke to a link, so every ground station must use this one address."""
        return f"udpin:127.0.0.1:{self.gcs_remote}"

    @property
    def control(self) -> str:
        """The fleet's own link (takeoff, hold, heartbeats): the onboard link."""
        return f"udpin:127.0.0.1:{self.onboard_remote}"


class Px4Error(RuntimeError):
    """A PX4 SITL instance did not start, answer or fly as asked."""


def resolve_runtime(path: str | Path | None = None, key: str = "--px4") -> Path:
    """The PX4 runtime (.tgz or build folder) from `path`, else from $RENDEZVOUS_PX4."""
    source, where = (path, key) if path is not None else (os.environ.get(PX4_ENV), PX4_ENV)
    if not source:
        raise InputError(None, key, f"no PX4 SITL given: pass {key} PATH or set {PX4_ENV} (a "
                                    "px4_sitl_default build folder with bin/px4 and etc/, or a .tgz of it)")
    p = Path(source)
    if p.is_dir():
        if not (p / "bin" / "px4").is_file() or not (p / "etc").is_dir():
            raise InputError(p, where, "expected a PX4 SITL build folder with bin/px4 and etc/")
        return p
    if p.is_file() and tarfile.is_tarfile(p):
        return p
    raise InputError(p, where, "expected a PX4 SITL build folder (bin/px4, etc/) or a .tgz of it"
                               + ("" if p.exists() else " (no such file)"))


GCS_LINE = "mavlink start -x -u $udp_gcs_port_local -r 4000000 -f"


def unpack_runtime(runtime: Path, dest: Path) -> Path:
    """A folder with bin/px4 and etc/ for one instance: the .tgz unpacked into `dest` (symlinks
    kept), or for a build folder its bin/ linked and its etc/ copied. The copy's px4-rc.mavlink
    makes the GCS link send to `Px4Ports.gcs_remote` (PX4's own default, 14550, is one port for
    every instance)."""
    dest.mkdir(parents=True, exist_ok=True)
    if runtime.is_dir():
        (dest / "bin").symlink_to((runtime / "bin").resolve(), target_is_directory=True)
        shutil.copytree(runtime / "etc", dest / "etc", symlinks=True)
        return _patched(dest, runtime)
    with tarfile.open(runtime) as tar:
        tar.extractall(dest, filter="tar")
    root = dest if (dest / "bin" / "px4").exists() else next(
        (d for d in dest.iterdir() if (d / "bin" / "px4").exists()), None)
    if root is None:
        raise InputError(runtime, None, "the archive holds no bin/px4")
    return _patched(root, runtime)


def _patched(root: Path, runtime: Path) -> Path:
    rc = root / "etc" / "init.d-posix" / "px4-rc.mavlink"
    text = rc.read_text()
    if GCS_LINE not in text:
        raise Px4Error(f"{runtime}: etc/init.d-posix/px4-rc.mavlink has no line {GCS_LINE!r} "
                       "(another PX4 version?)")
    rc.write_text(text.replace(GCS_LINE, GCS_LINE + " -o $((18670+px4_instance))", 1))
    return root


def ports_free(ports: Px4Ports) -> bool:
    """Can instance `ports.instance` bind all its UDP ports now?"""
    for port in ports.listening:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("0.0.0.0", port))
            except OSError:
                return False
    for port in (ports.gcs_remote, ports.onboard_remote):  # where we listen
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                return False
    return not Path(f"/tmp/px4_lock-{ports.instance}").exists()


def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass
    os.setsid()


class Px4Instance:
    """One PX4 SITL process (`bin/px4 -i N`), its working folder and its console log."""

    def __init__(self, runtime: Path, instance: int, workdir: Path,
                 params: Mapping[str, float | int] | None = None, max_seconds: float | None = None,
                 speed: float = 1.0) -> None:
        self.runtime = runtime
        self.speed = speed
        self.ports = Px4Ports(instance)
        self.workdir = workdir
        self.params = dict(params or {})
        self.max_seconds = max_seconds
        self.process: subprocess.Popen[bytes] | None = None
        self.root: Path | None = None
        self._watchdog: threading.Timer | None = None

    @property
    def console(self) -> Path:
        return self.workdir / "px4.out"

    def start(self) -> None:
        self.root = unpack_runtime(self.runtime, self.workdir / "px4")
        rootfs = self.workdir / "rootfs"
        rootfs.mkdir(parents=True, exist_ok=True)
        env = {k: v for k, v in os.environ.items() if not k.startswith("PX4_")}
        env.update(PX4_SIM_MODEL="sihsim_airplane", PX4_SIMULATOR="sihsim",
                   PX4_SYS_AUTOSTART=str(AIRFRAME), PX4_PARAM_SDLOG_MODE="-1", PX4_PARAM_SDLOG_BACKEND="0")
        env.update({f"PX4_PARAM_{k}": _param_text(v) for k, v in self.params.items()})
        if self.speed != 1.0:
            env["PX4_SIM_SPEED_FACTOR"] = f"{self.speed:g}"  # SIH runs lockstep at this factor
        cmd = [str(self.root / "bin" / "px4"), "-i", str(self.ports.instance),
               "-d", str((self.root / "etc").resolve()), "-w", str(rootfs.resolve())]
        with open(self.console, "wb") as out:
            self.process = subprocess.Popen(cmd, cwd=rootfs, env=env, stdin=subprocess.DEVNULL,
                                            stdout=out, stderr=subprocess.STDOUT,
                                            preexec_fn=_die_with_parent)
        if self.max_seconds is not None:
            self._watchdog = threading.Timer(self.max_seconds, self.stop)
            self._watchdog.daemon = True
            self._watchdog.start()

    def console_text(self) -> str:
        try:
            return self.console.read_text(errors="replace")
        except OSError:
            return ""

    def failure(self) -> str | None:
        """Why the process is gone (None while it runs)."""
        if self.process is None or self.process.poll() is None:
            return None
        text = self.console_text()
        if "already running for instance" in text:
            return f"PX4 instance {self.ports.instance} is already running on this machine"
        tail = " | ".join(line.strip() for line in text.strip().splitlines()[-3:])
        return f"PX4 exited with status {self.process.returncode}: {tail}"

    def ready(self) -> bool:
        return "Ready for takeoff" in self.console_text()

    def stop(self, timeout: float = 5.0) -> None:
        if self._watchdog is not None:
            self._watchdog.cancel()
        p = self.process
        if p is None or p.poll() is not None:
            return
        p.send_signal(signal.SIGINT)
        try:
            p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout)


def _param_text(value: float | int) -> str:
    return str(int(value)) if isinstance(value, int) or float(value).is_integer() and abs(value) < 2**31 \
        else repr(float(value))


def origin_params(scenario: Any) -> dict[str, float]:
    """SIH home at the scenario origin: the vehicle's home, and altitude 0 of frame-6 missions."""
    o = scenario.origin
    return {"SIH_LOC_LAT0": float(o.lat), "SIH_LOC_LON0": float(o.lon), "SIH_LOC_H0": float(o.alt)}


class Px4Fleet:
    """One PX4 SITL per UAV of the scenario (system id = UAV id); a context manager."""

    def __init__(self, scenario: Any, runtime: str | Path | None = None, *,
                 params: Mapping[str, float | int] | None = None, first_instance: int = 0,
                 workdir: str | Path | None = None, max_seconds: float | None = None,
                 uav_ids: list[int] | None = None, speed: float = 1.0) -> None:
        self.scenario = scenario
        self.speed = speed
        self.runtime = resolve_runtime(runtime)
        self.params = dict(params or {})
        self.first_instance = first_instance
        self.max_seconds = max_seconds
        self.uav_ids = list(uav_ids) if uav_ids is not None else [u.id for u in scenario.uavs]
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        self.workdir = Path(workdir) if workdir is not None else None
        self.instances: dict[int, Px4Instance] = {}
        self.controls: dict[int, Any] = {}  # uav -> rendezvous.sim.px4control.Px4Control

    # -- start / stop -------------------------------------------------------------------------
    def start(self, timeout: float = 60.0) -> Px4Fleet:
        """Start every instance and wait for each to be ready for takeoff."""
        if self.workdir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="rendezvous-px4-")
            self.workdir = Path(self._tmp.name)
        try:
            instance = self.first_instance
            for uav in self.uav_ids:
                while instance < MAX_INSTANCES and not ports_free(Px4Ports(instance)):
                    instance += 1
                if instance >= MAX_INSTANCES:
                    raise Px4Error(f"no free PX4 instance for UAV {uav} (instances {self.first_instance}.."
                                   f"{MAX_INSTANCES - 1} busy)")
                params = {**origin_params(self.scenario), **self.params, "MAV_SYS_ID": uav}
                inst = Px4Instance(self.runtime, instance, self.workdir / f"uav{uav}", params,
                                   self.max_seconds, self.speed)
                inst.start()
                self.instances[uav] = inst
                instance += 1
            self.wait_ready(timeout)
            self._open_controls(timeout)
        except BaseException:
            self.close()
            raise
        return self

    def wait_ready(self, timeout: float) -> None:
        end = time.monotonic() + timeout
        waiting = dict(self.instances)
        while waiting:
            for uav, inst in list(waiting.items()):
                why = inst.failure()
                if why is not None:
                    raise Px4Error(f"UAV {uav}: {why} (console: {inst.console})")
                if inst.ready():
                    del waiting[uav]
            if waiting and time.monotonic() > end:
                raise Px4Error(f"UAVs {sorted(waiting)}: PX4 not ready for takeoff within {timeout:g} s")
            time.sleep(0.2)

    def _open_controls(self, timeout: float) -> None:
        from rendezvous.sim.px4control import Px4Control

        for uav, inst in self.instances.items():
            self.controls[uav] = Px4Control(inst.ports.control, uav)
        for uav, control in self.controls.items():
            if not control.wait_heartbeat(timeout):
                raise Px4Error(f"UAV {uav}: no HEARTBEAT on {self.instances[uav].ports.control} "
                               f"within {timeout:g} s")

    def takeoff_and_hold(self, timeout: float = 300.0, progress: Any = None) -> list[Any]:
        """Take every aircraft off and hold it over its scenario start (rendezvous.sim.px4hold);
        the last `HoldState` of each."""
        from rendezvous.sim.px4hold import hold_fleet_at_starts

        return hold_fleet_at_starts(self, timeout=timeout, progress=progress)

    def close(self) -> None:
        for control in self.controls.values():
            control.close()
        self.controls.clear()
        for inst in self.instances.values():
            inst.stop()
        if self._tmp is not None:
            shutil.rmtree(self._tmp.name, ignore_errors=True)
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> Px4Fleet:
        return self.start() if not self.instances else self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- what a ground station needs ----------------------------------------------------------
    @property
    def connections(self) -> list[tuple[int, str, int]]:
        """(uav, connection string, system id) per vehicle, in scenario order."""
        return [(uav, inst.ports.connection, uav) for uav, inst in self.instances.items()]

    def write_vehicles(self, path: str | Path) -> None:
        """The vehicles file (rendezvous.mav.gcs.vehicles format) that reaches these instances."""
        from rendezvous.mav.gcs.vehicles import Vehicle
        from rendezvous.mav.links import parse_link

        vehicles = [Vehicle(uav=uav, connection=c, link=parse_link(c, None, "connection"), system_id=s,
                            autopilot="px4") for uav, c, s in self.connections]
        save_vehicles(path, vehicles, comment=f"PX4 SITL fleet (SIH airplane) of {self.scenario.name}")
