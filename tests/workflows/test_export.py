"""`export` and `upload` refuse a plan that fails its check against its own scenario (exit 2, one
line naming the UAV, the time and the constraint, nothing written, no connection made); with
--force they go ahead and still print the reason."""

from __future__ import annotations

import copy
import json

import pytest
from rendezvous.planner.hierarchy import plan
from rendezvous.planner.plan_io import plan_to_json
from rendezvous.planner.scenario import load_scenario

from rendezvous.infra.resources import config_path
from rendezvous.testing.standalone import StandaloneFleet

# the vehicles here do not sit at their UAVs' planned starts (that check is tested on its own)
UPLOAD = ("upload", "--no-position-check")


@pytest.fixture(scope="module")
def sound():
    p = plan(load_scenario(config_path("paper-v-j3cub.toml")))
    assert p.converged
    return plan_to_json(p)


def swapped(sound):
    """UAV 2 given UAV 1's trajectory."""
    forged = copy.deepcopy(sound)
    one = next(u for u in forged["uavs"] if u["id"] == 1)
    two = next(u for u in forged["uavs"] if u["id"] == 2)
    for key in one:
        if key not in ("id", "point"):
            two[key] = copy.deepcopy(one[key])
    return forged


def test_export_refuses_a_forged_plan_and_force_says_why(sound, tmp_path, run_cli):
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(swapped(sound)))
    code, out, err = run_cli("export", path, "--out", tmp_path / "missions")
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in err
    assert "plan.json: uavs:" in lines[0] and "UAV 2" in lines[0] and "at t = 0 s" in lines[0]
    assert not (tmp_path / "missions").exists()
    code, out, err = run_cli("export", path, "--out", tmp_path / "missions", "--force")
    assert code == 0 and "warning" in err and "UAV 2" in err
    assert (tmp_path / "missions" / "uav2.plan").is_file()


def test_upload_refuses_before_connecting(sound, tmp_path, run_cli):
    forged = copy.deepcopy(sound)
    forged["scenario"]["obstacles"].append({"center": [forged["uavs"][0]["x"][20],
                                                       forged["uavs"][0]["y"][20]], "radius": 30.0})
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(forged))
    with StandaloneFleet.create(7, moving=False, max_seconds=30) as fleet:
        vehicles = tmp_path / "vehicles.toml"
        from rendezvous.mav.gcs.vehicles import vehicles_toml

        vehicles.write_text(vehicles_toml([(u, ep.connection, ep.system_id)
                                           for u, ep in zip(fleet.uav_ids, fleet.endpoints, strict=True)]))
        code, out, err = run_cli(*UPLOAD, path, "--vehicles", vehicles, "--quiet")
        assert code == 2 and len(err.strip().splitlines()) == 1
        assert "obstacle" in err and f"UAV {forged['uavs'][0]['id']}" in err
        assert all(len(ep.missions.items()) == 0 for ep in fleet.endpoints)


def test_a_sound_plan_exports_without_a_word(sound, tmp_path, run_cli):
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(sound))
    code, out, err = run_cli("export", path, "--out", tmp_path / "m")
    assert code == 0 and "warning" not in err
