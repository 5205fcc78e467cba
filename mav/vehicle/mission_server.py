"""The vehicle side of the MAVLink mission protocol, as a transport-agnostic state machine.

No sockets and no wall clock inside: the owner passes every received pymavlink message to
`handle(msg, now)`, calls `tick(now)` regularly (timeouts and retries), and gives a `send(msg)`
callback through which the server emits its messages. `now` is whatever clock the owner runs on
(a simulated clock between simulation steps, or `time.monotonic()`), in seconds.

Handled (addressed to our system id, component id or 0), for mission, fence and rally types:
- upload: MISSION_COUNT -> MISSION_REQUEST_INT(0) -> MISSION_ITEM_INT (or the deprecated
  MISSION_ITEM) ... -> MISSION_ACK. The stored list of that type is replaced only when the last
  item has arrived (the old one is kept until then, and kept when the transfer fails). An item
  out of sequence is dropped and the expected one re-requested; a request not answered within
  `item_timeout` (default 250 ms, the specification's) is re-sent up to `retries` (5) times, then
  the transfer is cancelled (MISSION_ACK MAV_MISSION_OPERATION_CANCELLED). COUNT 0 clears. A new
  MISSION_COUNT from the same partner restarts; one from another partner while a transfer runs is
  answered MAV_MISSION_DENIED. If the final item arrives again after our ACK (the ACK was lost)
  the ACK is repeated. Items are checked by `validate` (frame and command family by default; an
  error ACK cancels the transfer). MISSION_ACK from the partner with an error cancels it.
- download: MISSION_REQUEST_LIST -> MISSION_COUNT; MISSION_REQUEST_INT -> MISSION_ITEM_INT and
  the older MISSION_REQUEST -> MISSION_ITEM (as the specification says); a download reads the
  list as it was at its MISSION_REQUEST_LIST even if an upload completes meanwhile.
- clear: MISSION_CLEAR_ALL (one type, or MAV_MISSION_TYPE_ALL) -> MISSION_ACK.

With `legacy_requests` the server asks for items with the older MISSION_REQUEST, as ArduPlane
does (to test ground stations against that behaviour). MISSION_ITEM answers carry the float
frames (GLOBAL_INT 5 -> GLOBAL 0, GLOBAL_RELATIVE_ALT_INT 6 -> 3, TERRAIN_ALT_INT 11 -> 10), as the
message defines them; MISSION_ITEM_INT answers the integer ones.

`prepare(mission_type, items) -> items` (optional) turns a complete upload into what is stored
(ArduPilot keeps its own home as mission item 0). `on_guided(item, now) -> MAV_MISSION_RESULT`
(optional) takes a MISSION_ITEM(_INT) with current = 2 that is not part of an upload: ArduPilot's
guided "fly to" target, answered with MISSION_ACK.

`on_change(mission_type, items, now)` is called whenever a stored list changes through the
protocol (a complete upload, a clear). Stored lists are `rendezvous.mav.missions.items.MissionItem` lists.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rendezvous.mav.links import mavlink_module
from rendezvous.mav.missions.items import (
    MISSION_TYPE_FENCE,
    MISSION_TYPE_MISSION,
    MISSION_TYPE_RALLY,
    MissionItem,
)
from rendezvous.mav.wire import item_float_msg, item_from_msg, item_int_msg

MAV_MISSION_ACCEPTED = mavlink2.MAV_MISSION_ACCEPTED
MAV_MISSION_ERROR = mavlink2.MAV_MISSION_ERROR
MAV_MISSION_UNSUPPORTED_FRAME = mavlink2.MAV_MISSION_UNSUPPORTED_FRAME
MAV_MISSION_UNSUPPORTED = mavlink2.MAV_MISSION_UNSUPPORTED
MAV_MISSION_NO_SPACE = mavlink2.MAV_MISSION_NO_SPACE
MAV_MISSION_INVALID = mavlink2.MAV_MISSION_INVALID
MAV_MISSION_INVALID_SEQUENCE = mavlink2.MAV_MISSION_INVALID_SEQUENCE
MAV_MISSION_DENIED = mavlink2.MAV_MISSION_DENIED
MAV_MISSION_OPERATION_CANCELLED = mavlink2.MAV_MISSION_OPERATION_CANCELLED
MISSION_TYPE_ALL = mavlink2.MAV_MISSION_TYPE_ALL

# global frames and MAV_FRAME_MISSION
MISSION_FRAMES = frozenset({mavlink2.MAV_FRAME_GLOBAL, mavlink2.MAV_FRAME_MISSION,
                            mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink2.MAV_FRAME_GLOBAL_INT,
                            mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                            mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})
# the MISSION_ITEM (float) frame of each integer frame
FLOAT_FRAMES = {mavlink2.MAV_FRAME_GLOBAL_INT: mavlink2.MAV_FRAME_GLOBAL,
                mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT}
FENCE_COMMANDS = frozenset({mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                            mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
                            mavlink2.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                            mavlink2.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION})
RALLY_COMMANDS = frozenset({mavlink2.MAV_CMD_NAV_RALLY_POINT})
GUIDED_CURRENT = 2  # MISSION_ITEM current = 2: a guided "fly to" target (ArduPilot)

HANDLED = frozenset({"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
                     "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL"})

Validator = Callable[[MissionItem, int], int]
ChangeHook = Callable[[int, list[MissionItem], float], None]
PrepareHook = Callable[[int, list[MissionItem]], list[MissionItem]]
GuidedHook = Callable[[MissionItem, float], int]


def default_validate(item: MissionItem, mission_type: int) -> int:
    """MAV_MISSION_RESULT for one received item: frames we can fly, commands of the right family."""
    if item.frame not in MISSION_FRAMES:
        return MAV_MISSION_UNSUPPORTED_FRAME
    if mission_type == MISSION_TYPE_FENCE and item.command not in FENCE_COMMANDS:
        return MAV_MISSION_UNSUPPORTED
    if mission_type == MISSION_TYPE_RALLY and item.command not in RALLY_COMMANDS:
        return MAV_MISSION_UNSUPPORTED
    if mission_type == MISSION_TYPE_MISSION and (item.command in FENCE_COMMANDS
                                                 or item.command in RALLY_COMMANDS):
        return MAV_MISSION_UNSUPPORTED
    return MAV_MISSION_ACCEPTED


@dataclass
class _Upload:
    mission_type: int
    count: int
    partner: tuple[int, int]
    items: list[MissionItem] = field(default_factory=list)
    last_request: float = 0.0
    retries: int = 0


@dataclass
class _Done:
    partner: tuple[int, int]
    count: int
    time: float


@dataclass
class ServerStats:
    uploads_started: int = 0
    uploads_accepted: int = 0
    uploads_failed: int = 0
    requests_sent: int = 0
    rerequests: int = 0
    items_received: int = 0
    out_of_sequence: int = 0
    items_sent: int = 0
    acks_repeated: int = 0


class MissionServer:
    """Vehicle-side mission protocol (see the module docstring)."""

    def __init__(self, system_id: int, component_id: int = 1,
                 send: Callable[[Any], None] | None = None, *,
                 item_timeout: float = 0.25, retries: int = 5, capacity: int = 2000,
                 mission_types: tuple[int, ...] = (MISSION_TYPE_MISSION, MISSION_TYPE_FENCE,
                                                   MISSION_TYPE_RALLY),
                 validate: Validator | None = None, on_change: ChangeHook | None = None,
                 rerequest_gap: float = 0.02, memory: float = 10.0, legacy_requests: bool = False,
                 prepare: PrepareHook | None = None, on_guided: GuidedHook | None = None) -> None:
        self.system_id = system_id
        self.component_id = component_id
        self.send: Callable[[Any], None] = send or (lambda msg: None)
        self.item_timeout = item_timeout
        self.retries = retries
        self.capacity = capacity
        self.mission_types = tuple(mission_types)
        self.validate = validate
        self.on_change = on_change
        self.rerequest_gap = rerequest_gap
        self.memory = memory
        self.legacy_requests = legacy_requests
        self.prepare = prepare
        self.on_guided = on_guided
        self.stats = ServerStats()
        self._ml = mavlink_module()
        self._stored: dict[int, list[MissionItem]] = {t: [] for t in self.mission_types}
        self._uploads: dict[int, _Upload] = {}
        self._done: dict[int, _Done] = {}
        self._downloads: dict[tuple[tuple[int, int], int], tuple[list[MissionItem], float]] = {}

    # -- stored lists --------------------------------------------------------------------------
    def items(self, mission_type: int = MISSION_TYPE_MISSION) -> list[MissionItem]:
        """The list of that type the vehicle holds now (a copy)."""
        return list(self._stored.get(mission_type, []))

    def load(self, items: list[MissionItem], mission_type: int = MISSION_TYPE_MISSION) -> None:
        """Set a stored list directly (e.g. a mission the vehicle boots with); no `on_change`."""
        if mission_type not in self._stored:
            raise ValueError(f"mission type {mission_type} is not served here")
        self._stored[mission_type] = [it.with_seq(i) for i, it in enumerate(items)]

    @property
    def busy(self) -> bool:
        """True while an upload is in progress."""
        return bool(self._uploads)

    # -- input -----------------------------------------------------------------------------------
    def handle(self, msg: Any, now: float) -> bool:
        """Process one received message; True if it was a mission protocol message for us."""
        kind = msg.get_type()
        if kind not in HANDLED:
            return False
        if getattr(msg, "target_system", None) != self.system_id:
            return False
        if msg.target_component not in (0, self.component_id):
            return False
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        mission_type = int(getattr(msg, "mission_type", 0))
        if kind == "MISSION_COUNT":
            self._on_count(int(msg.count), mission_type, partner, now)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._on_item(msg, mission_type, partner, now)
        elif kind == "MISSION_REQUEST_LIST":
            self._on_request_list(mission_type, partner, now)
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._on_request(int(msg.seq), mission_type, partner, now, legacy=kind == "MISSION_REQUEST")
        elif kind == "MISSION_ACK":
            self._on_ack(int(msg.type), mission_type, partner)
        elif kind == "MISSION_CLEAR_ALL":
            self._on_clear(mission_type, partner, now)
        return True

    def tick(self, now: float) -> None:
        """Re-send unanswered requests, cancel transfers whose retries are exhausted, forget old state."""
        for mission_type, up in list(self._uploads.items()):
            if now - up.last_request < self.item_timeout:
                continue
            if up.retries >= self.retries:
                del self._uploads[mission_type]
                self.stats.uploads_failed += 1
                self._ack(up.partner, MAV_MISSION_OPERATION_CANCELLED, mission_type)
            else:
                up.retries += 1
                self.stats.rerequests += 1
                self._request(up, now)
        for key, (_, t) in list(self._downloads.items()):
            if now - t > self.memory:
                del self._downloads[key]
        for mission_type, done in list(self._done.items()):
            if now - done.time > self.memory:
                del self._done[mission_type]

    # -- output helpers --------------------------------------------------------------------------
    def _ack(self, partner: tuple[int, int], result: int, mission_type: int) -> None:
        self.send(self._ml.MAVLink_mission_ack_message(partner[0], partner[1], result, mission_type))

    def _request(self, up: _Upload, now: float) -> None:
        seq = len(up.items)
        make = (self._ml.MAVLink_mission_request_message if self.legacy_requests
                else self._ml.MAVLink_mission_request_int_message)
        self.send(make(up.partner[0], up.partner[1], seq, up.mission_type))
        up.last_request = now
        self.stats.requests_sent += 1

    def _commit(self, mission_type: int, items: list[MissionItem], now: float) -> None:
        if self.prepare is not None and items:
            items = self.prepare(mission_type, list(items))
        self._stored[mission_type] = items
        if self.on_change is not None:
            self.on_change(mission_type, list(items), now)

    # -- upload ----------------------------------------------------------------------------------
    def _on_count(self, count: int, mission_type: int, partner: tuple[int, int], now: float) -> None:
        if mission_type not in self.mission_types:
            self._ack(partner, MAV_MISSION_UNSUPPORTED, mission_type)
            return
        active = self._uploads.get(mission_type)
        if active is not None and active.partner != partner:
            self._ack(partner, MAV_MISSION_DENIED, mission_type)
            return
        if count > self.capacity:
            self._uploads.pop(mission_type, None)
            self._ack(partner, MAV_MISSION_NO_SPACE, mission_type)
            return
        self._done.pop(mission_type, None)
        if count == 0:
            self._uploads.pop(mission_type, None)
            self._commit(mission_type, [], now)
            self._ack(partner, MAV_MISSION_ACCEPTED, mission_type)
            return
        up = _Upload(mission_type=mission_type, count=count, partner=partner)
        self._uploads[mission_type] = up
        self.stats.uploads_started += 1
        self._request(up, now)

    def _on_item(self, msg: Any, mission_type: int, partner: tuple[int, int], now: float) -> None:
        up = self._uploads.get(mission_type)
        seq = int(msg.seq)
        if (int(msg.current) == GUIDED_CURRENT and self.on_guided is not None
                and mission_type == MISSION_TYPE_MISSION and (up is None or up.partner != partner)):
            self._ack(partner, int(self.on_guided(item_from_msg(msg), now)), mission_type)
            return
        if up is None or up.partner != partner:
            done = self._done.get(mission_type)
            if done is not None and done.partner == partner and seq == done.count - 1:
                self.stats.acks_repeated += 1
                self._ack(partner, MAV_MISSION_ACCEPTED, mission_type)
            return
        if seq != len(up.items):
            self.stats.out_of_sequence += 1
            if now - up.last_request >= self.rerequest_gap:
                self._request(up, now)
            return
        item = item_from_msg(msg)
        item = replace(item, mission_type=mission_type)
        result = default_validate(item, mission_type)
        if result == MAV_MISSION_ACCEPTED and self.validate is not None:
            result = int(self.validate(item, mission_type))
        if result != MAV_MISSION_ACCEPTED:
            del self._uploads[mission_type]
            self.stats.uploads_failed += 1
            self._ack(partner, result, mission_type)
            return
        up.items.append(item)
        up.retries = 0
        self.stats.items_received += 1
        if len(up.items) < up.count:
            self._request(up, now)
            return
        del self._uploads[mission_type]
        self.stats.uploads_accepted += 1
        self._done[mission_type] = _Done(partner=partner, count=up.count, time=now)
        self._commit(mission_type, up.items, now)
        self._ack(partner, MAV_MISSION_ACCEPTED, mission_type)

    def _on_ack(self, result: int, mission_type: int, partner: tuple[int, int]) -> None:
        self._downloads.pop((partner, mission_type), None)
        up = self._uploads.get(mission_type)
        if up is not None and up.partner == partner and result != MAV_MISSION_ACCEPTED:
            del self._uploads[mission_type]  # the ground station cancelled its upload
            self.stats.uploads_failed += 1

    # -- download and clear ----------------------------------------------------------------------
    def _on_request_list(self, mission_type: int, partner: tuple[int, int], now: float) -> None:
        if mission_type not in self.mission_types:
            self._ack(partner, MAV_MISSION_UNSUPPORTED, mission_type)
            return
        snapshot = list(self._stored[mission_type])
        self._downloads[(partner, mission_type)] = (snapshot, now)
        self.send(self._ml.MAVLink_mission_count_message(partner[0], partner[1], len(snapshot),
                                                         mission_type))

    def _on_request(self, seq: int, mission_type: int, partner: tuple[int, int], now: float,
                    legacy: bool) -> None:
        if mission_type not in self.mission_types:
            self._ack(partner, MAV_MISSION_UNSUPPORTED, mission_type)
            return
        entry = self._downloads.get((partner, mission_type))
        items = entry[0] if entry is not None else self._stored[mission_type]
        if entry is not None:
            self._downloads[(partner, mission_type)] = (entry[0], now)
        if not 0 <= seq < len(items):
            self._ack(partner, MAV_MISSION_INVALID_SEQUENCE, mission_type)
            return
        item = items[seq]
        if legacy:
            item = replace(item, frame=FLOAT_FRAMES.get(item.frame, item.frame))
            self.send(item_float_msg(item, partner[0], partner[1], mission_type))
        else:
            self.send(item_int_msg(item, partner[0], partner[1], mission_type))
        self.stats.items_sent += 1

    def _on_clear(self, mission_type: int, partner: tuple[int, int], now: float) -> None:
        if mission_type == MISSION_TYPE_ALL:
            types = list(self.mission_types)
        elif mission_type in self.mission_types:
            types = [mission_type]
        else:
            self._ack(partner, MAV_MISSION_UNSUPPORTED, mission_type)
            return
        for t in types:
            if self._uploads.pop(t, None) is not None:
                self.stats.uploads_failed += 1
            self._done.pop(t, None)
            self._commit(t, [], now)
        self._ack(partner, MAV_MISSION_ACCEPTED, mission_type)
