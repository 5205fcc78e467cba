"""The plan file: plans written before the typed plan information load and are written back byte
for byte; unknown keys and shapes survive; a bad status is refused with its field."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
from rendezvous.planner.assignment import assign
from rendezvous.planner.guess import guess_plan
from rendezvous.planner.plan_info import Attempt, FineCheckSummary, PlanInfo
from rendezvous.planner.plan_io import Plan, load_plan, plan_from_json, plan_to_json, save_plan
from rendezvous.planner.scenario import load_scenario
from rendezvous.planner.status import PlanStatus

from rendezvous.infra.errors import PlanError

DATA = Path(__file__).parent / "data"  # plan.json files written by the planner before PlanInfo


@pytest.mark.parametrize("name", ["plan-converged.json", "plan-not-converged.json"])
def test_an_earlier_plan_file_loads_typed_and_is_written_back_byte_for_byte(tmp_path, name):
    plan = load_plan(DATA / name)
    info = plan.info
    assert isinstance(plan.status, PlanStatus) and isinstance(info.fine_check, FineCheckSummary)
    assert info.attempts and all(isinstance(a, Attempt) for a in info.attempts)
    assert info.objective_kind == "l2" and info.trust_rule == "paper" and not info.other
    if plan.converged:
        assert info.diagnosis is None and info.attempts[0].diagnosis is None
    else:
        assert plan.status is PlanStatus.MAX_ITERATIONS and info.diagnosis
        assert all(a.diagnosis for a in info.attempts)
    save_plan(plan, tmp_path / "plan.json")
    assert (tmp_path / "plan.json").read_bytes() == (DATA / name).read_bytes()


def test_unknown_keys_and_unrecognised_shapes_are_kept_as_read(tmp_path):
    data = json.loads((DATA / "plan-converged.json").read_text())
    data["fine_check"] = {"dt": 0.05, "from_another_version": True}
    data["attempts"] = "not a list"
    data["campaign"] = {"run": 7}
    plan = plan_from_json(data)
    assert plan.info.fine_check is None and plan.info.attempts is None
    assert plan.info.other == {"fine_check": data["fine_check"], "attempts": "not a list",
                               "campaign": {"run": 7}}
    assert plan.info.objective_kind == "l2"
    assert plan_to_json(plan) == data
    assert list(plan_to_json(plan)) == list(data)  # in the same order


def test_a_status_this_version_does_not_know_is_refused_naming_the_field(tmp_path):
    data = json.loads((DATA / "plan-converged.json").read_text())
    data["status"] = "infeasible"
    (tmp_path / "plan.json").write_text(json.dumps(data))
    with pytest.raises(PlanError) as err:
        load_plan(tmp_path)
    assert err.value.key == "status" and "'infeasible'" in str(err.value)
    assert "fine_check_failed" in str(err.value)


def test_a_plan_is_frozen_and_takes_its_status_as_the_json_string(configs):
    s = load_scenario(configs / "paper-v.toml").first(2)
    p = guess_plan(s, assign(s))
    assert p.status is PlanStatus.INITIAL_GUESS and p.info == PlanInfo(initial_guess="dubins")
    assert plan_to_json(p)["initial_guess"] == "dubins" and "fine_check" not in plan_to_json(p)
    again = Plan(scenario=s, status="converged", objective=0.0, trajectories=p.trajectories)
    assert again.status is PlanStatus.CONVERGED and again.converged
    with pytest.raises(dataclasses.FrozenInstanceError):
        again.status = PlanStatus.SOLVER_FAILED
    with pytest.raises(ValueError):
        Plan(scenario=s, status="infeasible", objective=0.0, trajectories=p.trajectories)


def _edited(edit):  # noqa: ANN001
    data = json.loads((DATA / "plan-converged.json").read_text())
    edit(data)
    return data


@pytest.mark.parametrize("edit, key", [
    (lambda d: d["uavs"][0]["x"].__setitem__(3, "a"), "uavs[0].x"),
    (lambda d: d["uavs"][0]["u1"].__setitem__(0, {"a": 1}), "uavs[0].u1"),
    (lambda d: d["uavs"][0]["x"].__setitem__(3, 1e300), "uavs[0].x"),  # no overflow warnings
    (lambda d: d["uavs"][0].__setitem__("point", "P2"), "uavs[0].point"),
    (lambda d: d["uavs"][0].__setitem__("point", None), "uavs[0].point"),
    (lambda d: d["uavs"][0].__setitem__("id", [1]), "uavs[0].id"),
    (lambda d: d.__setitem__("timing", None), "timing"),
    (lambda d: d.__setitem__("iterations", 3), "iterations"),
])
def test_a_hand_edited_plan_of_wrong_shapes_is_refused_naming_the_field(tmp_path, run_cli, edit, key):
    data = _edited(edit)
    with pytest.raises(PlanError) as err:
        plan_from_json(data, "plan.json")
    assert err.value.key == key, str(err.value)
    (tmp_path / "plan.json").write_text(json.dumps(data))
    code, _, stderr = run_cli("export", tmp_path / "plan.json", "--out", tmp_path / "out")
    assert code == 2 and stderr.count("\n") == 1 and "Traceback" not in stderr, stderr
    assert f"{tmp_path / 'plan.json'}: {key}: expected" in stderr
    assert not (tmp_path / "out").exists()
