"""The vehicle-side mission protocol state machine, driven message by message with a fake clock.

Messages are real pymavlink messages, packed by a ground station's MAVLink object and parsed
back, so they carry their source system/component as on the wire. No sockets here: the
endpoint tests put the same server behind UDP.
"""

from __future__ import annotations

import pytest
from rendezvous.mav.links import mavlink_module
from rendezvous.mav.missions.items import MissionItem
from rendezvous.mav.vehicle.mission_server import (
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_DENIED,
    MAV_MISSION_INVALID_SEQUENCE,
    MAV_MISSION_NO_SPACE,
    MAV_MISSION_OPERATION_CANCELLED,
    MAV_MISSION_UNSUPPORTED,
    MAV_MISSION_UNSUPPORTED_FRAME,
    MissionServer,
)
from rendezvous.mav.wire import item_float_msg, item_int_msg

ml = mavlink_module()
SYS = 7


class Gcs:
    """A ground station's MAVLink encoder/decoder: builds messages as they arrive at the vehicle."""

    def __init__(self, sysid: int = 255, compid: int = 190) -> None:
        self.tx = ml.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.rx = ml.MAVLink(None)
        self.sysid, self.compid = sysid, compid

    def wire(self, msg):
        parsed = self.rx.parse_buffer(msg.pack(self.tx))
        assert parsed and len(parsed) == 1
        return parsed[0]

    def count(self, n, mission_type=0, target=SYS):
        return self.wire(ml.MAVLink_mission_count_message(target, 1, n, mission_type))

    def item(self, it, mission_type=None):
        return self.wire(item_int_msg(it, SYS, 1, mission_type))

    def request_list(self, mission_type=0):
        return self.wire(ml.MAVLink_mission_request_list_message(SYS, 1, mission_type))

    def request_int(self, seq, mission_type=0):
        return self.wire(ml.MAVLink_mission_request_int_message(SYS, 1, seq, mission_type))

    def request(self, seq, mission_type=0):
        return self.wire(ml.MAVLink_mission_request_message(SYS, 1, seq, mission_type))

    def ack(self, result=0, mission_type=0):
        return self.wire(ml.MAVLink_mission_ack_message(SYS, 1, result, mission_type))

    def clear(self, mission_type=0):
        return self.wire(ml.MAVLink_mission_clear_all_message(SYS, 1, mission_type))


def waypoints(n, mission_type=0, alt=100.0, shift=0):
    return [MissionItem(seq=i, frame=6, command=16, current=int(i == 0), param2=5.0,
                        x=473977420 + 1000 * i + shift, y=85455940 - 700 * i, z=alt + 0.25 * i,
                        mission_type=mission_type) for i in range(n)]


@pytest.fixture
def server():
    sent = []
    changes = []
    srv = MissionServer(SYS, 1, sent.append, on_change=lambda t, items, now: changes.append((t, items, now)))
    srv.sent, srv.changes = sent, changes
    return srv


def last(server, kind=None):
    msgs = [m for m in server.sent if kind is None or m.get_type() == kind]
    return msgs[-1] if msgs else None


def upload(server, gcs, items, mission_type=0, t0=0.0):
    assert server.handle(gcs.count(len(items), mission_type), t0)
    for k, it in enumerate(items):
        req = last(server)
        assert req.get_type() == "MISSION_REQUEST_INT" and req.seq == k and req.mission_type == mission_type
        assert (req.target_system, req.target_component) == (gcs.sysid, gcs.compid)
        server.handle(gcs.item(it, mission_type), t0 + 0.01 * (k + 1))
    return last(server)


def test_upload_then_download(server):
    gcs = Gcs()
    items = waypoints(5)
    ack = upload(server, gcs, items)
    assert ack.get_type() == "MISSION_ACK" and ack.type == MAV_MISSION_ACCEPTED
    assert server.items() == items
    assert len(server.changes) == 1 and server.changes[0][0] == 0 and server.changes[0][1] == items
    server.sent.clear()
    server.handle(gcs.request_list(), 1.0)
    assert last(server).get_type() == "MISSION_COUNT" and last(server).count == 5
    for k in range(5):
        server.handle(gcs.request_int(k), 1.0 + k)
        got = last(server)
        assert got.get_type() == "MISSION_ITEM_INT" and got.seq == k
        assert (got.x, got.y, got.command, got.frame) == (items[k].x, items[k].y, 16, 6)
    server.handle(gcs.ack(), 2.0)


def test_old_mission_kept_until_the_new_one_is_complete_and_after_a_timeout(server):
    gcs = Gcs()
    old = waypoints(3)
    upload(server, gcs, old)
    new = waypoints(6, shift=5)
    server.handle(gcs.count(6), 10.0)
    for k in range(3):
        server.handle(gcs.item(new[k]), 10.0 + 0.01 * k)
    assert server.items() == old and server.busy
    # nothing more arrives: 5 re-requests every 250 ms, then the transfer is cancelled
    t = 10.03
    for _ in range(5):
        t += 0.26
        server.sent.clear()
        server.tick(t)
        assert last(server).get_type() == "MISSION_REQUEST_INT" and last(server).seq == 3
    server.tick(t + 0.26)
    ack = last(server)
    assert ack.get_type() == "MISSION_ACK" and ack.type == MAV_MISSION_OPERATION_CANCELLED
    assert not server.busy and server.items() == old
    assert len(server.changes) == 1  # only the first upload changed anything
    assert server.stats.rerequests == 5 and server.stats.uploads_failed == 1


def test_out_of_sequence_and_duplicate_items_are_dropped_and_rerequested(server):
    gcs = Gcs()
    items = waypoints(4)
    server.handle(gcs.count(4), 0.0)
    server.handle(gcs.item(items[0]), 0.1)
    server.handle(gcs.item(items[2]), 0.2)  # ahead of sequence
    req = last(server)
    assert req.get_type() == "MISSION_REQUEST_INT" and req.seq == 1
    server.handle(gcs.item(items[0]), 0.3)  # a duplicate
    assert last(server).seq == 1
    for it in items[1:]:
        server.handle(gcs.item(it), 0.4 + it.seq * 0.1)
    assert last(server).type == MAV_MISSION_ACCEPTED
    assert server.items() == items and server.stats.out_of_sequence == 2


def test_rerequests_are_rate_limited(server):
    gcs = Gcs()
    items = waypoints(3)
    server.handle(gcs.count(3), 0.0)
    server.handle(gcs.item(items[0]), 0.1)
    n = server.stats.requests_sent
    for _ in range(5):  # a burst of duplicates within a few ms
        server.handle(gcs.item(items[0]), 0.101)
    assert server.stats.requests_sent == n


def test_lost_final_ack_is_repeated(server):
    gcs = Gcs()
    items = waypoints(3)
    upload(server, gcs, items)
    server.sent.clear()
    server.handle(gcs.item(items[-1]), 0.5)  # the ground station did not see our ACK: it re-sends
    ack = last(server)
    assert ack.get_type() == "MISSION_ACK" and ack.type == MAV_MISSION_ACCEPTED
    assert len(server.changes) == 1 and server.stats.acks_repeated == 1


def test_legacy_request_is_answered_with_mission_item_and_float_items_are_accepted(server):
    gcs = Gcs()
    items = waypoints(2)
    server.handle(gcs.count(2), 0.0)
    for it in items:  # an old ground station sends MISSION_ITEM (float degrees)
        server.handle(gcs.wire(item_float_msg(it, SYS, 1)), 0.1)
    assert last(server).type == MAV_MISSION_ACCEPTED
    stored = server.items()  # float32 degrees: 3.8e-6 deg resolution at 47 deg (38 units of 1e-7)
    assert all(abs(s.x - it.x) <= 40 and abs(s.y - it.y) <= 40 for s, it in zip(stored, items, strict=True))
    assert [s.z for s in stored] == [it.z for it in items]
    server.handle(gcs.request_list(), 1.0)
    server.handle(gcs.request(1), 1.1)
    got = last(server)
    assert got.get_type() == "MISSION_ITEM" and got.seq == 1
    assert abs(got.x - items[1].lat) < 1e-6 and abs(got.y - items[1].lon) < 1e-6
    assert got.frame == 3  # MISSION_ITEM carries the float frame (GLOBAL_RELATIVE_ALT), not 6
    server.handle(gcs.request_int(1), 1.2)
    assert last(server).get_type() == "MISSION_ITEM_INT" and last(server).frame == 6


def test_fence_and_rally_are_separate_lists(server):
    gcs = Gcs()
    mission = waypoints(3)
    fence = [MissionItem(seq=0, frame=0, command=5004, param1=200.0, x=473977420, y=85455940,
                         mission_type=1)]
    rally = [MissionItem(seq=0, frame=3, command=5100, x=473977420, y=85455940, z=50.0, mission_type=2)]
    upload(server, gcs, mission)
    assert upload(server, gcs, fence, 1).type == MAV_MISSION_ACCEPTED
    assert upload(server, gcs, rally, 2).type == MAV_MISSION_ACCEPTED
    assert server.items(0) == mission and server.items(1) == fence and server.items(2) == rally
    server.handle(gcs.request_list(1), 1.0)
    assert last(server).count == 1 and last(server).mission_type == 1
    server.handle(gcs.clear(1), 2.0)
    assert last(server).type == MAV_MISSION_ACCEPTED and last(server).mission_type == 1
    assert server.items(1) == [] and server.items(0) == mission
    server.handle(gcs.clear(255), 3.0)
    assert server.items(0) == [] and server.items(2) == []


def test_errors_are_acked_with_their_codes(server):
    gcs = Gcs()
    server.handle(gcs.count(3, mission_type=5), 0.0)
    assert last(server).type == MAV_MISSION_UNSUPPORTED
    server.handle(gcs.count(5000), 0.0)  # more than the capacity (2000)
    assert last(server).type == MAV_MISSION_NO_SPACE
    bad = MissionItem(seq=0, frame=1, command=16)  # MAV_FRAME_LOCAL_NED: not flyable here
    server.handle(gcs.count(1), 0.0)
    server.handle(gcs.item(bad), 0.1)
    assert last(server).type == MAV_MISSION_UNSUPPORTED_FRAME and not server.busy
    server.handle(gcs.count(1, mission_type=1), 0.2)
    server.handle(gcs.item(MissionItem(seq=0, frame=5, command=16, mission_type=1), 1), 0.3)
    assert last(server).type == MAV_MISSION_UNSUPPORTED  # a waypoint is not a fence item
    server.handle(gcs.request_list(), 1.0)
    server.handle(gcs.request_int(3), 1.1)
    assert last(server).type == MAV_MISSION_INVALID_SEQUENCE
    assert server.items() == [] and server.changes == []


def test_validator_refuses_an_item_and_the_old_mission_stays():
    sent = []
    srv = MissionServer(SYS, 1, sent.append, validate=lambda it, t: 6 if it.param1 > 100 else 0)
    srv.sent = sent
    gcs = Gcs()
    upload(srv, gcs, waypoints(2))
    bad = [*waypoints(2), MissionItem(seq=2, frame=6, command=16, param1=500.0, x=1, y=1)]
    srv.handle(gcs.count(3), 1.0)
    for it in bad:
        srv.handle(gcs.item(it), 1.1)
    assert sent[-1].get_type() == "MISSION_ACK" and sent[-1].type == 6  # MAV_MISSION_INVALID_PARAM1
    assert srv.items() == waypoints(2)


def test_another_ground_station_is_denied_while_one_uploads_and_a_restart_is_allowed(server):
    a, b = Gcs(255, 190), Gcs(246, 190)
    server.handle(a.count(3), 0.0)
    server.handle(a.item(waypoints(3)[0]), 0.1)
    server.handle(b.count(2), 0.2)
    denied = last(server)
    assert denied.type == MAV_MISSION_DENIED and denied.target_system == 246
    server.handle(a.count(2), 0.3)  # the same station starts over with another mission
    assert last(server).get_type() == "MISSION_REQUEST_INT" and last(server).seq == 0
    for it in waypoints(2, shift=9):
        server.handle(a.item(it), 0.4)
    assert last(server).type == MAV_MISSION_ACCEPTED and server.items() == waypoints(2, shift=9)


def test_count_zero_clears_and_ground_station_cancel_stops_the_upload(server):
    gcs = Gcs()
    upload(server, gcs, waypoints(2))
    server.handle(gcs.count(0), 1.0)
    assert last(server).type == MAV_MISSION_ACCEPTED and server.items() == []
    assert server.changes[-1][1] == []
    server.handle(gcs.count(2), 2.0)
    server.handle(gcs.ack(MAV_MISSION_OPERATION_CANCELLED), 2.1)
    assert not server.busy


def test_messages_for_other_systems_are_not_ours(server):
    gcs = Gcs()
    assert not server.handle(gcs.count(2, target=8), 0.0)
    assert server.sent == [] and not server.busy
    hb = gcs.wire(ml.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
    assert not server.handle(hb, 0.0)


def test_download_snapshot_is_stable_while_an_upload_completes(server):
    a, b = Gcs(255, 190), Gcs(246, 190)
    first = waypoints(3)
    upload(server, a, first)
    server.handle(b.request_list(), 1.0)  # b starts reading
    upload(server, a, waypoints(5, shift=3), t0=1.1)  # a replaces the mission meanwhile
    server.handle(b.request_int(2), 1.5)
    got = last(server, "MISSION_ITEM_INT")
    assert got.x == first[2].x  # b still reads the list it was counted


def test_prepare_turns_an_upload_into_what_is_stored_and_guided_items_go_to_their_hook():
    sent, guided = [], []
    home = MissionItem(seq=0, frame=0, command=16, x=1, y=2, z=3.0)
    srv = MissionServer(SYS, 1, sent.append, prepare=lambda t, items: [home, *items[1:]] if t == 0 else items,
                        on_guided=lambda item, now: guided.append(item) or MAV_MISSION_ACCEPTED)
    srv.sent = sent
    gcs = Gcs()
    items = waypoints(3)
    assert upload(srv, gcs, items).type == MAV_MISSION_ACCEPTED
    assert srv.items() == [home, *items[1:]]  # item 0: the vehicle's own (ArduPilot's home)
    fence = waypoints(2, mission_type=1)
    fence = [MissionItem(seq=i, frame=0, command=5004, param1=50.0, x=f.x, y=f.y, mission_type=1)
             for i, f in enumerate(fence)]
    assert upload(srv, gcs, fence, mission_type=1).type == MAV_MISSION_ACCEPTED
    assert srv.items(1) == fence
    target = MissionItem(seq=0, frame=3, command=16, current=2, x=473990000, y=85460000, z=120.0)
    sent.clear()
    srv.handle(gcs.item(target), 5.0)  # not part of an upload: a "fly to"
    assert [g.x for g in guided] == [473990000] and srv.items() == [home, *items[1:]]
    assert last(srv).get_type() == "MISSION_ACK" and last(srv).type == MAV_MISSION_ACCEPTED
