"""The MAVSDK backend (mavsdk 4.1 MissionRaw / Action / Telemetry) against our vehicle endpoints on
loopback: every operation, a shared link, and `upload_all(..., backend="mavsdk")` with a start."""

from __future__ import annotations

import pytest
from rendezvous.mav.gcs.compare import compare_missions
from rendezvous.mav.gcs.mavsdk_backend import MavsdkLink, MavsdkSession
from rendezvous.mav.gcs.transfer import DiscoveryError
from rendezvous.mav.gcs.upload import Missions, UploadJob, upload_all
from rendezvous.mav.gcs.vehicles import Vehicle
from rendezvous.mav.links import parse_link
from rendezvous.mav.missions.items import MissionItem

from rendezvous.testing.relay import LossyRelay
from rendezvous.testing.standalone import StandaloneFleet


def mission(n, shift=0):
    items = []
    for k in range(n):
        if k % 3 == 2:
            items.append(MissionItem(seq=k, frame=2, command=178, param1=1.0, param2=21.5, param3=-1.0))
        else:
            items.append(MissionItem(seq=k, frame=6, command=16, current=int(k == 0), param2=6.0,
                                     x=473977420 + 800 * k + shift, y=85455940 - 250 * k, z=150.0 + k))
    return items


@pytest.fixture
def fleet():
    with StandaloneFleet.create(2, max_seconds=90) as f:
        yield f


def test_every_operation(fleet):
    ep = fleet.endpoint(1)
    vehicle = fleet.vehicles[0]
    with MavsdkLink(parse_link(ep.connection)) as link:
        s = MavsdkSession(link, 1)
        try:
            info = s.connect(10)
            assert info.system_id == 1
            fence = [MissionItem(seq=0, frame=0, command=5004, current=1, param1=300.0, x=473970000,
                                 y=85450000, mission_type=1)]
            s.upload(fence, 1)  # fence first: MAVSDK then knows the mission length for set_current
            assert compare_missions(fence, s.download(1)) == []
            assert ep.missions.items(1)[0].param1 == 300.0
            items = mission(30)
            s.upload(items)
            assert compare_missions(items, ep.missions.items()) == []
            assert compare_missions(items, s.download()) == []
            s.set_current(4)
            assert vehicle.current == 4
            assert s.is_armed()
            assert s.start("generic") == 0  # MAVSDK switches to the mission mode (DO_SET_MODE 4/4)
            assert vehicle.mode == "AUTO"
            assert ep.stats.commands[-1][1] == 176
            assert s.home() == pytest.approx(vehicle.home, abs=1e-3)  # MAVSDK keeps float32
            vehicle.armed = False
            s.arm(5)
            assert vehicle.armed
            s.clear()
            assert ep.missions.items() == [] and s.download() == []
        finally:
            s.close()


def test_shared_link_picks_the_system_id(fleet):
    a, b = fleet.endpoint(1), fleet.endpoint(2)
    with LossyRelay([("127.0.0.1", a.port), ("127.0.0.1", b.port)], max_seconds=60) as hub:
        with MavsdkLink(parse_link(hub.connection)) as link:
            sb = MavsdkSession(link, 2)
            try:
                sb.connect(10)
                items = mission(10, shift=9)
                sb.upload(items)
                assert compare_missions(items, b.missions.items()) == [] and a.missions.items() == []
                with pytest.raises(DiscoveryError, match="MAVSDK sees systems: 1, 2"):
                    MavsdkSession(link, 3).connect(1.0)
            finally:
                sb.close()


def test_upload_all_with_start(fleet):
    jobs = []
    for ep in fleet.endpoints:
        m = mission(12, shift=ep.system_id)
        jobs.append(UploadJob(vehicle=Vehicle(uav=ep.system_id, connection=ep.connection,
                                              link=parse_link(ep.connection), system_id=ep.system_id),
                              build=lambda ap, m=m: Missions(mission=m)))
    reports = upload_all(jobs, backend="mavsdk", start=True, discovery_timeout=10)
    assert all(r.ok for r in reports), [r.error for r in reports]
    assert all(r.started and r.start_ack_s is not None for r in reports)
    for ep, job in zip(fleet.endpoints, jobs, strict=True):
        assert compare_missions(job.build("generic").mission, ep.missions.items()) == []
        assert ep.vehicle.mode == "AUTO"
