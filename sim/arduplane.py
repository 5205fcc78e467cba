"""Real ArduPlane SITL instances: find the binary, start one in its own directory, stop it.

The binary is ArduPilot's `arduplane` built for SITL (`./waf configure --board sitl && ./waf
plane`, see docs/arduplane.md), found from an explicit path or the environment variable
`RENDEZVOUS_ARDUPLANE`; its parameter files are taken from the binary's folder (`plane.parm`,
then `rendezvous.parm` and `arspd-eas-fix.parm` when present), plus any extra files given.

`ArduPlaneInstance.start(...)` runs `arduplane --model plane -I N --sysid S --home ... --defaults
... --serial0 tcp:0 --wipe --speedup X` in a fresh temporary directory (each instance writes its
eeprom, logs and terrain there) with the instance number N chosen so that its ports (TCP 5760 +
10 N .. 5763 + 10 N, UDP 5501 + 10 N) are free on 127.0.0.1 (several users of one machine), waits
until SERIAL0 accepts a TCP connection, and `stop()` ends exactly that process (terminate, then
kill) and removes the directory; an instance also ends when the process that started it dies
(PR_SET_PDEATHSIG on Linux). Connection string of an instance: `tcp:127.0.0.1:5760+10N`.
"""

from __future__ import annotations

import os
import random
import shutil
import socket
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

ENV = "RENDEZVOUS_ARDUPLANE"
PARM_FILES = ("plane.parm", "rendezvous.parm", "arspd-eas-fix.parm")
BASE_TCP = 5760
BASE_UDP = 5501
MAX_INSTANCES = 200
_lock = threading.Lock()
_claimed: set[int] = set()


class ArduPlaneError(RuntimeError):
    """The ArduPlane SITL binary is missing or an instance did not come up."""


def find_arduplane(path: str | os.PathLike[str] | None = None) -> Path | None:
    """The ArduPlane SITL binary: `path`, else $RENDEZVOUS_ARDUPLANE; None if neither names a file."""
    chosen = path if path is not None else os.environ.get(ENV) or None
    if chosen is None:
        return None
    p = Path(chosen).expanduser()
    return p if p.is_file() else None


def why_no_arduplane() -> str:
    """Why `find_arduplane()` found nothing (for a skipped test)."""
    value = os.environ.get(ENV)
    if not value:
        return f"{ENV} is not set (the path of an ArduPlane SITL binary, see docs/arduplane.md)"
    return f"{ENV}={value} is not a file"


def default_parm_files(binary: Path) -> list[Path]:
    """The parameter files beside the binary, in load order (later ones override)."""
    return [binary.parent / n for n in PARM_FILES if (binary.parent / n).is_file()]


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the process that started it dies (Linux)."""
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _free(instance: int) -> bool:
    ports = [(socket.SOCK_STREAM, BASE_TCP + 10 * instance + k) for k in range(4)]
    ports.append((socket.SOCK_DGRAM, BASE_UDP + 10 * instance))
    for kind, port in ports:
        with socket.socket(socket.AF_INET, kind) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                return False
    return True


def claim_instance() -> int:
    """A free instance number (its ports unused on 127.0.0.1), not handed out before by this process."""
    with _lock:
        start = random.randrange(MAX_INSTANCES)
        for k in range(MAX_INSTANCES):
            n = (start + k) % MAX_INSTANCES
            if BASE_TCP + 10 * n + 3 > 65535 or n in _claimed:
                continue
            if _free(n):
                _claimed.add(n)
                return n
    raise ArduPlaneError("no free ArduPlane SITL instance number (ports 5760 + 10 N all in use)")


@dataclass
class ArduPlaneInstance:
    binary: Path
    instance: int
    system_id: int
    workdir: Path
    process: subprocess.Popen
    started_at: float = field(default_factory=time.monotonic)

    @property
    def port(self) -> int:
        return BASE_TCP + 10 * self.instance

    @property
    def connection(self) -> str:
        return f"tcp:127.0.0.1:{self.port}"

    @classmethod
    def start(cls, binary: Path, system_id: int, home: tuple[float, float, float, float], *,
              speedup: float = 1.0, parm_files: list[Path] | None = None,
              extra_parm: list[Path] | None = None, instance: int | None = None,
              wait: float = 20.0) -> ArduPlaneInstance:
        """Start one instance (home = lat, lon deg, alt AMSL m, heading deg) and wait for its TCP port."""
        if not binary.is_file():
            raise ArduPlaneError(f"no ArduPlane SITL binary at {binary}")
        n = claim_instance() if instance is None else instance
        workdir = Path(tempfile.mkdtemp(prefix=f"arduplane-{system_id}-"))
        files = [*(default_parm_files(binary) if parm_files is None else parm_files), *(extra_parm or [])]
        where = ",".join(f"{v:.7f}" if i < 2 else f"{v:g}" for i, v in enumerate(home))
        cmd = [str(binary), "--model", "plane", "--speedup", f"{speedup:g}", f"-I{n}", "--sysid",
               str(system_id), "--home", where, "--serial0", "tcp:0", "--wipe"]
        if files:
            cmd += ["--defaults", ",".join(str(f) for f in files)]
        log = open(workdir / "arduplane.out", "wb")
        try:
            proc = subprocess.Popen(cmd, cwd=workdir, stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True,
                                    preexec_fn=_die_with_parent)
        finally:
            log.close()
        inst = cls(binary=binary, instance=n, system_id=system_id, workdir=workdir, process=proc)
        try:
            inst.wait_port(wait)
        except BaseException:
            inst.stop()
            raise
        return inst

    def wait_port(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise ArduPlaneError(f"ArduPlane (system {self.system_id}) exited with status "
                                     f"{self.process.returncode}: {self.output_tail()}")
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.5):
                    return
            except OSError:
                time.sleep(0.1)
        raise ArduPlaneError(f"ArduPlane (system {self.system_id}) did not open TCP {self.port} "
                             f"within {timeout:g} s")

    def output_tail(self, n: int = 400) -> str:
        try:
            return (self.workdir / "arduplane.out").read_text(errors="replace")[-n:].strip()
        except OSError:
            return ""

    def alive(self) -> bool:
        return self.process.poll() is None

    def stop(self) -> None:
        """End this instance's process (only it) and remove its directory."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(3.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(3.0)
        with _lock:
            _claimed.discard(self.instance)
        shutil.rmtree(self.workdir, ignore_errors=True)


def wait_mission_storage(session: object, timeout: float = 15.0) -> float:
    """Wait until the instance accepts a mission upload (it answers MAV_MISSION_NO_SPACE for about
    2 s after boot); uploads a mission of only the home item. Returns the seconds waited."""
    from rendezvous.mav.gcs.transfer import MissionNack, MissionTimeout
    from rendezvous.mav.missions.items import CMD_NAV_WAYPOINT, FRAME_GLOBAL, MissionItem

    home = MissionItem(seq=0, frame=FRAME_GLOBAL, command=CMD_NAV_WAYPOINT)

    t0 = time.monotonic()
    while True:
        try:
            session.upload([home], 0)  # type: ignore[attr-defined]
            return time.monotonic() - t0
        except (MissionNack, MissionTimeout) as exc:
            if time.monotonic() - t0 > timeout:
                raise ArduPlaneError(f"ArduPlane does not accept a mission after {timeout:g} s: "
                                     f"{exc}") from None
            time.sleep(0.25)
