"""The mission protocol client (ground station side) on pymavlink, and the vehicle sessions built on it.

`MavlinkLink` is one pymavlink connection (any `rendezvous.mav.links.Link`) that several vehicles may share:
a daemon reader thread routes every message by its source (system id, component id) to that
vehicle's `Channel`, drops messages addressed to another ground station, and sends our
HEARTBEAT (MAV_TYPE_GCS) once a second so that vehicles listening on UDP learn our address.

`MissionClient` runs the protocol on one channel:
- upload: MISSION_COUNT, then answers every MISSION_REQUEST_INT *and* the older MISSION_REQUEST
  (ArduPlane asks with that) with MISSION_ITEM_INT, in whatever order they come, repeated
  requests included, until MISSION_ACK. An unanswered item is re-sent at most
  `TransferTiming.item_resends` times in a row; then the client waits for the vehicle's own
  re-request (a vehicle such as MAVSDK's MissionRawServer restarts its timer on every item it
  receives, so endless re-sends of the item before the one it wants keep it from ever asking
  again). With each re-send goes the next item, unasked: when the vehicle's request was the
  message lost, it takes that item as its next one instead of waiting out its own timeout; a
  vehicle that wants the earlier item ignores it (the protocol drops out-of-sequence items).
  MAV_MISSION_INVALID_SEQUENCE is not fatal (ArduPilot reports an out-of-order item that way and
  goes on). A vehicle that gives up the transfer (MISSION_ACK
  MAV_MISSION_OPERATION_CANCELLED or MAV_MISSION_ERROR) or goes quiet after it started asking gets
  the whole transfer again from MISSION_COUNT, within `TransferTiming.restart_budget` seconds and
  `max_restarts` restarts (`TransferStats.restarts`); it keeps its old mission until a new one is
  complete. When every item was asked for and sent but no MISSION_ACK comes (a lost ACK: MAVSDK's
  server does not repeat it), `upload` returns with `TransferStats.unconfirmed` set: the
  download that verifies it tells (`rendezvous.mav.gcs.upload.upload_verified`). Any other error
  ACK is a refusal and fails the upload, named by its
  MAV_MISSION_RESULT. A stale MAV_MISSION_ACCEPTED (before the last item went out) is ignored.
- download: MISSION_REQUEST_LIST -> MISSION_COUNT, MISSION_REQUEST_INT for each item (accepts
  MISSION_ITEM_INT or MISSION_ITEM), MISSION_ACK at the end; a download the vehicle stops
  answering halfway is started again. When an item's requests go unanswered for a third of the
  item budget, the earlier items are asked for again, from the one before back (at most
  `DOWNLOAD_WALK_BACK`), then forward: MAVSDK's server answers only the request for the item
  after the last one it sent, so a delayed duplicate of an earlier request sets it back.
- clear: MISSION_CLEAR_ALL -> MISSION_ACK; set current: MAV_CMD_DO_SET_MISSION_CURRENT, or the
  MISSION_SET_CURRENT message if the command is unsupported.
- commands: COMMAND_LONG with retries (confirmation counted up) until COMMAND_ACK; only stale
  acks of the same command are dropped first (others belong to whoever else commands the vehicle).
Timeouts and retries: `rendezvous.mav.gcs.transfer.TransferTiming` (the specification's, with adaptive early
re-sends). Discovery: `wait_heartbeat` with a timeout, filtered on system id.

`PymavlinkSession` is one vehicle for `rendezvous.mav.gcs.upload` (connect, upload, download, clear, arm,
start).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import Any

from rendezvous.mav.dialect import (
    ARDUPILOT,
    MAV_AUTOPILOT_INVALID,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MISSION_CURRENT,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_MISSION_START,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_ERROR,
    MAV_MISSION_INVALID_SEQUENCE,
    MAV_MISSION_OPERATION_CANCELLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_IN_PROGRESS,
    MAV_RESULT_UNSUPPORTED,
    MAV_STATE_ACTIVE,
    MAV_TYPE_GCS,
    MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    MAVLINK_MSG_ID_HEARTBEAT,
    MAVLINK_MSG_ID_HOME_POSITION,
    PLANE_MODE_AUTO,
    autopilot,
)
from rendezvous.mav.gcs.transfer import (
    CommandError,
    DiscoveryError,
    MissionNack,
    MissionTimeout,
    TransferTiming,
    VehicleInfo,
)
from rendezvous.mav.links import Link, mavlink_module, open_mavlink
from rendezvous.mav.missions.items import MissionItem
from rendezvous.mav.wire import (
    command_name,
    command_result_name,
    item_from_msg,
    item_int_msg,
    mission_result_name,
    mission_type_name,
)

NOT_FATAL = (MAV_MISSION_INVALID_SEQUENCE, MAV_MISSION_OPERATION_CANCELLED)
# error ACKs of a vehicle giving up a transfer rather than refusing the mission: start it again
RESTARTABLE = (MAV_MISSION_OPERATION_CANCELLED, MAV_MISSION_ERROR)

PROTOCOL_TYPES = frozenset({"MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ITEM", "MISSION_ITEM_INT",
                            "MISSION_COUNT", "MISSION_ACK", "COMMAND_ACK", "MISSION_ITEM_REACHED",
                            "PARAM_VALUE"})
UPLOAD_REPLIES = frozenset({"MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"})
GCS_HEARTBEAT_PERIOD = 1.0
DOWNLOAD_WALK_BACK = 4  # earlier items asked for again when a download request goes unanswered
UNCONFIRMED = "unconfirmed"  # an upload whose every item was asked for and sent, without an ACK


class Channel:
    """Messages from one vehicle (system id, component id) on a shared link."""

    def __init__(self, link: MavlinkLink, system_id: int, component_id: int) -> None:
        self.link = link
        self.system_id = system_id
        self.component_id = component_id
        self._cond = threading.Condition()
        self._inbox: deque[Any] = deque(maxlen=4000)
        self.latest: dict[str, Any] = {}
        self.statustexts: deque[str] = deque(maxlen=20)
        self.heartbeat_at: float | None = None
        self.taps: list[Callable[[Any], None]] = []  # called with every message, in the reader thread

    def put(self, msg: Any) -> None:
        kind = msg.get_type()
        with self._cond:
            self.latest[kind] = msg
            if kind == "HEARTBEAT":
                self.heartbeat_at = time.monotonic()
            elif kind == "STATUSTEXT":
                self.statustexts.append(str(msg.text))
            if kind in PROTOCOL_TYPES:
                self._inbox.append(msg)
            self._cond.notify_all()
        for tap in self.taps:
            tap(msg)

    def recv(self, types: frozenset[str] | set[str], timeout: float,
             match: Callable[[Any], bool] | None = None) -> Any:
        """The oldest queued message of one of `types` (and satisfying `match`), waiting up to `timeout`."""
        deadline = time.monotonic() + max(timeout, 0.0)
        with self._cond:
            while True:
                for i, msg in enumerate(self._inbox):
                    if msg.get_type() in types and (match is None or match(msg)):
                        del self._inbox[i]
                        return msg
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._cond.wait(remaining)

    def wait_for(self, predicate: Callable[[], bool], timeout: float) -> bool:
        with self._cond:
            return self._cond.wait_for(predicate, timeout)

    def clear(self, types: frozenset[str] | set[str] | None = None,
              match: Callable[[Any], bool] | None = None) -> None:
        """Drop the queued messages of `types` (all: None) that satisfy `match` (all: None)."""
        with self._cond:
            if types is None and match is None:
                self._inbox.clear()
            else:
                kept = [m for m in self._inbox
                        if not ((types is None or m.get_type() in types) and (match is None or match(m)))]
                self._inbox.clear()
                self._inbox.extend(kept)

    def send(self, msg: Any) -> None:
        self.link.send(msg)


class MavlinkLink:
    """One pymavlink connection shared by the vehicles on it (see the module docstring)."""

    def __init__(self, link: Link, *, source_system: int = 255, source_component: int = 190,
                 signing: Any = None, heartbeat: bool = True) -> None:
        self.link = link
        self.source_system = source_system
        self.source_component = source_component
        self.signing = signing
        self.heartbeat = heartbeat
        self.conn: Any = None
        self._channels: dict[tuple[int, int], Channel] = {}
        self._seen: dict[int, int] = {}  # system id -> MAV_AUTOPILOT from its heartbeats
        self._send_lock = threading.Lock()
        self._open_lock = threading.Lock()
        self._ml = mavlink_module()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_heartbeat = 0.0
        self.bad_data = 0
        self.error: str | None = None

    def open(self) -> MavlinkLink:
        """Open the connection and start the reader (idempotent, safe from several threads)."""
        with self._open_lock:
            if self.conn is not None:
                return self
            conn = open_mavlink(self.link, self.source_system, self.source_component)
            if self.signing is not None:
                from rendezvous.mav.signing import configure_signing

                configure_signing(conn.mav, self.signing, require=True, link_id=0)
            self.conn = conn
            self.send_heartbeat()
            self._thread = threading.Thread(target=self._run, name=f"mavlink {self.link}", daemon=True)
            self._thread.start()
        return self

    def channel(self, system_id: int, component_id: int = 1) -> Channel:
        key = (system_id, component_id)
        if key not in self._channels:
            self._channels[key] = Channel(self, system_id, component_id)
        return self._channels[key]

    @property
    def systems_seen(self) -> dict[int, int]:
        return dict(self._seen)

    @property
    def signing_rejects(self) -> int:
        if self.conn is None or self.signing is None:
            return 0
        return int(self.conn.mav.signing.reject_count + self.conn.mav.signing.badsig_count)

    def send(self, msg: Any) -> None:
        if self.conn is None:
            raise RuntimeError(f"link {self.link} is not open")
        with self._send_lock:
            self.conn.mav.send(msg)

    def send_heartbeat(self) -> None:
        if not self.heartbeat:
            return
        self._last_heartbeat = time.monotonic()
        try:
            self.send(self._ml.MAVLink_heartbeat_message(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0,
                                                           MAV_STATE_ACTIVE, 3))
        except OSError:
            pass

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.05)
            except Exception as exc:  # a broken link: remember why, keep the thread alive until closed
                self.error = f"{type(exc).__name__}: {exc}"
                self._stop.wait(0.2)
                msg = None
            if time.monotonic() - self._last_heartbeat >= GCS_HEARTBEAT_PERIOD:
                self.send_heartbeat()
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "BAD_DATA":
                self.bad_data += 1
                continue
            target = getattr(msg, "target_system", None)
            if target not in (None, 0, self.source_system):
                continue  # addressed to another ground station on the same link
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            if kind == "HEARTBEAT" and msg.autopilot != MAV_AUTOPILOT_INVALID:
                self._seen[src[0]] = int(msg.autopilot)
            channel = self._channels.get(src)
            if channel is not None:
                channel.put(msg)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread.is_alive():  # open() may have been cut short
            self._thread.join(timeout=2.0)
        if self.conn is not None:
            try:
                self.conn.close()
            except OSError:
                pass

    def __enter__(self) -> MavlinkLink:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class TransferStats:
    messages_sent: int = 0
    resends: int = 0
    duplicates_ignored: int = 0
    cancelled: int = 0  # MAV_MISSION_OPERATION_CANCELLED received during an upload
    restarts: int = 0  # uploads started again from MISSION_COUNT after the vehicle gave up
    sent_ahead: int = 0  # items sent before their request, when a request seemed lost
    unconfirmed: int = 0  # every item sent, no MISSION_ACK heard: only a download can tell
    walked_back: int = 0  # downloads that asked for earlier items again to get the vehicle going
    seconds: float = 0.0


class _Stalled(MissionTimeout):
    """A download the vehicle stopped answering after it had said how many items it holds."""


class MissionClient:
    """Mission protocol client for one vehicle channel (see the module docstring)."""

    def __init__(self, channel: Channel, timing: TransferTiming | None = None, label: str | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.ch = channel
        self.timing = timing or TransferTiming()
        self.label = label or f"system {channel.system_id}"
        self.clock = clock
        self.srtt: float | None = None
        self.rttvar = 0.0
        self.stats = TransferStats()
        self._ml = mavlink_module()

    # -- timing ----------------------------------------------------------------------------------
    def _rto(self, spec: float, floor: float | None = None) -> float:
        low = self.timing.min_timeout if floor is None else floor
        if not self.timing.adaptive:
            return spec
        if self.srtt is None:  # no round trip measured yet: the item timeout, re-sending is harmless
            return min(spec, max(low, self.timing.item_timeout))
        return min(spec, max(low, self.srtt + 4.0 * self.rttvar))

    def _sample(self, rtt: float) -> None:
        if self.srtt is None:
            self.srtt, self.rttvar = rtt, rtt / 2
        else:
            self.rttvar = 0.75 * self.rttvar + 0.25 * abs(self.srtt - rtt)
            self.srtt = 0.875 * self.srtt + 0.125 * rtt

    def _send(self, msg: Any) -> None:
        self.ch.send(msg)
        self.stats.messages_sent += 1

    def _targets(self) -> tuple[int, int]:
        return self.ch.system_id, self.ch.component_id

    def _nack(self, what: str, mission_type: int, result: int) -> MissionNack:
        name = mission_result_name(result)
        return MissionNack(f"{self.label}: {what} of the {mission_type_name(mission_type)} refused by the "
                           f"vehicle: {name}", result, name)

    def _silence(self, what: str, waited: float, hint: str = "") -> MissionTimeout:
        extra = ""
        if self.stats.cancelled:
            extra += "; the vehicle cancelled the transfer (MAV_MISSION_OPERATION_CANCELLED)"
        if self.ch.link.signing_rejects:
            extra += f"; {self.ch.link.signing_rejects} messages from the link failed the signature check"
        return MissionTimeout(f"{self.label}: {what}: no answer for {waited:.1f} s "
                              f"({self.timing.retries} retries){hint}{extra}")

    # -- upload ----------------------------------------------------------------------------------
    def upload(self, items: list[MissionItem], mission_type: int = 0,
               progress: Callable[[int, int], None] | None = None) -> TransferStats:
        """Upload `items` as the list of `mission_type`; returns when the vehicle has ACKed it.

        A transfer the vehicle abandons (an error MISSION_ACK that is not a refusal, or silence
        after it started asking) is started again from MISSION_COUNT, within
        `TransferTiming.restart_budget` seconds in all; `TransferStats.restarts` counts them. A
        refusal (`MissionNack`) or a vehicle that never asks (`MissionTimeout`) ends it at once.
        """
        items = [replace(it, seq=i, mission_type=mission_type) for i, it in enumerate(items)]
        t_start = self.clock()
        deadline = t_start + self.timing.restart_budget
        before = replace(self.stats)
        restarts = 0
        last_why = ""
        while True:
            try:
                why = self._upload_once(items, mission_type, progress, deadline, restarted=restarts > 0)
            except MissionTimeout as exc:
                if restarts == 0:
                    raise
                then = str(exc).removeprefix(f"{self.label}: ")
                raise MissionTimeout(f"{self.label}: {last_why}; then {then}") from None
            if why is UNCONFIRMED:
                self.stats.unconfirmed += 1
                why = None
            if why is None:
                self.stats.seconds = self.clock() - t_start
                return TransferStats(**{f.name: getattr(self.stats, f.name) - getattr(before, f.name)
                                        for f in fields(TransferStats) if f.name != "seconds"},
                                     seconds=self.stats.seconds)
            if self.clock() >= deadline or restarts >= self.timing.max_restarts:
                raise MissionTimeout(f"{self.label}: {why}; gave up after {restarts} restarts in "
                                     f"{self.clock() - t_start:.1f} s")
            restarts += 1
            self.stats.restarts += 1
            last_why = why

    def _upload_once(self, items: list[MissionItem], mission_type: int,
                     progress: Callable[[int, int], None] | None, deadline: float,
                     restarted: bool = False) -> str | None:
        """One transfer from MISSION_COUNT to MISSION_ACK: None when accepted, else why it must be
        started again. Raises `MissionNack` on a refusal, `MissionTimeout` when no item is asked for
        (within the item budget when `restarted`: the vehicle was answering a moment ago)."""
        n = len(items)
        sysid, compid = self._targets()
        self.ch.clear(UPLOAD_REPLIES)
        count_msg = self._ml.MAVLink_mission_count_message(sysid, compid, n, mission_type)
        self._send(count_msg)
        now = self.clock()
        last_sent = last_activity = now
        sent_at: dict[int, float] = {-1: now}
        sent_n: dict[int, int] = {-1: 1}
        last_item = -1
        highest = -1
        resent_in_a_row = 0

        def ours(m: Any) -> bool:
            return int(getattr(m, "mission_type", 0)) == mission_type

        name = mission_type_name(mission_type)
        while True:
            started = highest >= 0
            budget = self.timing.item_budget if started or restarted else self.timing.budget
            # MISSION_COUNT is re-sent no faster than once per item timeout: a vehicle finishing an
            # earlier transfer (after a restart) ignores it, and a flood would keep it from timing out
            rto = (self._rto(self.timing.item_timeout) if started else
                   self._rto(self.timing.timeout, floor=self.timing.item_timeout))
            quiet = started and resent_in_a_row >= self.timing.item_resends
            next_send = last_activity + budget if quiet else last_sent + rto
            wait = min(next_send, last_activity + budget, max(deadline, now + 0.01)) - self.clock()
            msg = self.ch.recv(UPLOAD_REPLIES, wait, ours)
            now = self.clock()
            if msg is None:
                if now - last_activity >= budget or (started and now >= deadline):
                    if not started:
                        what = ("no MISSION_REQUEST after the restart" if restarted else
                                f"upload of the {name} ({n} items), no MISSION_REQUEST")
                        raise self._silence(what, now - last_activity)
                    if highest == n - 1 and last_item == n - 1:
                        return UNCONFIRMED  # every item went out; the ACK may be what was lost
                    return (f"upload of the {name} ({n} items), stalled after item {highest}: no answer "
                            f"for {now - last_activity:.1f} s")
                if quiet:
                    continue  # the vehicle's own re-request is due: re-sending would delay it
                if now - last_sent >= rto:
                    self.stats.resends += 1
                    if last_item < 0:
                        self._send(count_msg)
                    else:
                        self._send(item_int_msg(items[last_item], sysid, compid, mission_type))
                        resent_in_a_row += 1
                        ahead = last_item + 1
                        if ahead == highest + 1 and ahead < n:
                            # the item the vehicle asks for next, in case its request was the one
                            # lost: it takes it when it is its next, else ignores it
                            self._send(item_int_msg(items[ahead], sysid, compid, mission_type))
                            self.stats.sent_ahead += 1
                    sent_n[last_item] = sent_n.get(last_item, 0) + 1
                    sent_at[last_item] = now
                    last_sent = now
                continue
            kind = msg.get_type()
            if kind == "MISSION_ACK":
                if msg.type == MAV_MISSION_ACCEPTED:
                    if n == 0 or highest == n - 1:
                        if progress is not None:
                            progress(n, n)
                        return None
                    continue  # stale
                if msg.type == MAV_MISSION_INVALID_SEQUENCE:
                    continue  # ArduPilot's word for an item out of order: it asks again
                if msg.type in RESTARTABLE:
                    self.stats.cancelled += int(msg.type == MAV_MISSION_OPERATION_CANCELLED)
                    if not started and msg.type == MAV_MISSION_OPERATION_CANCELLED:
                        continue  # the end of an earlier transfer, not of this one
                    return (f"upload of the {name} ({n} items): the vehicle gave up after item {highest} "
                            f"({mission_result_name(int(msg.type))})")
                raise self._nack("upload", mission_type, int(msg.type))
            seq = int(msg.seq)
            if not 0 <= seq < n:
                continue
            last_activity = now
            resent_in_a_row = 0
            if seq > highest:
                prev = seq - 1
                if sent_n.get(prev) == 1 and prev in sent_at:  # Karn: no sample from re-sent messages
                    self._sample(now - sent_at[prev])
            elif seq in sent_at and now - sent_at[seq] < rto / 2:
                self.stats.duplicates_ignored += 1
                continue  # answered a moment ago: a duplicate or a crossing re-request
            self._send(item_int_msg(items[seq], sysid, compid, mission_type))
            sent_at[seq] = now
            sent_n[seq] = sent_n.get(seq, 0) + 1
            last_item = seq
            last_sent = now
            if seq > highest:
                highest = seq
                if progress is not None:
                    progress(seq, n)

    # -- download --------------------------------------------------------------------------------
    def _request(self, make: Callable[[], Any], types: frozenset[str], match: Callable[[Any], bool],
                 spec: float, what: str, mission_type: int, budget: float | None = None) -> Any:
        """Send, wait for a matching answer, re-send on timeout (for `budget` s, default the
        specification's). An error MISSION_ACK of this mission type raises `MissionNack` unless
        MISSION_ACK is what is asked for."""
        want_ack = "MISSION_ACK" in types
        budget = spec * (self.timing.retries + 1) if budget is None else budget

        def accept(m: Any) -> bool:
            if m.get_type() == "MISSION_ACK":
                # a cancel is the vehicle giving up an earlier upload of ours: stale here
                return (int(getattr(m, "mission_type", 0)) == mission_type
                        and int(m.type) != MAV_MISSION_OPERATION_CANCELLED)
            return match(m)

        msg_out = make()
        self._send(msg_out)
        first = last_sent = self.clock()
        resent = False
        while True:
            rto = self._rto(spec)
            wait = min(last_sent + rto, first + budget) - self.clock()
            msg = self.ch.recv(types | {"MISSION_ACK"}, wait, accept)
            now = self.clock()
            if msg is None:
                if now - first >= budget:
                    raise self._silence(what, now - first)
                self._send(msg_out)
                self.stats.resends += 1
                resent = True
                last_sent = now
                continue
            if msg.get_type() == "MISSION_ACK" and not want_ack:
                if msg.type in (MAV_MISSION_ACCEPTED, *NOT_FATAL):
                    continue  # stale, not an answer to this request
                raise self._nack(what.split(":")[0], mission_type, int(msg.type))
            if not resent:
                self._sample(now - first)
            return msg

    def download(self, mission_type: int = 0,
                 progress: Callable[[int, int], None] | None = None) -> list[MissionItem]:
        """The list of `mission_type` the vehicle holds. A download that stalls after MISSION_COUNT
        (a vehicle abandoning it) is started again from MISSION_REQUEST_LIST, within
        `TransferTiming.restart_budget` and `max_restarts` (`TransferStats.restarts`)."""
        t_start = self.clock()
        deadline = t_start + self.timing.restart_budget
        restarts = 0
        while True:
            try:
                items = self._download_once(mission_type, progress)
            except _Stalled as exc:
                if self.clock() >= deadline or restarts >= self.timing.max_restarts:
                    raise MissionTimeout(f"{exc}; gave up after {restarts} restarts in "
                                         f"{self.clock() - t_start:.1f} s") from None
                restarts += 1
                self.stats.restarts += 1
                continue
            self.stats.seconds = self.clock() - t_start
            return items

    def _download_once(self, mission_type: int, progress: Callable[[int, int], None] | None
                       ) -> list[MissionItem]:
        sysid, compid = self._targets()
        ml = self._ml
        self.ch.clear(frozenset({"MISSION_COUNT", "MISSION_ITEM", "MISSION_ITEM_INT", "MISSION_ACK"}))
        name = mission_type_name(mission_type)
        count_msg = self._request(
            lambda: ml.MAVLink_mission_request_list_message(sysid, compid, mission_type),
            frozenset({"MISSION_COUNT"}), lambda m: int(getattr(m, "mission_type", 0)) == mission_type,
            self.timing.timeout, f"download of the {name}: no MISSION_COUNT", mission_type)
        count = int(count_msg.count)
        items: list[MissionItem] = []

        def ask(seq: int, budget: float | None = None) -> Any:
            return self._request(
                lambda: ml.MAVLink_mission_request_int_message(sysid, compid, seq, mission_type),
                frozenset({"MISSION_ITEM_INT", "MISSION_ITEM"}),
                lambda m: int(m.seq) == seq and int(getattr(m, "mission_type", 0)) == mission_type,
                self.timing.item_timeout, f"download of the {name}: item {seq} of {count}", mission_type,
                budget)

        short = self.timing.item_budget / 3
        for seq in range(count):
            try:
                msg = ask(seq, short if seq > 0 else None)
            except MissionTimeout:
                msg = self._walk_back(ask, seq, short)
            items.append(item_from_msg(msg))
            if progress is not None:
                progress(seq + 1, count)
        self._send(ml.MAVLink_mission_ack_message(sysid, compid, MAV_MISSION_ACCEPTED, mission_type))
        return items

    def _walk_back(self, ask: Callable[..., Any], seq: int, short: float) -> Any:
        """Item `seq` after its requests went unanswered. A vehicle that answers only the request
        for the item after the last one it sent (MAVSDK's server) is set back by a delayed
        duplicate of an earlier request: ask for the earlier items, from seq - 1 back, until one is
        answered, then forward again to `seq`. `_Stalled` when none is."""
        for back in range(seq - 1, max(seq - 1 - DOWNLOAD_WALK_BACK, -1), -1):
            try:
                ask(back, short)
            except MissionTimeout:
                continue
            self.stats.walked_back += 1
            try:
                for forward in range(back + 1, seq):
                    ask(forward, short)
                return ask(seq)
            except MissionTimeout as exc:
                raise _Stalled(str(exc)) from None
        try:
            return ask(seq)
        except MissionTimeout as exc:
            raise _Stalled(str(exc)) from None

    def clear(self, mission_type: int = 0) -> None:
        sysid, compid = self._targets()
        ml = self._ml
        self.ch.clear(frozenset({"MISSION_ACK"}))
        ack = self._request(lambda: ml.MAVLink_mission_clear_all_message(sysid, compid, mission_type),
                            frozenset({"MISSION_ACK"}), lambda m: True, self.timing.timeout,
                            f"clear of the {mission_type_name(mission_type)}", mission_type)
        if ack.type != MAV_MISSION_ACCEPTED:
            raise self._nack("clear", mission_type, int(ack.type))

    # -- commands --------------------------------------------------------------------------------
    def command(self, command: int, *params: float, timeout: float | None = None) -> int:
        """COMMAND_LONG with retries until its COMMAND_ACK; returns the MAV_RESULT."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        sysid, compid = self._targets()
        spec = self.timing.timeout if timeout is None else timeout
        budget = spec * (self.timing.retries + 1)
        # stale acks of this command only: another sender's (the supervisor's DO_CHANGE_SPEED on
        # the same vehicle) are theirs to count
        self.ch.clear(frozenset({"COMMAND_ACK"}), lambda m: int(m.command) == command)
        confirmation = 0
        first = last_sent = self.clock()
        self._send(self._ml.MAVLink_command_long_message(sysid, compid, command, confirmation, *p))
        while True:
            rto = self._rto(spec, floor=0.1)
            wait = min(last_sent + rto, first + budget) - self.clock()
            ack = self.ch.recv(frozenset({"COMMAND_ACK"}), wait, lambda m: int(m.command) == command)
            now = self.clock()
            if ack is None:
                if now - first >= budget:
                    raise CommandError(f"{self.label}: no COMMAND_ACK for {command_name(command)} after "
                                       f"{now - first:.1f} s ({self.timing.retries} retries)", command, None)
                confirmation = min(confirmation + 1, 255)
                self._send(self._ml.MAVLink_command_long_message(sysid, compid, command, confirmation, *p))
                self.stats.resends += 1
                last_sent = now
                continue
            if int(ack.result) == MAV_RESULT_IN_PROGRESS:
                first = last_sent = now  # keep waiting for the final result
                continue
            return int(ack.result)

    def set_current(self, seq: int) -> None:
        result = self.command(MAV_CMD_DO_SET_MISSION_CURRENT, seq)
        if result == MAV_RESULT_ACCEPTED:
            return
        if result != MAV_RESULT_UNSUPPORTED:
            raise CommandError(f"{self.label}: set current item {seq}: {command_result_name(result)}",
                               MAV_CMD_DO_SET_MISSION_CURRENT, result)
        sysid, compid = self._targets()
        self._send(self._ml.MAVLink_mission_set_current_message(sysid, compid, seq))
        ok = self.ch.wait_for(lambda: getattr(self.ch.latest.get("MISSION_CURRENT"), "seq", None) == seq,
                              self.timing.budget)
        if not ok:
            raise MissionTimeout(f"{self.label}: set current item {seq}: MISSION_CURRENT never showed it")


def wait_heartbeat(channel: Channel, timeout: float, label: str | None = None) -> VehicleInfo:
    """The vehicle's HEARTBEAT, waiting up to `timeout` s; `DiscoveryError` naming what was seen."""
    deadline = time.monotonic() + timeout
    ok = False
    while True:
        remaining = deadline - time.monotonic()
        ok = channel.wait_for(lambda: "HEARTBEAT" in channel.latest, min(0.25, max(remaining, 0.0)))
        if ok or remaining <= 0.25:
            break
        channel.link.send_heartbeat()  # a vehicle on udpin learns our address from it
        # and ask for its HEARTBEAT rather than wait for the next one (MAV_CMD_REQUEST_MESSAGE 0)
        channel.send(mavlink_module().MAVLink_command_long_message(channel.system_id, channel.component_id,
                                                                   MAV_CMD_REQUEST_MESSAGE, 0,
                                                                   MAVLINK_MSG_ID_HEARTBEAT, 0, 0, 0, 0,
                                                                   0, 0))
    if not ok:
        seen = channel.link.systems_seen
        others = ", ".join(str(s) for s in sorted(seen)) if seen else "none"
        extra = ""
        if channel.link.signing is not None and channel.link.signing_rejects:
            extra = (f"; {channel.link.signing_rejects} messages failed the signature check "
                     "(is the vehicle using the same key?)")
        elif channel.link.error:
            extra = f"; link error: {channel.link.error}"
        raise DiscoveryError(f"{label or f'system {channel.system_id}'}: no HEARTBEAT from system "
                             f"{channel.system_id} component {channel.component_id} on {channel.link.link} "
                             f"within {timeout:g} s (systems heard on this link: {others}){extra}")
    hb = channel.latest["HEARTBEAT"]
    return VehicleInfo(system_id=channel.system_id, component_id=channel.component_id,
                       autopilot=int(hb.autopilot), vehicle_type=int(hb.type), base_mode=int(hb.base_mode),
                       custom_mode=int(hb.custom_mode), armed=bool(hb.base_mode & MAV_MODE_FLAG_SAFETY_ARMED))


class PymavlinkSession:
    """One vehicle through the pymavlink client, on a (possibly shared) `MavlinkLink`."""

    def __init__(self, link: MavlinkLink, system_id: int, component_id: int = 1, label: str | None = None,
                 timing: TransferTiming | None = None) -> None:
        self.link = link
        self.label = label or f"system {system_id} on {link.link}"
        self.channel = link.channel(system_id, component_id)
        self.client = MissionClient(self.channel, timing, self.label)

    def connect(self, timeout: float) -> VehicleInfo:
        self.link.open()
        return wait_heartbeat(self.channel, timeout, self.label)

    def upload(self, items: list[MissionItem], mission_type: int = 0,
               progress: Callable[[int, int], None] | None = None) -> TransferStats:
        return self.client.upload(items, mission_type, progress)

    def download(self, mission_type: int = 0,
                 progress: Callable[[int, int], None] | None = None) -> list[MissionItem]:
        return self.client.download(mission_type, progress)

    def clear(self, mission_type: int = 0) -> None:
        self.client.clear(mission_type)

    def set_current(self, seq: int) -> None:
        self.client.set_current(seq)

    def home(self, timeout: float = 1.5) -> tuple[float, float, float] | None:
        """The vehicle's home (lat, lon deg, alt AMSL m) from HOME_POSITION, requested if not seen."""
        if "HOME_POSITION" not in self.channel.latest:
            try:
                self.client.command(MAV_CMD_REQUEST_MESSAGE, MAVLINK_MSG_ID_HOME_POSITION,
                                    timeout=timeout / 3)
            except CommandError:
                return None
            self.channel.wait_for(lambda: "HOME_POSITION" in self.channel.latest, timeout)
        hp = self.channel.latest.get("HOME_POSITION")
        if hp is None:
            return None
        return hp.latitude * 1e-7, hp.longitude * 1e-7, hp.altitude * 1e-3

    def position(self, timeout: float = 2.0) -> Any:
        """The vehicle's latest GLOBAL_POSITION_INT as a `rendezvous.mav.gcs.position.Fix`
        (requested if none has come), or None when it sends none within `timeout`."""
        from rendezvous.mav.gcs.position import fix_from_global_position

        if "GLOBAL_POSITION_INT" not in self.channel.latest:
            try:
                self.client.command(MAV_CMD_REQUEST_MESSAGE, MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                    timeout=timeout / 3)
            except CommandError:
                pass
            self.channel.wait_for(lambda: "GLOBAL_POSITION_INT" in self.channel.latest, timeout)
        msg = self.channel.latest.get("GLOBAL_POSITION_INT")
        return None if msg is None else fix_from_global_position(msg)

    def last_heard(self) -> float | None:
        """Seconds since the vehicle's last HEARTBEAT (None: never heard)."""
        at = self.channel.heartbeat_at
        return None if at is None else time.monotonic() - at

    def is_armed(self) -> bool:
        hb = self.channel.latest.get("HEARTBEAT")
        return bool(hb is not None and hb.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)

    def arm(self, timeout: float) -> None:
        """Arm, retrying refusals (ArduPlane refuses for a while after boot) until `timeout`."""
        deadline = time.monotonic() + timeout
        while True:
            result = self.client.command(MAV_CMD_COMPONENT_ARM_DISARM, 1)
            if result == MAV_RESULT_ACCEPTED:
                return
            if result == MAV_RESULT_UNSUPPORTED or time.monotonic() + 0.5 > deadline:
                text = f"; last message: {self.channel.statustexts[-1]!r}" if self.channel.statustexts else ""
                raise CommandError(f"{self.label}: arming refused: {command_result_name(result)}{text}",
                                   MAV_CMD_COMPONENT_ARM_DISARM, result)
            time.sleep(0.5)

    def start(self, name: str) -> int:
        """Switch to the mission now: AUTO mode on ArduPilot, MAV_CMD_MISSION_START otherwise."""
        if autopilot(name) is ARDUPILOT:  # DO_SET_MODE: base mode flag 1 (custom), custom mode AUTO
            return self.client.command(MAV_CMD_DO_SET_MODE, 1, PLANE_MODE_AUTO)
        return self.client.command(MAV_CMD_MISSION_START, 0, 0)

    def close(self) -> None:
        pass
