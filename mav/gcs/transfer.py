"""What both upload backends (pymavlink, MAVSDK) share: errors, timing, and the session interface.

Timing follows the mission protocol specification: a message that needs an answer is re-sent
when the answer does not come, and the operation is given up after `retries` (5) re-sends:
1500 ms for MISSION_COUNT / MISSION_REQUEST_LIST / commands, 250 ms per mission item. With
`adaptive` on, the pymavlink client re-sends earlier than that, after twice the measured round
trip (never below `min_timeout`), but it still gives up only after the specification's budget
without any answer ((retries + 1) x the timeout), so a lossy but working link finishes quickly and
a dead one fails in bounded time. An upload the vehicle abandons halfway is started again
(`restart_budget`, `max_restarts`); the pymavlink client does this itself.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from rendezvous.mav.dialect import autopilot_of
from rendezvous.mav.missions.items import MissionItem


class MissionTransferError(RuntimeError):
    """A mission operation with a vehicle failed; `str()` says which vehicle, what and why."""


class MissionTimeout(MissionTransferError):
    """The vehicle stopped answering within the protocol's timeouts and retries."""


class MissionNack(MissionTransferError):
    """The vehicle refused: MISSION_ACK with an error, named by its MAV_MISSION_RESULT."""

    def __init__(self, message: str, result: int, name: str) -> None:
        super().__init__(message)
        self.result = result
        self.name = name


class VerifyError(MissionTransferError):
    """The mission downloaded after an upload differs from the one uploaded."""

    def __init__(self, message: str, differences: list[str]) -> None:
        super().__init__(message)
        self.differences = differences


class CommandError(RuntimeError):
    """A COMMAND_LONG was refused or not acknowledged."""

    def __init__(self, message: str, command: int, result: int | None) -> None:
        super().__init__(message)
        self.command = command
        self.result = result


class DiscoveryError(RuntimeError):
    """No HEARTBEAT from the vehicle within the discovery timeout."""


@dataclass(frozen=True)
class TransferTiming:
    timeout: float = 1.5  # s: MISSION_COUNT, MISSION_REQUEST_LIST, MISSION_CLEAR_ALL, commands
    item_timeout: float = 0.25  # s: each mission item
    retries: int = 5
    adaptive: bool = True
    min_timeout: float = 0.02  # s, the shortest adaptive re-send interval
    item_resends: int = 4  # re-sends of one unanswered item in a row before waiting for the vehicle
    restart_budget: float = 20.0  # s for an upload in all, restarts included
    max_restarts: int = 10  # restarts of an upload the vehicle gave up

    @property
    def budget(self) -> float:
        return self.timeout * (self.retries + 1)

    @property
    def item_budget(self) -> float:
        return self.item_timeout * (self.retries + 1)


@dataclass(frozen=True)
class VehicleInfo:
    """What the vehicle's HEARTBEAT says."""

    system_id: int
    component_id: int
    autopilot: int  # MAV_AUTOPILOT
    vehicle_type: int  # MAV_TYPE
    base_mode: int
    custom_mode: int
    armed: bool

    @property
    def autopilot_name(self) -> str:
        """'ardupilot', 'px4' or 'generic' from the HEARTBEAT's autopilot field."""
        return autopilot_of(self.autopilot).name


class VehicleSession(Protocol):
    """One vehicle reached through a backend (`rendezvous.mav.gcs.protocol.PymavlinkSession`,
    `rendezvous.mav.gcs.mavsdk_backend.MavsdkSession`)."""

    label: str

    def connect(self, timeout: float) -> VehicleInfo: ...

    def upload(self, items: list[MissionItem], mission_type: int = 0,
               progress: Callable[[int, int], None] | None = None) -> None: ...

    def download(self, mission_type: int = 0,
                 progress: Callable[[int, int], None] | None = None) -> list[MissionItem]: ...

    def clear(self, mission_type: int = 0) -> None: ...

    def set_current(self, seq: int) -> None: ...

    def is_armed(self) -> bool: ...

    def arm(self, timeout: float) -> None: ...

    def start(self, autopilot: str) -> int: ...

    def close(self) -> None: ...
