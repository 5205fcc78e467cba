"""The same vehicle operations through MAVSDK (mavsdk 4.1, the ctypes binding of libcmavsdk).

`MavsdkLink` is one `Mavsdk` instance configured as a ground station with one connection (the
vehicles file's string translated by `rendezvous.mav.links.Link.mavsdk_url`); vehicles sharing the link
are told apart by system id (`Mavsdk.get_systems()`). `MavsdkSession` is one vehicle:
`MissionRaw` for upload / download / clear / set current / start (`upload_mission`,
`upload_geofence`, `upload_rally_points`, `download_mission`, `download_geofence`,
`download_rallypoints`, `clear_mission`, `set_current_mission_item`, `start_mission`),
`Action.arm()` to arm, `Telemetry.armed()` for the armed state.

MAVSDK runs its own timeouts and retries (0.5 s, 5 retries) and reports a `MissionRawResult`, not
the vehicle's MAV_MISSION_RESULT code: errors name that result. MAVSDK requires exactly one item
with current = 1; if none has it, the first item gets it (the comparison ignores `current`).
MAVSDK has no MAVLink2 signing. Its console log is routed to Python `logging` by
`quiet_mavsdk()`: its errors as warnings, its warnings as info (they repeat what the raised error
says), debug and info dropped.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from rendezvous.mav.gcs.transfer import CommandError, DiscoveryError, MissionNack, MissionTimeout, VehicleInfo
from rendezvous.mav.links import Link
from rendezvous.mav.missions.items import (
    MISSION_TYPE_FENCE,
    MISSION_TYPE_MISSION,
    MISSION_TYPE_RALLY,
    MissionItem,
)

log = logging.getLogger("mavsdk")
_quiet_lock = threading.Lock()
_quiet = False


def quiet_mavsdk() -> None:
    """Send MAVSDK's console messages to `logging` (ERROR as warning, WARN as info). Idempotent."""
    global _quiet
    with _quiet_lock:
        if _quiet:
            return
        from mavsdk import LogLevel, log_subscribe

        def handler(level: Any, message: str, file: str | None, line: int) -> bool:
            if level >= LogLevel.ERROR:
                log.warning("%s", message)
            elif level >= LogLevel.WARN:
                log.info("%s", message)
            return True

        log_subscribe(handler)
        _quiet = True


class MavsdkLink:
    """One MAVSDK instance (a ground station) on one connection, shared by the vehicles on it."""

    def __init__(self, link: Link) -> None:
        self.link = link
        self.mavsdk: Any = None
        self._lock = threading.Lock()

    def open(self) -> MavsdkLink:
        with self._lock:
            if self.mavsdk is not None:
                return self
            quiet_mavsdk()
            from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk

            m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
            result = m.add_any_connection(self.link.mavsdk_url())
            if result != ConnectionResult.SUCCESS:
                m.destroy()
                raise DiscoveryError(f"MAVSDK cannot open {self.link.mavsdk_url()}: {result.name}")
            self.mavsdk = m
        return self

    def system(self, system_id: int, timeout: float) -> Any:
        """The MAVSDK `System` with this id that has an autopilot, waiting up to `timeout` s."""
        self.open()
        deadline = time.monotonic() + timeout
        while True:
            with self._lock:
                systems = self.mavsdk.get_systems()
            found = None
            for s in systems:
                wanted = s.get_system_id() == system_id and s.has_autopilot() and s.is_connected()
                if found is None and wanted:
                    found = s
                else:
                    s.destroy()
            if found is not None:
                return found
            if time.monotonic() >= deadline:
                with self._lock:
                    others = self.mavsdk.get_systems()
                ids = sorted({s.get_system_id() for s in others})
                for s in others:
                    s.destroy()
                raise DiscoveryError(f"no autopilot with system id {system_id} on {self.link.mavsdk_url()} "
                                     f"within {timeout:g} s (MAVSDK sees systems: "
                                     f"{', '.join(map(str, ids)) or 'none'})")
            time.sleep(0.05)

    def close(self) -> None:
        with self._lock:
            if self.mavsdk is not None:
                self.mavsdk.destroy()
                self.mavsdk = None

    def __enter__(self) -> MavsdkLink:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()


def to_mavsdk(items: list[MissionItem], mission_type: int) -> list[Any]:
    from mavsdk.plugins.mission_raw import MissionItem as RawItem

    items = [replace(it, seq=i, mission_type=mission_type) for i, it in enumerate(items)]
    if items and sum(1 for it in items if it.current) != 1:
        items = [replace(it, current=1 if i == 0 else 0) for i, it in enumerate(items)]
    return [RawItem(seq=it.seq, frame=it.frame, command=it.command, current=it.current,
                    autocontinue=it.autocontinue, param1=it.param1, param2=it.param2, param3=it.param3,
                    param4=it.param4, x=int(it.x), y=int(it.y), z=it.z, mission_type=it.mission_type)
            for it in items]


def from_mavsdk(raw: list[Any]) -> list[MissionItem]:
    return [MissionItem(seq=int(r.seq), frame=int(r.frame), command=int(r.command), current=int(r.current),
                        autocontinue=int(r.autocontinue), param1=float(r.param1), param2=float(r.param2),
                        param3=float(r.param3), param4=float(r.param4), x=int(r.x), y=int(r.y), z=float(r.z),
                        mission_type=int(r.mission_type)) for r in raw]


class MavsdkSession:
    """One vehicle through MAVSDK (see the module docstring)."""

    def __init__(self, link: MavsdkLink, system_id: int, label: str | None = None) -> None:
        self.link = link
        self.system_id = system_id
        self.label = label or f"system {system_id} on {link.link}"
        self.system: Any = None
        self.mission: Any = None
        self._action: Any = None
        self._telemetry: Any = None
        self._telemetry_since = 0.0

    def connect(self, timeout: float) -> VehicleInfo:
        from mavsdk.plugins.mission_raw import MissionRaw

        try:
            self.system = self.link.system(self.system_id, timeout)
        except DiscoveryError as exc:
            raise DiscoveryError(f"{self.label}: {exc}") from None
        self.mission = MissionRaw(self.system)
        self._telemetry_plugin()
        autopilot = {"ARDUPILOT": 3, "PX4": 12}.get(getattr(self.system.autopilot_type(), "name", ""), 0)
        vehicle_type = int(self.system.vehicle_type())
        return VehicleInfo(system_id=self.system_id, component_id=1, autopilot=autopilot,
                           vehicle_type=vehicle_type, base_mode=0, custom_mode=0,
                           armed=bool(self._telemetry.armed()))

    def _fail(self, what: str, exc: Any) -> Exception:
        name = getattr(getattr(exc, "result", None), "name", str(exc))
        if name == "TIMEOUT":
            return MissionTimeout(f"{self.label}: {what}: MAVSDK timed out (MissionRawResult.TIMEOUT)")
        return MissionNack(f"{self.label}: {what} failed: MissionRawResult.{name}", -1, name)

    def upload(self, items: list[MissionItem], mission_type: int = MISSION_TYPE_MISSION,
               progress: Callable[[int, int], None] | None = None) -> None:
        from mavsdk.plugins.mission_raw import MissionRawError

        raw = to_mavsdk(items, mission_type)
        call = {MISSION_TYPE_MISSION: self.mission.upload_mission,
                MISSION_TYPE_FENCE: self.mission.upload_geofence,
                MISSION_TYPE_RALLY: self.mission.upload_rally_points}[mission_type]
        try:
            call(raw)
        except MissionRawError as exc:
            raise self._fail(f"upload of {len(items)} items (type {mission_type})", exc) from None
        if progress is not None:
            progress(len(items), len(items))

    def download(self, mission_type: int = MISSION_TYPE_MISSION,
                 progress: Callable[[int, int], None] | None = None) -> list[MissionItem]:
        from mavsdk.plugins.mission_raw import MissionRawError

        call = {MISSION_TYPE_MISSION: self.mission.download_mission,
                MISSION_TYPE_FENCE: self.mission.download_geofence,
                MISSION_TYPE_RALLY: self.mission.download_rallypoints}[mission_type]
        try:
            items = from_mavsdk(call())
        except MissionRawError as exc:
            if getattr(exc.result, "name", "") == "NO_MISSION_AVAILABLE":
                return []
            raise self._fail(f"download (type {mission_type})", exc) from None
        if progress is not None:
            progress(len(items), len(items))
        return items

    def clear(self, mission_type: int = MISSION_TYPE_MISSION) -> None:
        from mavsdk.plugins.mission_raw import MissionRawError

        try:
            if mission_type == MISSION_TYPE_MISSION:
                self.mission.clear_mission()
            else:
                self.upload([], mission_type)
        except MissionRawError as exc:
            raise self._fail(f"clear (type {mission_type})", exc) from None

    def set_current(self, seq: int) -> None:
        from mavsdk.plugins.mission_raw import MissionRawError

        try:
            self.mission.set_current_mission_item(seq)
        except MissionRawError as exc:
            raise self._fail(f"set current item {seq}", exc) from None

    def _telemetry_plugin(self) -> Any:
        if self._telemetry is None:
            from mavsdk.plugins.telemetry import Telemetry

            self._telemetry = Telemetry(self.system)
            self._telemetry_since = time.monotonic()
        return self._telemetry

    def home(self) -> tuple[float, float, float] | None:
        """Home from MAVSDK's telemetry (None while it has none)."""
        import math

        h = self._telemetry_plugin().home()
        values = (h.latitude_deg, h.longitude_deg, h.absolute_altitude_m)
        return None if any(not math.isfinite(v) for v in values) else values

    def position(self, timeout: float = 2.0) -> Any:
        """The vehicle's position and course from MAVSDK's telemetry, as a
        `rendezvous.mav.gcs.position.Fix` (None while it has none)."""
        import math

        from rendezvous.mav.gcs.position import Fix

        telemetry = self._telemetry_plugin()
        deadline = time.monotonic() + timeout
        while True:
            p = telemetry.position()
            values = (p.latitude_deg, p.longitude_deg, p.absolute_altitude_m)
            if all(math.isfinite(v) for v in values) and (values[0] or values[1]):
                break
            if time.monotonic() > deadline:
                return None
            time.sleep(0.05)
        course = None
        try:
            v = telemetry.velocity_ned()
            if math.hypot(v.north_m_s, v.east_m_s) > 1.0:
                course = math.atan2(v.east_m_s, v.north_m_s)
        except Exception:  # an older MAVSDK without velocity: position only
            pass
        return Fix(lat=values[0], lon=values[1], alt_amsl=values[2], course=course)

    def last_heard(self) -> float | None:
        """0 while MAVSDK considers the system connected (its own heartbeat timeout), else None."""
        return 0.0 if self.system is not None and self.system.is_connected() else None

    def is_armed(self) -> bool:
        """The armed state; waits for the telemetry plugin's first heartbeat (up to 1.2 s)."""
        telemetry = self._telemetry_plugin()
        while True:
            if telemetry.armed():
                return True
            if time.monotonic() - self._telemetry_since > 1.2:
                return False
            time.sleep(0.05)

    def arm(self, timeout: float) -> None:
        from mavsdk.plugins.action import Action, ActionError

        if self._action is None:
            self._action = Action(self.system)
        deadline = time.monotonic() + timeout
        while True:
            try:
                self._action.arm()
                return
            except ActionError as exc:
                name = getattr(exc.result, "name", str(exc))
                if name in ("UNSUPPORTED", "NO_SYSTEM") or time.monotonic() + 0.5 > deadline:
                    raise CommandError(f"{self.label}: arming refused: ActionResult.{name}", 400,
                                       None) from None
            time.sleep(0.5)

    def start(self, autopilot: str) -> int:
        """`MissionRaw.start_mission()`; 0 when accepted (MAVSDK picks the command for the autopilot)."""
        from mavsdk.plugins.mission_raw import MissionRawError

        try:
            self.mission.start_mission()
        except MissionRawError as exc:
            raise CommandError(f"{self.label}: start refused: MissionRawResult.{exc.result.name}", 300,
                               None) from None
        return 0

    def close(self) -> None:
        if self.system is not None:
            self.system.destroy()
            self.system = None
