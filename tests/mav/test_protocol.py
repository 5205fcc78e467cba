"""The pymavlink mission client against real vehicle sides on loopback UDP: MAVSDK's MissionRawServer
(an independent implementation, a Mavsdk instance configured as an autopilot), our VehicleEndpoint
(also requesting with the older MISSION_REQUEST like ArduPlane, two vehicles sharing one link),
and a scripted vehicle that asks out of order, twice, and NACKs mid-transfer as ArduPilot does."""

from __future__ import annotations

import socket
import threading
import time

import pytest
from rendezvous.mav.gcs.compare import Tolerance, compare_missions
from rendezvous.mav.gcs.protocol import MavlinkLink, PymavlinkSession
from rendezvous.mav.gcs.transfer import DiscoveryError, MissionNack, MissionTimeout, TransferTiming
from rendezvous.mav.links import mavlink_module, parse_link
from rendezvous.mav.missions.items import MissionItem

from rendezvous.testing.network import free_port
from rendezvous.testing.relay import LossyRelay
from rendezvous.testing.standalone import StandaloneFleet

ml = mavlink_module()


def mission(n, shift=0, mission_type=0):
    items = [MissionItem(seq=0, frame=6, command=16, current=1, param2=8.0, x=473977420 + shift, y=85455940,
                         z=120.0, mission_type=mission_type)]
    for k in range(1, n):
        if k % 2:
            items.append(MissionItem(seq=k, frame=2, command=178, param1=1.0, param2=20.0 + 0.1 * k,
                                     param3=-1.0, mission_type=mission_type))
        else:
            items.append(MissionItem(seq=k, frame=6, command=16, param2=8.0, x=473977420 + 900 * k + shift,
                                     y=85455940 + 300 * k, z=120.0 + 0.5 * k, mission_type=mission_type))
    return items


@pytest.fixture
def fleet():
    with StandaloneFleet.create(2, max_seconds=60) as f:
        yield f


def session_for(ep, timing=None):
    link = MavlinkLink(parse_link(ep.connection)).open()
    return link, PymavlinkSession(link, ep.system_id, timing=timing)


def test_upload_download_clear_against_our_endpoint(fleet):
    ep = fleet.endpoint(1)
    link, s = session_for(ep)
    try:
        info = s.connect(5)
        assert info.system_id == 1 and info.vehicle_type == 1 and info.armed
        items = mission(41)
        s.upload(items)
        assert compare_missions(items, ep.missions.items()) == []
        assert compare_missions(items, s.download()) == []
        fence = [MissionItem(seq=0, frame=0, command=5004, param1=250.0, x=473900000, y=85400000,
                             mission_type=1)]
        s.upload(fence, 1)
        assert s.download(1) == ep.missions.items(1) and len(ep.missions.items(1)) == 1
        s.clear(1)
        assert ep.missions.items(1) == [] and len(ep.missions.items()) == 41
        s.clear()
        assert s.download() == []
        assert s.client.stats.resends == 0  # a clean link needs none
    finally:
        link.close()


def test_nack_is_reported_by_name():
    def refuse(item, mission_type):
        return 6 if item.command == 178 else 0  # MAV_MISSION_INVALID_PARAM1 for speed changes

    with StandaloneFleet.create(1, endpoint_kw={"validate": refuse}, max_seconds=30) as f:
        ep = f.endpoint(1)
        link, s = session_for(ep)
        try:
            s.connect(5)
            s.upload(mission(1))  # a lone waypoint is fine
            with pytest.raises(MissionNack) as exc:
                s.upload(mission(5))
            assert "MAV_MISSION_INVALID_PARAM1" in str(exc.value) and exc.value.result == 6
            assert "system 1" in str(exc.value)
            assert len(ep.missions.items()) == 1  # the previous mission is still there
            with pytest.raises(MissionNack, match="MAV_MISSION_UNSUPPORTED"):
                s.client.download(mission_type=7)
        finally:
            link.close()


def test_answers_the_older_mission_request_like_arduplane():
    with StandaloneFleet.create(1, endpoint_kw={"legacy_requests": True}, max_seconds=30) as f:
        ep = f.endpoint(1)
        link, s = session_for(ep)
        try:
            s.connect(5)
            items = mission(21)
            s.upload(items)
            assert ep.stats.sent.get("MISSION_REQUEST", 0) == 21
            assert "MISSION_REQUEST_INT" not in ep.stats.sent
            assert compare_missions(items, s.download()) == []
        finally:
            link.close()


def test_start_and_set_current_and_arm(fleet):
    ep = fleet.endpoint(2)
    vehicle = fleet.vehicles[1]
    link, s = session_for(ep)
    try:
        s.connect(5)
        s.upload(mission(9))
        s.set_current(4)
        current = s.channel.latest
        assert s.channel.wait_for(lambda: getattr(current.get("MISSION_CURRENT"), "seq", None) == 4, 2)
        vehicle.armed = False
        assert s.channel.wait_for(lambda: not s.is_armed(), 3)
        s.arm(5)
        assert vehicle.armed and vehicle.first_event("arm").value is True
        assert s.start("generic") == 0
        assert vehicle.mode == "AUTO" and vehicle.first_event("start") is not None
        assert s.start("ardupilot") == 0  # DO_SET_MODE AUTO (ArduPlane mode 10)
        # (512: discovery may have asked for a HEARTBEAT)
        assert [c for _, c, r, _p in ep.stats.commands if c != 512] == [224, 400, 300, 176]
        assert s.home() == pytest.approx(vehicle.home, abs=1e-6)
    finally:
        link.close()


def test_against_mavsdk_mission_raw_server():
    """MAVSDK as the vehicle: an independent implementation of the vehicle side."""
    from rendezvous.mav.gcs.mavsdk_backend import quiet_mavsdk

    quiet_mavsdk()
    from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk
    from mavsdk.plugins.mission_raw_server import MissionRawServer

    cfg = Configuration.create_with_component_type(ComponentType.AUTOPILOT)
    cfg.system_id = 42
    vehicle = Mavsdk(cfg)
    link = None
    try:
        port = free_port()
        assert vehicle.add_any_connection(f"udpin://127.0.0.1:{port}") == ConnectionResult.SUCCESS
        server = MissionRawServer(vehicle.server_component())
        incoming = []
        got_it = threading.Event()

        def on_mission(result, plan, _user):
            incoming.append((result, plan.mission_items))
            got_it.set()

        server.subscribe_incoming_mission(on_mission)
        link = MavlinkLink(parse_link(f"udpout:127.0.0.1:{port}")).open()
        s = PymavlinkSession(link, 42)
        info = s.connect(10)
        assert info.system_id == 42
        items = mission(31)
        s.upload(items)
        assert got_it.wait(5)
        result, raw = incoming[-1]
        assert int(result) == 1  # MissionRawServerResult.SUCCESS
        from rendezvous.mav.gcs.mavsdk_backend import from_mavsdk

        assert compare_missions(items, from_mavsdk(raw)) == []
        assert compare_missions(items, s.download()) == []
        items2 = mission(12, shift=77)
        got_it.clear()
        s.upload(items2)
        assert got_it.wait(5)
        assert compare_missions(items2, s.download()) == []
    finally:
        if link is not None:
            link.close()
        vehicle.destroy()


def test_two_vehicles_share_one_link_and_are_told_apart_by_system_id(fleet):
    a, b = fleet.endpoint(1), fleet.endpoint(2)
    with LossyRelay([("127.0.0.1", a.port), ("127.0.0.1", b.port)], max_seconds=60) as hub:
        link = MavlinkLink(parse_link(hub.connection)).open()
        try:
            sa, sb = PymavlinkSession(link, 1), PymavlinkSession(link, 2)
            sa.connect(5)
            sb.connect(5)
            ma, mb = mission(25), mission(17, shift=55)
            errors = []

            def go(s, m):
                try:
                    s.upload(m)
                    assert compare_missions(m, s.download()) == []
                except Exception as exc:  # surfaced below
                    errors.append(exc)

            threads = [threading.Thread(target=go, args=(sa, ma)), threading.Thread(target=go, args=(sb, mb))]
            for t in threads:
                t.start()
            for t in threads:
                t.join(30)
            assert errors == []
            assert compare_missions(ma, a.missions.items()) == []
            assert compare_missions(mb, b.missions.items()) == []
            with pytest.raises(DiscoveryError, match=r"systems heard on this link: 1, 2"):
                PymavlinkSession(link, 3).connect(1.0)
        finally:
            link.close()


class ScriptedVehicle:
    """A vehicle on a raw UDP socket that requests items in an awkward order, as seen in the field."""

    def __init__(self, order, legacy_every=2, nack_after=None):
        self.order = order
        self.legacy_every = legacy_every
        self.nack_after = nack_after
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.mav = ml.MAVLink(None, srcSystem=9, srcComponent=1)
        self.items = {}
        self.error = None
        self.thread = threading.Thread(target=self.run, daemon=True)

    def send(self, msg, addr):
        self.sock.sendto(msg.pack(self.mav), addr)

    def recv(self, deadline, want):
        while time.monotonic() < deadline:
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            for m in self.mav.parse_buffer(data) or []:
                self.peer = addr
                if m.get_type() == "HEARTBEAT":
                    self.send(ml.MAVLink_heartbeat_message(1, 3, 129, 12, 4, 3), addr)
                if m.get_type() in want:
                    return m
        return None

    def run(self):
        try:
            deadline = time.monotonic() + 10
            count = self.recv(deadline, {"MISSION_COUNT"})
            assert count is not None
            for k, seq in enumerate(self.order):
                legacy = k % self.legacy_every == 0
                make = (ml.MAVLink_mission_request_message if legacy
                        else ml.MAVLink_mission_request_int_message)
                self.send(make(255, 190, seq, 0), self.peer)
                if self.nack_after is not None and k == self.nack_after:
                    self.send(ml.MAVLink_mission_ack_message(255, 190, 13, 0), self.peer)  # INVALID_SEQUENCE
                item = self.recv(time.monotonic() + 1.0, {"MISSION_ITEM_INT"})
                if item is not None:
                    self.items[item.seq] = item
            self.send(ml.MAVLink_mission_ack_message(255, 190, 0, 0), self.peer)
        except Exception as exc:
            self.error = exc
        finally:
            time.sleep(0.2)
            self.sock.close()


def test_out_of_order_and_repeated_requests_and_a_non_fatal_invalid_sequence():
    items = mission(6)
    v = ScriptedVehicle([0, 0, 2, 1, 2, 3, 5, 4, 5], nack_after=2)
    v.thread.start()
    link = MavlinkLink(parse_link(f"udpout:127.0.0.1:{v.port}")).open()
    try:
        s = PymavlinkSession(link, 9)
        s.connect(5)
        s.upload(items)
        v.thread.join(5)
        assert v.error is None
        assert sorted(v.items) == list(range(6))
        for k, it in enumerate(items):
            got = v.items[k]
            assert (got.command, got.x, got.y, got.frame) == (it.command, it.x, it.y, it.frame)
    finally:
        link.close()


def test_a_silent_vehicle_times_out_within_the_specified_budget():
    """A vehicle that sends HEARTBEATs but never answers the mission protocol."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.05)
    mav = ml.MAVLink(None, srcSystem=5, srcComponent=1)
    stop = threading.Event()

    def beat():
        end = time.monotonic() + 20
        while not stop.is_set() and time.monotonic() < end:
            try:
                _, addr = sock.recvfrom(65535)
                sock.sendto(ml.MAVLink_heartbeat_message(1, 0, 129, 0, 4, 3).pack(mav), addr)
            except (TimeoutError, OSError):
                pass

    t = threading.Thread(target=beat, daemon=True)
    t.start()
    timing = TransferTiming(timeout=0.2, item_timeout=0.05, retries=3)
    link = MavlinkLink(parse_link(f"udpout:127.0.0.1:{sock.getsockname()[1]}")).open()
    try:
        s = PymavlinkSession(link, 5, timing=timing)
        s.connect(5)
        t0 = time.monotonic()
        with pytest.raises(MissionTimeout, match="no MISSION_REQUEST") as exc:
            s.upload(mission(4))
        waited = time.monotonic() - t0
        assert timing.budget * 0.9 <= waited <= timing.budget + 1.0, waited  # + scheduling
        assert "3 retries" in str(exc.value)
        assert s.client.stats.resends >= 3
    finally:
        stop.set()
        link.close()
        t.join(2)
        sock.close()


def test_compare_tolerances():
    sent = mission(5)
    same = [MissionItem(**{**it.__dict__, "param2": it.param2 + 1e-7, "current": 0}) for it in sent]
    assert compare_missions(sent, same) == []
    moved = [*sent[:2], MissionItem(**{**sent[2].__dict__, "x": sent[2].x + 5}), *sent[3:]]
    assert compare_missions(sent, moved) == [f"item 2: position ({sent[2].x + 5}, {sent[2].y}) deg*1e7, "
                                             f"uploaded ({sent[2].x}, {sent[2].y})"]
    home = [MissionItem(**{**sent[0].__dict__, "x": 1, "y": 2, "frame": 5}), *sent[1:]]
    assert compare_missions(sent, home, "ardupilot") == []  # ArduPilot overwrites item 0 with home
    assert compare_missions(sent, home, "generic") != []
    rounded = [MissionItem(**{**it.__dict__, "param2": round(it.param2), "z": round(it.z, 2),
                              "frame": {6: 3, 5: 0}.get(it.frame, it.frame)}) for it in sent]
    assert compare_missions(sent, rounded, "ardupilot") == []
    assert compare_missions(sent, rounded, "px4") != []
    assert compare_missions(sent, sent[:-1]) == ["4 items on the vehicle, 5 uploaded"]
    assert Tolerance.for_autopilot("ardupilot").skip_home


def test_endpoint_answers_capabilities_messages_and_reports_progress(fleet):
    ep = fleet.endpoint(1)
    vehicle = fleet.vehicles[0]
    link, s = session_for(ep)
    try:
        s.connect(5)
        c = s.client
        assert c.command(520) == 0  # MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
        assert s.channel.wait_for(lambda: "AUTOPILOT_VERSION" in s.channel.latest, 2)
        caps = s.channel.latest["AUTOPILOT_VERSION"].capabilities
        assert caps & 4 and caps & 8192  # MISSION_INT and MAVLINK2
        assert c.command(512, 148) == 0  # REQUEST_MESSAGE AUTOPILOT_VERSION
        assert c.command(512, 9999) == 3  # an unknown message: UNSUPPORTED
        assert c.command(511, 33, 50000) == 0  # GLOBAL_POSITION_INT at 20 Hz
        assert ep.rates["GLOBAL_POSITION_INT"] == pytest.approx(20.0)
        assert c.command(31337) == 3  # unknown command: MAV_RESULT_UNSUPPORTED
        for name in ("HEARTBEAT", "SYS_STATUS", "GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD",
                     "MISSION_CURRENT", "HOME_POSITION"):
            assert s.channel.wait_for(lambda n=name: n in s.channel.latest, 3), name
        hb = s.channel.latest["HEARTBEAT"]
        assert hb.type == 1 and hb.custom_mode == 12 and hb.base_mode & 128  # fixed wing, LOITER, armed
        gp = s.channel.latest["GLOBAL_POSITION_INT"]
        assert abs(gp.lat * 1e-7 - vehicle.lat) < 1e-3 and gp.relative_alt == pytest.approx(100_000, abs=2000)

        # a short mission north of the vehicle, flown by the kinematic point in AUTO
        lat0, lon0 = vehicle.lat, vehicle.lon
        items = [MissionItem(seq=k, frame=6, command=16, current=int(k == 0), param2=5.0,
                             x=round((lat0 + (15 + 25 * k) / 111_200) * 1e7), y=round(lon0 * 1e7), z=100.0)
                 for k in range(3)]
        s.upload(items)
        assert s.start("generic") == 0
        reached = []
        deadline = time.monotonic() + 10
        while len(reached) < 3 and time.monotonic() < deadline:
            m = s.channel.recv(frozenset({"MISSION_ITEM_REACHED"}), 0.5)
            if m is not None:
                reached.append(m.seq)
        assert reached == [0, 1, 2]
        assert s.channel.wait_for(lambda: s.channel.latest["MISSION_CURRENT"].mission_state == 5, 3)
    finally:
        link.close()


def test_upload_all_opens_a_shared_link_once(fleet):
    from rendezvous.mav.gcs.upload import Missions, UploadJob, upload_all
    from rendezvous.mav.gcs.vehicles import Vehicle

    a, b = fleet.endpoint(1), fleet.endpoint(2)
    with LossyRelay([("127.0.0.1", a.port), ("127.0.0.1", b.port)], max_seconds=60) as hub:
        missions = {1: mission(33), 2: mission(21, shift=5)}
        link = parse_link(hub.connection)
        jobs = [UploadJob(Vehicle(uav=u, connection=hub.connection, link=link, system_id=u),
                          lambda ap, m=missions[u]: Missions(mission=m)) for u in (1, 2)]
        reports = upload_all(jobs, discovery_timeout=5)
        assert all(r.ok for r in reports), [r.error for r in reports]
        assert compare_missions(missions[1], a.missions.items()) == []
        assert compare_missions(missions[2], b.missions.items()) == []
        assert len(hub.clients) == 1  # one ground station socket for both vehicles


class GivingUpVehicle(ScriptedVehicle):
    """Asks for the first items, then cancels the transfer (MAV_MISSION_OPERATION_CANCELLED, as a
    vehicle whose own retries ran out); accepts the next transfer whole."""

    def __init__(self, n, give_up_after=3, result=15):
        super().__init__(list(range(n)))
        self.give_up_after = give_up_after
        self.result = result
        self.counts = 0

    def run(self):
        try:
            for transfer in range(2):
                count = self.recv(time.monotonic() + 10, {"MISSION_COUNT"})
                assert count is not None
                self.counts += 1
                self.items = {}
                for seq in range(int(count.count)):
                    self.send(ml.MAVLink_mission_request_int_message(255, 190, seq, 0), self.peer)
                    item = self.recv(time.monotonic() + 1.0, {"MISSION_ITEM_INT"})
                    assert item is not None and item.seq == seq
                    self.items[seq] = item
                    if transfer == 0 and seq == self.give_up_after:
                        self.send(ml.MAVLink_mission_ack_message(255, 190, self.result, 0), self.peer)
                        break
                else:
                    self.send(ml.MAVLink_mission_ack_message(255, 190, 0, 0), self.peer)
        except Exception as exc:
            self.error = exc
        finally:
            time.sleep(0.2)
            self.sock.close()


@pytest.mark.parametrize("result", [15, 1])  # MAV_MISSION_OPERATION_CANCELLED, MAV_MISSION_ERROR
def test_a_transfer_the_vehicle_gives_up_is_started_again(result):
    items = mission(12)
    v = GivingUpVehicle(len(items), result=result)
    v.thread.start()
    link = MavlinkLink(parse_link(f"udpout:127.0.0.1:{v.port}")).open()
    try:
        s = PymavlinkSession(link, 9)
        s.connect(5)
        stats = s.upload(items)
        v.thread.join(5)
        assert v.error is None and v.counts == 2
        assert stats.restarts == 1 and s.client.stats.restarts == 1
        assert sorted(v.items) == list(range(12))
    finally:
        link.close()


def test_a_refusal_is_not_started_again():
    v = GivingUpVehicle(12, result=4)  # MAV_MISSION_NO_SPACE
    v.thread.start()
    link = MavlinkLink(parse_link(f"udpout:127.0.0.1:{v.port}")).open()
    try:
        s = PymavlinkSession(link, 9)
        s.connect(5)
        with pytest.raises(MissionNack, match="MAV_MISSION_NO_SPACE"):
            s.upload(mission(12))
        assert v.counts == 1
    finally:
        link.close()
