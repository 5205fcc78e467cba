"""Stand-alone vehicles without physics behind real MAVLink endpoints, for tests and benchmarks.

`PointVehicle` is a `VehicleHooks` implementation: a point that holds its position or flies the
mission it was given in AUTO as a simple kinematic point (straight to each NAV item at the speed
of the last DO_CHANGE_SPEED, instant turns, a limited climb rate, circles in LOITER), reporting
MISSION_ITEM_REACHED through its endpoint. Every command and mode change is recorded in `events`
with the endpoint's clock, so tests can see when a start arrived.

`StandaloneFleet` runs endpoints and their vehicles on one daemon thread against the real clock
(`time.monotonic()` since the fleet started): it waits on the sockets with `select`, services
every endpoint and steps every vehicle. It stops by itself after `max_seconds`, or on `stop()` /
leaving its `with` block. `fleet.vehicles_toml()` is the matching vehicles file.
"""

from __future__ import annotations

import math
import select
import threading
import time
from dataclasses import dataclass
from typing import Any

from rendezvous.mav.gcs.vehicles import vehicles_toml
from rendezvous.mav.missions.items import (
    CMD_DO_CHANGE_SPEED,
    CMD_NAV_LOITER_TIME,
    CMD_NAV_LOITER_UNLIM,
    MISSION_TYPE_MISSION,
    MissionItem,
)
from rendezvous.mav.vehicle.endpoint import (
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_AUTOPILOT_GENERIC,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MISSION_STATE_ACTIVE,
    MISSION_STATE_COMPLETE,
    MISSION_STATE_NO_MISSION,
    MISSION_STATE_NOT_STARTED,
    PLANE_MODES,
    VehicleEndpoint,
    VehicleHooks,
    VehicleState,
)

EARTH_RADIUS = 6378137.0
NAV_LIMIT = 95  # MAV_CMD below this are NAV commands
RELATIVE_FRAMES = (3, 6)


@dataclass
class Event:
    t: float  # endpoint clock (s)
    kind: str  # "mode", "arm", "start", "current", "mission", "reached"
    value: Any


class PointVehicle(VehicleHooks):
    """A kinematic point vehicle (see the module docstring)."""

    def __init__(self, lat: float, lon: float, alt_amsl: float, *, speed: float = 25.0, course: float = 0.0,
                 home: tuple[float, float, float] | None = None, mode: str = "LOITER", armed: bool = True,
                 moving: bool = True, loiter_radius: float = 80.0, climb_rate: float = 5.0,
                 require_armed_for_start: bool = True) -> None:
        self.lat, self.lon, self.alt = float(lat), float(lon), float(alt_amsl)
        self.speed = float(speed)
        self.course = float(course)
        self.home = home if home is not None else (self.lat, self.lon, self.alt)
        self.mode = mode
        self.armed = armed
        self.moving = moving
        self.loiter_radius = loiter_radius
        self.climb_rate = climb_rate
        self.require_armed_for_start = require_armed_for_start
        self.mission: list[MissionItem] = []
        self.current = 0
        self.state = MISSION_STATE_NO_MISSION
        self.events: list[Event] = []
        self._last: float | None = None
        self._loiter_center: tuple[float, float] | None = None
        self._loiter_until: float | None = None
        self._vn = self._ve = self._vd = 0.0

    # -- hooks -----------------------------------------------------------------------------------
    def _first_item(self) -> int:
        ardupilot = self.endpoint is not None and self.endpoint.autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA
        return 1 if ardupilot and len(self.mission) > 1 else 0

    def vehicle_state(self, now: float) -> VehicleState:
        return VehicleState(lat=self.lat, lon=self.lon, alt_amsl=self.alt, vn=self._vn, ve=self._ve,
                            vd=self._vd, yaw=self.course, airspeed=self.speed if self.moving else 0.0,
                            throttle=0.5,
                            mode=self.mode, armed=self.armed, mission_current=self.current,
                            mission_state=self.state, home=self.home)

    def on_mission_changed(self, mission_type: int, items: list[MissionItem], now: float) -> None:
        if mission_type != MISSION_TYPE_MISSION:
            return
        self.events.append(Event(now, "mission", len(items)))
        self.mission = list(items)
        self.current = self._first_item() if items else 0
        self._loiter_until = None
        if not items:
            self.state = MISSION_STATE_NO_MISSION
        else:
            self.state = MISSION_STATE_ACTIVE if self.mode == "AUTO" else MISSION_STATE_NOT_STARTED

    def on_set_mode(self, mode: str, now: float) -> bool:
        if mode not in PLANE_MODES:
            return False
        self.events.append(Event(now, "mode", mode))
        if mode == "LOITER" and self.mode != "LOITER":
            self._loiter_center = None
        self.mode = mode
        if mode == "AUTO" and self.mission and self.state != MISSION_STATE_COMPLETE:
            self.state = MISSION_STATE_ACTIVE
        return True

    def on_arm(self, arm: bool, force: bool, now: float) -> int:
        self.events.append(Event(now, "arm", arm))
        self.armed = arm
        return MAV_RESULT_ACCEPTED

    def on_mission_start(self, first: int, last: int, now: float) -> int:
        if self.require_armed_for_start and not self.armed:
            return MAV_RESULT_DENIED
        self.events.append(Event(now, "start", first))
        self.current = first if 0 < first < len(self.mission) else self._first_item()
        self.mode = "AUTO"
        self.state = MISSION_STATE_ACTIVE
        self._loiter_until = None
        return MAV_RESULT_ACCEPTED

    def on_set_current(self, seq: int, now: float) -> bool:
        self.events.append(Event(now, "current", seq))
        self.current = seq
        self._loiter_until = None
        if self.state == MISSION_STATE_COMPLETE:
            self.state = MISSION_STATE_ACTIVE if self.mode == "AUTO" else MISSION_STATE_NOT_STARTED
        return True

    def first_event(self, kind: str) -> Event | None:
        return next((e for e in self.events if e.kind == kind), None)

    # -- motion ----------------------------------------------------------------------------------
    def _move(self, dn: float, de: float) -> None:
        self.lat += math.degrees(dn / EARTH_RADIUS)
        self.lon += math.degrees(de / (EARTH_RADIUS * math.cos(math.radians(self.lat))))

    def _offset(self, lat: float, lon: float) -> tuple[float, float]:
        dn = math.radians(lat - self.lat) * EARTH_RADIUS
        de = math.radians(lon - self.lon) * EARTH_RADIUS * math.cos(math.radians(self.lat))
        return dn, de

    def _target_alt(self, item: MissionItem) -> float:
        return self.home[2] + item.z if item.frame in RELATIVE_FRAMES else item.z

    def _circle(self, dt: float) -> None:
        if self._loiter_center is None:
            r = self.loiter_radius
            side = self.course + math.pi / 2
            dlat = math.degrees(r * math.cos(side) / EARTH_RADIUS)
            dlon = math.degrees(r * math.sin(side) / (EARTH_RADIUS * math.cos(math.radians(self.lat))))
            self._loiter_center = (self.lat + dlat, self.lon + dlon)
        dn, de = self._offset(*self._loiter_center)
        # clockwise circle: fly perpendicular to the radius, pulled back to the radius
        dist = math.hypot(dn, de) or 1.0
        tangent = math.atan2(de, dn) - math.pi / 2
        pull = max(-1.0, min(1.0, (dist - self.loiter_radius) / self.loiter_radius))
        self.course = tangent + pull * math.pi / 4
        self._fly(dt, None)

    def _fly(self, dt: float, target_alt: float | None) -> None:
        self._vn = self.speed * math.cos(self.course)
        self._ve = self.speed * math.sin(self.course)
        self._move(self._vn * dt, self._ve * dt)
        self._vd = 0.0
        if target_alt is not None and dt > 0:
            step = max(-self.climb_rate * dt, min(self.climb_rate * dt, target_alt - self.alt))
            self.alt += step
            self._vd = -step / dt

    def step(self, now: float) -> None:
        """Advance the point to time `now` (the endpoint's clock)."""
        dt = 0.0 if self._last is None else max(0.0, now - self._last)
        self._last = now
        if not self.moving or dt == 0.0:
            return
        if self.mode != "AUTO" or not self.mission or self.state == MISSION_STATE_COMPLETE:
            self._circle(dt)
            return
        # skip DO items, applying speed changes
        while self.current < len(self.mission) and self.mission[self.current].command >= NAV_LIMIT:
            item = self.mission[self.current]
            if item.command == CMD_DO_CHANGE_SPEED and item.param2 > 0:
                self.speed = float(item.param2)
            self.current += 1
        if self.current >= len(self.mission):
            self.state = MISSION_STATE_COMPLETE
            self._loiter_center = None
            self._circle(dt)
            return
        item = self.mission[self.current]
        if item.command == CMD_NAV_LOITER_UNLIM or (item.command == CMD_NAV_LOITER_TIME
                                                    and self._loiter_until is not None):
            if self._loiter_until is not None and now >= self._loiter_until:
                self._advance(now)
            self._circle(dt)
            return
        dn, de = self._offset(item.lat, item.lon)
        dist = math.hypot(dn, de)
        radius = max(float(item.param2) if item.param2 > 0 else 5.0, self.speed * dt * 1.5, 2.0)
        if dist <= radius:
            if self.endpoint is not None:
                self.endpoint.item_reached(item.seq)
            self.events.append(Event(now, "reached", item.seq))
            if item.command == CMD_NAV_LOITER_TIME:
                self._loiter_until = now + max(0.0, float(item.param1))
                self._loiter_center = None
            else:
                self._advance(now)
            return
        self.course = math.atan2(de, dn)
        self._fly(dt, self._target_alt(item))

    def _advance(self, now: float) -> None:
        self._loiter_until = None
        self.current += 1
        if self.current >= len(self.mission):
            self.current = len(self.mission) - 1
            self.state = MISSION_STATE_COMPLETE


class StandaloneFleet:
    """Endpoints and their `PointVehicle`s serviced on one daemon thread in real time."""

    def __init__(self, endpoints: list[VehicleEndpoint], uav_ids: list[int] | None = None, *,
                 max_seconds: float = 120.0, period: float = 0.005) -> None:
        self.endpoints = list(endpoints)
        self.uav_ids = list(uav_ids) if uav_ids is not None else [ep.system_id for ep in self.endpoints]
        self.max_seconds = max_seconds
        self.period = period
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = 0.0
        self.error: BaseException | None = None

    @classmethod
    def create(cls, count: int | list[int], *, lat: float = 47.397742, lon: float = 8.545594,
               alt_amsl: float = 588.0, autopilot: int = MAV_AUTOPILOT_GENERIC, signing_key: Any = None,
               require_signing: bool = False, moving: bool = True, max_seconds: float = 120.0,
               item_timeout: float = 0.25, retries: int = 5, endpoint_kw: dict[str, Any] | None = None,
               **vehicle_kw: Any) -> StandaloneFleet:
        """`count` vehicles (or one per UAV id in a list), system id = UAV id, each on a free port.

        `endpoint_kw` goes to every `VehicleEndpoint` (e.g. `validate`, `legacy_requests`), the other
        keywords to every `PointVehicle`."""
        ids = list(range(1, count + 1)) if isinstance(count, int) else list(count)
        endpoints = []
        try:
            for k, uav in enumerate(ids):
                vehicle = PointVehicle(lat + 0.001 * k, lon, alt_amsl, home=(lat, lon, alt_amsl - 100.0),
                                       moving=moving, **vehicle_kw)
                endpoints.append(VehicleEndpoint(vehicle, uav, autopilot=autopilot, signing_key=signing_key,
                                                 require_signing=require_signing, item_timeout=item_timeout,
                                                 retries=retries, **(endpoint_kw or {})))
        except BaseException:
            for ep in endpoints:
                ep.close()
            raise
        return cls(endpoints, ids, max_seconds=max_seconds)

    @property
    def vehicles(self) -> list[PointVehicle]:
        return [ep.vehicle for ep in self.endpoints]  # type: ignore[misc]

    def endpoint(self, uav: int) -> VehicleEndpoint:
        return self.endpoints[self.uav_ids.index(uav)]

    def now(self) -> float:
        return time.monotonic() - self._t0

    def vehicles_toml(self) -> str:
        pairs = zip(self.uav_ids, self.endpoints, strict=True)
        return vehicles_toml([(uav, ep.connection, ep.system_id) for uav, ep in pairs])

    def start(self) -> StandaloneFleet:
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="standalone-fleet", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        socks = [ep.sock for ep in self.endpoints]
        deadline = self._t0 + self.max_seconds
        try:
            while not self._stop.is_set() and time.monotonic() < deadline:
                try:
                    select.select(socks, [], [], self.period)
                except (OSError, ValueError):
                    break
                with self.lock:
                    now = self.now()
                    for ep in self.endpoints:
                        step = getattr(ep.vehicle, "step", None)
                        if step is not None:
                            step(now)
                        ep.service(now)
        except BaseException as exc:  # surfaced to the test through .error
            self.error = exc
        finally:
            for ep in self.endpoints:
                ep.close()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        for ep in self.endpoints:
            ep.close()

    def __enter__(self) -> StandaloneFleet:
        if self._thread is None:
            self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
