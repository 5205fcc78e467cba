"""Uploads through a lossy UDP relay on loopback: 20 % of the datagrams dropped each way, some
duplicated and reordered, the uploads still finish and verify equal; a link cut during a
transfer fails it within the protocol's bounded time, with a clear error, and the vehicle keeps
its previous mission."""

from __future__ import annotations

import re
import threading
import time
from contextlib import contextmanager

import pytest
from rendezvous.mav.gcs.compare import compare_missions
from rendezvous.mav.gcs.protocol import MavlinkLink, PymavlinkSession
from rendezvous.mav.gcs.transfer import MissionTimeout, TransferTiming
from rendezvous.mav.gcs.upload import Missions, UploadJob, upload_all
from rendezvous.mav.gcs.vehicles import Vehicle
from rendezvous.mav.links import parse_link
from rendezvous.mav.missions.items import MissionItem

from rendezvous.testing.relay import LossyRelay
from rendezvous.testing.standalone import StandaloneFleet


def mission(n, shift=0):
    return [MissionItem(seq=k, frame=6, command=16, current=int(k == 0), param2=5.0 + k % 3,
                        x=473977420 + 1100 * k + shift, y=85455940 + 400 * k, z=200.0 + 0.5 * k)
            for k in range(n)]


def vehicle_on(uav, connection):
    return Vehicle(uav=uav, connection=connection, link=parse_link(connection), system_id=uav)


def test_lossy_link_uploads_finish_and_verify():
    with StandaloneFleet.create(3, max_seconds=90) as fleet:
        relays = [LossyRelay(("127.0.0.1", ep.port), loss=0.2, duplicate=0.1, reorder=0.15, seed=11 + k,
                             max_seconds=90).start() for k, ep in enumerate(fleet.endpoints)]
        try:
            missions = {ep.system_id: mission(60, shift=ep.system_id) for ep in fleet.endpoints}
            jobs = [UploadJob(vehicle_on(ep.system_id, r.connection),
                              lambda ap, m=missions[ep.system_id]: Missions(mission=m))
                    for ep, r in zip(fleet.endpoints, relays, strict=True)]
            reports = upload_all(jobs, discovery_timeout=10)
            assert all(r.ok for r in reports), [r.error for r in reports]
            for ep in fleet.endpoints:
                assert compare_missions(missions[ep.system_id], ep.missions.items()) == []
            for r in relays:  # the link really was bad, both ways
                assert r.to_vehicle.dropped > 0.1 * r.to_vehicle.received
                assert r.to_ground.dropped > 0.1 * r.to_ground.received
                assert r.to_vehicle.duplicated > 0 and r.to_ground.delayed > 0
            assert sum(ep.missions.stats.out_of_sequence for ep in fleet.endpoints) > 0
        finally:
            for r in relays:
                r.stop()


@contextmanager
def one_vehicle_behind_a_relay():
    """Our vehicle endpoint behind a (lossless until told) relay, and a connected session to it."""
    with StandaloneFleet.create(1, max_seconds=60) as fleet:
        ep = fleet.endpoint(1)
        with LossyRelay(("127.0.0.1", ep.port), max_seconds=60) as relay:
            link = MavlinkLink(parse_link(relay.connection)).open()
            try:
                s = PymavlinkSession(link, 1)
                s.connect(5)
                yield ep, relay, s
            finally:
                link.close()


def test_link_cut_during_upload_fails_in_bounded_time_and_the_old_mission_stays():
    with one_vehicle_behind_a_relay() as (ep, relay, s):
        old = mission(20)
        s.upload(old)
        cut_at = []

        def cut(done, total):
            if done == 10 and not cut_at:
                relay.loss = 1.0
                cut_at.append(time.monotonic())

        with pytest.raises(MissionTimeout) as exc:
            s.upload(mission(40, shift=3), progress=cut)
        waited = time.monotonic() - cut_at[0]
        # 6 x 250 ms of silence, then one restart from MISSION_COUNT given as long to be asked
        budget = 2 * s.client.timing.item_budget
        assert waited <= budget + 1.0, waited  # 1 s for a loaded machine's scheduling
        assert "then system 1" not in str(exc.value)
        assert "no MISSION_REQUEST after the restart" in str(exc.value)
        # the vehicle's request for the next item may already be inside the relay at the cut
        assert "system 1" in str(exc.value)
        assert re.search(r"stalled after item 1[01]:", str(exc.value)), str(exc.value)
        assert "no answer for" in str(exc.value)
        assert ep.missions.items() == old  # partial upload discarded
        relay.loss = 0.0
        assert s.download() == old
        time.sleep(0.3)  # the vehicle's own retries have run out meanwhile
        assert ep.missions.stats.uploads_failed == 1


def test_total_loss_fails_every_vehicle_with_a_clear_error_within_the_budget():
    timing = TransferTiming(timeout=0.3, item_timeout=0.1, retries=5)
    with StandaloneFleet.create(2, max_seconds=60) as fleet:
        relays = [LossyRelay(("127.0.0.1", ep.port), max_seconds=60).start() for ep in fleet.endpoints]
        try:
            previous = mission(5, shift=99)
            for ep in fleet.endpoints:
                ep.missions.load(previous)

            def build(ap, relay):
                relay.loss = 1.0  # after discovery: the link dies before the upload
                return Missions(mission=mission(30))

            jobs = [UploadJob(vehicle_on(ep.system_id, r.connection), lambda ap, r=r: build(ap, r))
                    for ep, r in zip(fleet.endpoints, relays, strict=True)]
            t0 = time.monotonic()
            reports = upload_all(jobs, discovery_timeout=5, timing=timing, attempts=3)
            elapsed = time.monotonic() - t0
            assert not any(r.ok for r in reports)
            assert elapsed <= 3 * timing.budget + 1.0, elapsed  # bounded, whatever the attempts
            for r in reports:
                assert r.stage == "upload" and f"UAV {r.uav}" in r.error
                assert "no MISSION_REQUEST" in r.error and "gone silent" in r.error
            for ep in fleet.endpoints:
                assert ep.missions.items() == previous
        finally:
            for r in relays:
                r.stop()


# ------------------------------------------------------------------------------------------------
# vehicles that give up a transfer: the client starts it again


def test_vehicle_giving_up_mid_transfer_gets_the_transfer_again_and_keeps_its_old_mission():
    """Our vehicle cancels a transfer whose requests go unanswered for 6 x 250 ms; the link is cut
    for 2 s at item 10, so it does (its cancel is lost too). The client starts the whole transfer
    again when the link is back, reports the restart, and the vehicle held its old mission all along."""
    with one_vehicle_behind_a_relay() as (ep, relay, s):
        old, new = mission(20), mission(40, shift=7)
        s.upload(old)
        held_during_cut = []

        def restore() -> None:
            time.sleep(2.0)
            held_during_cut.append(ep.missions.items())
            relay.loss = 0.0

        def cut(done, total):
            if done == 10 and relay.loss == 0.0 and not held_during_cut:
                relay.loss = 1.0
                threading.Thread(target=restore, daemon=True).start()

        stats = s.upload(new, progress=cut)
        assert stats.restarts >= 1
        assert held_during_cut == [old]
        assert ep.missions.stats.uploads_failed >= 1  # the vehicle gave the first one up
        assert compare_missions(new, ep.missions.items()) == []
        assert compare_missions(new, s.download()) == []


def _mavsdk_run(n_vehicles: int, items: int, loss: float, seed: int) -> tuple[float, list]:
    from rendezvous.testing.mavsdk_vehicles import MavsdkVehicles

    ids = list(range(1, n_vehicles + 1))
    missions = {u: mission(items, shift=u) for u in ids}
    with MavsdkVehicles.create(ids, loss=loss, seed=seed) as fleet:
        jobs = [UploadJob(vehicle_on(u, c), lambda ap, m=missions[u]: Missions(mission=m))
                for u, c in zip(ids, fleet.connections, strict=True)]
        t0 = time.monotonic()
        reports = upload_all(jobs, autopilot="generic", discovery_timeout=10)
        wall = time.monotonic() - t0
        dropped = sum(r.to_vehicle.dropped + r.to_ground.dropped for r in fleet.relays)
    assert dropped > 0
    return wall, reports


def test_mavsdk_mission_raw_server_vehicles_behind_a_lossy_link_all_verify():
    """MAVSDK's vehicle side (an independent implementation) gives a transfer up where ours would
    not; 20 % of the datagrams dropped each way: every upload completes and verifies by download."""
    wall, reports = _mavsdk_run(3, 50, 0.2, seed=5)
    assert [r.error for r in reports if not r.ok] == []
    assert all(r.verified for r in reports)
    assert wall < 30  # a bound against hanging, not a performance target (see `bench upload`)


@pytest.mark.slow
def test_seven_mavsdk_vehicles_at_20_percent_loss_all_verify():
    """The paper's 7 vehicles, missions of the paper V size (126 items), 20 % loss each way. How
    fast is `rendezvous bench upload --vehicle-side mavsdk`'s (target 15 s); this bound only
    catches a hang."""
    wall, reports = _mavsdk_run(7, 126, 0.2, seed=1)
    assert [r.error for r in reports if not r.ok] == []
    assert all(r.verified for r in reports)
    assert wall < 60.0, (wall, [(r.uav, r.restarts, r.upload_s) for r in reports])


def test_downloads_from_mavsdk_survive_duplicated_and_reordered_requests():
    """MAVSDK's server answers only the request after its last answer: a delayed duplicate of an
    earlier request sets it back, and the client walks back to get it going again."""
    from rendezvous.testing.mavsdk_vehicles import MavsdkVehicles

    items = mission(60)
    with MavsdkVehicles.create([1], relay=True, seed=3) as fleet:
        relay = fleet.relays[0]
        link = MavlinkLink(parse_link(fleet.connections[0])).open()
        try:
            s = PymavlinkSession(link, 1)
            s.connect(10)
            s.upload(items)
            relay.loss, relay.duplicate, relay.reorder = 0.2, 0.1, 0.2
            for _ in range(3):
                assert compare_missions(items, s.download()) == []
            assert relay.to_vehicle.delayed + relay.to_ground.delayed > 0
            assert s.client.stats.walked_back > 0  # how it got going again
        finally:
            link.close()
