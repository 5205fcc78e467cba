"""Plan integrity: a converged plan is sound; each forged or damaged plan.json names its fault
(the UAV, the time, the constraint) when re-checked against its own scenario."""

from __future__ import annotations

import copy
import json

import pytest
from rendezvous.planner.hierarchy import PlanOptions, plan
from rendezvous.planner.integrity import plan_faults
from rendezvous.planner.plan_io import plan_from_json, plan_to_json
from rendezvous.planner.scenario import load_scenario
from rendezvous.planner.scp import ScpOptions

from rendezvous.infra.resources import config_path


@pytest.fixture(scope="module")
def sound():
    p = plan(load_scenario(config_path("paper-v-j3cub.toml")))
    assert p.converged
    return plan_to_json(p)


def faults_of(data):
    return plan_faults(plan_from_json(json.loads(json.dumps(data))))


def uav(data, uav_id):
    return next(u for u in data["uavs"] if u["id"] == uav_id)


def test_a_converged_plan_is_sound(sound):
    assert faults_of(sound) == []


def test_another_uavs_trajectory(sound):
    forged = copy.deepcopy(sound)
    one, two = uav(forged, 1), uav(forged, 2)
    for key in one:
        if key not in ("id", "point"):
            two[key] = copy.deepcopy(one[key])
    faults = faults_of(forged)
    kinds = {f.constraint for f in faults}
    assert "start" in kinds and faults[0].uav == 2 and "UAV 2" in str(faults[0])


def test_a_uav_moved_500_m(sound):
    forged = copy.deepcopy(sound)
    u = uav(forged, 4)
    u["x"] = [v + 500.0 for v in u["x"]]
    faults = faults_of(forged)
    assert faults[0].constraint == "start" and faults[0].uav == 4
    dyn = [f for f in faults if f.constraint == "dynamics"]
    assert dyn and dyn[0].uav == 4 and "position 500.0 m off" in str(dyn[0])


def test_nodes_moved_in_the_middle(sound):
    forged = copy.deepcopy(sound)
    u = uav(forged, 6)
    for k in range(10, 20):
        u["y"][k] += 120.0
    faults = faults_of(forged)
    assert [f.constraint for f in faults][:1] == ["dynamics"] and faults[0].uav == 6
    assert 10 * 2.0 <= faults[0].t <= 20 * 2.0


def test_an_obstacle_on_a_path(sound):
    forged = copy.deepcopy(sound)
    u = uav(forged, 3)
    k = len(u["x"]) // 2
    forged["scenario"]["obstacles"].append({"center": [u["x"][k], u["y"][k]], "radius": 40.0})
    faults = faults_of(forged)
    obstacle = [f for f in faults if f.constraint == "obstacle"]
    assert obstacle and obstacle[0].uav == 3 and "inside obstacle" in str(obstacle[0])
    assert abs(obstacle[0].t - u["t"][k]) < 10.0


def test_a_failed_plan_relabelled_converged():
    s = load_scenario(config_path("paper-v-j3cub.toml"))
    options = PlanOptions(max_assignments=1)
    options = PlanOptions(low=type(options.low)(transcription=options.low.transcription,
                                                scp=ScpOptions(max_iterations=2), guess=options.low.guess),
                          max_assignments=1)
    failed = plan(s, options)
    assert not failed.converged
    data = plan_to_json(failed)
    data["status"] = "converged"
    faults = faults_of(data)
    assert faults, "an unconverged plan must show why"
    assert {f.constraint for f in faults} & {"dynamics", "formation", "separation", "obstacle", "zone"}


def test_a_point_given_twice_or_a_wild_node(sound):
    forged = copy.deepcopy(sound)
    uav(forged, 2)["point"] = uav(forged, 1)["point"]
    assert faults_of(forged)[0].constraint == "assignment"
    forged = copy.deepcopy(sound)
    uav(forged, 5)["V"][7] = 400.0
    faults = faults_of(forged)
    assert {"dynamics", "bounds"} <= {f.constraint for f in faults}
    assert all(f.uav == 5 for f in faults if f.uav is not None)
