"""The right mission on the right vehicle: a vehicles file with two UAVs' connections swapped is
caught before anything is uploaded to any vehicle (each vehicle reports where it is; it is
compared with its UAV's planned start), and nothing is started; the right file goes through."""

from __future__ import annotations

import pytest
from rendezvous.mav.gcs.vehicles import vehicles_toml
from rendezvous.mav.missions.geodesy import local_to_geodetic
from rendezvous.mav.vehicle.endpoint import VehicleEndpoint
from rendezvous.planner.assignment import assign
from rendezvous.planner.guess import guess_plan
from rendezvous.planner.plan_io import save_plan
from rendezvous.planner.scenario import load_scenario

from rendezvous.infra.resources import config_path
from rendezvous.testing.standalone import PointVehicle, StandaloneFleet


@pytest.fixture(scope="module")
def plan_path(tmp_path_factory):
    s = load_scenario(config_path("paper-v.toml"))
    plan = guess_plan(s, assign(s))
    path = tmp_path_factory.mktemp("plan") / "plan.json"
    save_plan(plan, path)
    return plan, path


def fleet_at_starts(plan):
    s = plan.scenario
    origin = (s.origin.lat, s.origin.lon, s.origin.alt)
    endpoints = []
    for u in s.uavs:
        lat, lon, alt = local_to_geodetic(u.state[0], u.state[1], u.state[2], origin)
        vehicle = PointVehicle(float(lat), float(lon), float(alt), moving=False, home=origin)
        endpoints.append(VehicleEndpoint(vehicle, u.id))
    return StandaloneFleet(endpoints, [u.id for u in s.uavs], max_seconds=60)


def swapped_file(fleet, path, a, b):
    """A vehicles file of `fleet` with UAVs a and b given each other's connection."""
    entries = {u: (u, ep.connection, ep.system_id) for u, ep in zip(fleet.uav_ids, fleet.endpoints,
                                                                     strict=True)}
    entries[a], entries[b] = (a, *entries[b][1:]), (b, *entries[a][1:])
    path.write_text(vehicles_toml(list(entries.values())))
    return path


def test_swapped_connections_are_caught_before_any_upload(plan_path, tmp_path, run_cli):
    plan, path = plan_path
    with fleet_at_starts(plan) as fleet:
        swapped = swapped_file(fleet, tmp_path / "swapped.toml", 1, 2)
        code, out, err = run_cli("upload", path, "--vehicles", swapped, "--force", "--start", "--quiet")
        assert code == 1
        assert "UAV 1:" in err and "UAV 2's start" in err and "swapped" in err
        assert all(len(ep.missions.items()) == 0 for ep in fleet.endpoints)  # nothing uploaded anywhere
        assert all(ep.vehicle.first_event("start") is None for ep in fleet.endpoints)
        right = tmp_path / "vehicles.toml"
        right.write_text(fleet.vehicles_toml())
        code, out, err = run_cli("upload", path, "--vehicles", right, "--force", "--quiet")
        assert code == 0, err
        assert all(len(ep.missions.items()) > 0 for ep in fleet.endpoints)


def test_the_public_upload_checks_positions_too(plan_path, tmp_path):
    import rendezvous as rz

    plan, _ = plan_path
    with fleet_at_starts(plan) as fleet:
        swapped = swapped_file(fleet, tmp_path / "swapped.toml", 3, 4)
        reports = rz.upload(plan, swapped, force=True, discovery_timeout=5.0)
        assert not any(r.ok for r in reports)
        assert any("UAV 4's start" in r.error for r in reports if r.uav == 3)
        assert all(len(ep.missions.items()) == 0 for ep in fleet.endpoints)
        right = tmp_path / "vehicles.toml"
        right.write_text(fleet.vehicles_toml())
        assert all(r.ok for r in rz.upload(plan, right, force=True, discovery_timeout=5.0))
