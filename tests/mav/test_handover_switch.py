"""A new mission handed to vehicles already flying one (`UploadJob.switch_to`), against our own
vehicle endpoints on 127.0.0.1: switched to a given item, to the item a callable picks once the
new mission is verified, or not switched when it answers None; a vehicle that refuses its new
mission keeps its old one and is reported as such; and the switch leaves the COMMAND_ACKs of
another sender's commands to the same vehicle (the supervisor's DO_CHANGE_SPEED) for it to count."""

from __future__ import annotations

import time

import pytest
from rendezvous.mav.gcs.compare import compare_missions
from rendezvous.mav.gcs.protocol import MavlinkLink, PymavlinkSession
from rendezvous.mav.gcs.upload import Missions, UploadJob, upload_all
from rendezvous.mav.gcs.vehicles import Vehicle
from rendezvous.mav.links import mavlink_module, parse_link
from rendezvous.mav.missions.items import CMD_NAV_WAYPOINT, FRAME_GLOBAL_INT, MissionItem
from rendezvous.mav.vehicle.mission_server import MAV_MISSION_ACCEPTED, MAV_MISSION_DENIED

from rendezvous.testing.standalone import StandaloneFleet

MAV_CMD_DO_CHANGE_SPEED = 178
REFUSED_ABOVE = 1000.0  # m: the test vehicles refuse a mission item above this altitude


def waypoints(n: int, alt: float, east: float = 0.0) -> list[MissionItem]:
    return [MissionItem(seq=k, frame=FRAME_GLOBAL_INT, command=CMD_NAV_WAYPOINT,
                        x=round((47.40 + 0.002 * k) * 1e7), y=round((8.55 + east) * 1e7), z=alt)
            for k in range(n)]


def refuse_high(item: MissionItem, mission_type: int) -> int:
    return MAV_MISSION_DENIED if item.z > REFUSED_ABOVE else MAV_MISSION_ACCEPTED


OLD = waypoints(6, 700.0)


@pytest.fixture
def flying():
    """Three of our vehicles flying OLD in AUTO (held still: their current item stays put), and
    the vehicles and links to reach them."""
    with StandaloneFleet.create(3, moving=False, max_seconds=60,
                                endpoint_kw={"validate": refuse_high}) as fleet:
        vehicles = {u: Vehicle(uav=u, connection=ep.connection, link=parse_link(ep.connection),
                               system_id=ep.system_id) for u, ep in zip(fleet.uav_ids, fleet.endpoints,
                                                                        strict=True)}
        links = {v.link.key: MavlinkLink(v.link) for v in vehicles.values()}
        try:
            reports = upload_all([UploadJob(v, lambda _ap: Missions(list(OLD))) for v in vehicles.values()],
                                 start=True, links=links)
            assert all(r.ok for r in reports), [r.error for r in reports]
            yield fleet, vehicles, links
        finally:
            for link in links.values():
                link.close()


def held(fleet: StandaloneFleet, uav: int) -> list[MissionItem]:
    with fleet.lock:
        return fleet.endpoint(uav).missions.items()


def current(fleet: StandaloneFleet, uav: int) -> tuple[int, str, list[int]]:
    """(current item, mode, items switched to since it was last given a mission) of a vehicle."""
    with fleet.lock:
        v = fleet.endpoint(uav).vehicle
        last = max(i for i, e in enumerate(v.events) if e.kind == "mission")
        return v.current, v.mode, [e.value for e in v.events[last:] if e.kind == "current"]


def test_switch_to_an_item_a_callable_picks_or_none(flying):
    fleet, vehicles, links = flying
    new = {u: waypoints(7, 700.0, east=0.01 * u) for u in vehicles}
    seen: dict[int, list[MissionItem]] = {}

    def pick(uav: int, seq: int | None):
        def ask() -> int | None:
            seen[uav] = held(fleet, uav)  # asked once the new mission is verified
            return seq
        return ask

    switch = {1: 4, 2: pick(2, 2), 3: pick(3, None)}
    reports = {r.uav: r for r in upload_all(
        [UploadJob(vehicles[u], lambda _ap, items=new[u]: Missions(list(items)), switch_to=switch[u])
         for u in vehicles], links=links)}
    for u in vehicles:
        r = reports[u]
        assert r.ok and r.verified and r.stage == "done", r.error
        assert compare_missions(new[u], held(fleet, u), "generic") == []
    for u in (2, 3):
        assert compare_missions(new[u], seen[u], "generic") == []
    assert reports[1].extra["switched_to"] == 4 and reports[2].extra["switched_to"] == 2
    assert reports[3].extra["switched_to"] is None and "switched_at" not in reports[3].extra
    assert current(fleet, 1) == (4, "AUTO", [4])
    assert current(fleet, 2) == (2, "AUTO", [2])
    assert current(fleet, 3)[1:] == ("AUTO", [])  # no DO_SET_MISSION_CURRENT went out


def test_a_vehicle_refusing_its_new_mission_keeps_the_old_one_and_is_reported(flying):
    fleet, vehicles, links = flying
    asked: list[int] = []

    def ask(uav: int):
        def pick() -> int:
            asked.append(uav)
            return 3
        return pick

    new = {1: waypoints(6, 720.0), 2: waypoints(6, REFUSED_ABOVE + 200.0)}  # 2 refuses its items
    with fleet.lock:
        before = len(fleet.endpoint(2).vehicle.events)
    reports = {r.uav: r for r in upload_all(
        [UploadJob(vehicles[u], lambda _ap, items=new[u]: Missions(list(items)), switch_to=ask(u))
         for u in new], links=links)}
    assert reports[1].ok and current(fleet, 1)[::2] == (3, [3])
    r = reports[2]
    assert not r.ok and not r.verified and r.stage == "upload" and "DENIED" in r.error.upper()
    assert "switched_to" not in r.extra and asked == [1]  # never asked where to switch
    assert compare_missions(OLD, held(fleet, 2), "generic") == []  # its old mission, untouched
    with fleet.lock:
        v2 = fleet.endpoint(2).vehicle
        assert v2.mode == "AUTO" and [e.kind for e in v2.events[before:]] == []  # nothing changed


def test_the_switch_leaves_the_acks_of_another_senders_commands(flying):
    fleet, vehicles, links = flying
    v = vehicles[1]
    link = links[v.link.key]
    s = PymavlinkSession(link, v.system_id)
    s.connect(5.0)
    ch = s.channel
    arrived = []
    ch.taps.append(lambda m: arrived.append(m) if m.get_type() == "COMMAND_ACK"
                   and int(m.command) == MAV_CMD_DO_CHANGE_SPEED else None)
    ml = mavlink_module()
    sent = 5
    for k in range(sent):  # as the supervisor sends them: no wait for the ack
        ch.send(ml.MAVLink_command_long_message(v.system_id, 1, MAV_CMD_DO_CHANGE_SPEED, 0, 0.0,
                                                20.0 + k, -1.0, 0.0, 0.0, 0.0, 0.0))
    deadline = time.monotonic() + 5.0
    while len(arrived) < sent and time.monotonic() < deadline:
        time.sleep(0.01)
    assert len(arrived) == sent  # queued on the channel, not read yet
    r = upload_all([UploadJob(v, lambda _ap: Missions(waypoints(6, 710.0)), switch_to=2)], links=links)[0]
    assert r.ok and r.extra["switched_to"] == 2, r.error
    drained = 0
    while ch.recv(frozenset({"COMMAND_ACK"}), 0.0, lambda m: int(m.command) == MAV_CMD_DO_CHANGE_SPEED):
        drained += 1
    assert drained == sent
