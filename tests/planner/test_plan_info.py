"""The typed plan information: each piece to its JSON and back, in plan.json's key order."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from rendezvous.planner.plan_info import INFO_KEYS, Attempt, FineCheckSummary, PlanInfo
from rendezvous.planner.status import PlanStatus

DATA = Path(__file__).parent / "data"


def recorded() -> dict:
    data = json.loads((DATA / "plan-not-converged.json").read_text())
    return {k: data[k] for k in INFO_KEYS if k in data}


def test_every_piece_round_trips_through_its_json():
    raw = recorded()
    info = PlanInfo.from_json(raw)
    assert info.to_json() == raw and list(info.to_json()) == list(raw) == list(INFO_KEYS)
    fc = FineCheckSummary.from_json(raw["fine_check"])
    assert fc.to_json() == raw["fine_check"] and fc == info.fine_check
    attempt = Attempt.from_json(raw["attempts"][0])
    assert attempt.status is PlanStatus.MAX_ITERATIONS and attempt.rank == 1
    assert attempt.to_json() == raw["attempts"][0]
    assert info.formation_reference == tuple(raw["formation_reference"])
    assert info.diagnosis == tuple(raw["diagnosis"])


def test_keys_come_out_in_plan_json_order_whatever_the_order_given():
    info = PlanInfo(diagnosis=("why",), solver="clarabel", objective_kind="l2",
                    other={"zz_later": 1, "trust_rule": "kept raw"})
    assert list(info.to_json()) == ["objective_kind", "solver", "trust_rule", "diagnosis", "zz_later"]
    assert info.to_json()["trust_rule"] == "kept raw"
    assert PlanInfo().to_json() == {}


@pytest.mark.parametrize("key, value", [
    ("fine_check", {"dt": 0.05}), ("attempts", [{"rank": 1}]), ("course_turns", ["a"]),
    ("solver", 3), ("diagnosis", [1, 2]), ("violations", []), ("planning_separation_m", True),
])
def test_a_value_of_another_shape_is_kept_raw(key, value):
    info = PlanInfo.from_json({key: value})
    assert getattr(info, key) is None and info.other == {key: value}
    assert info.to_json() == {key: value}


def test_fine_check_summary_insists_on_its_keys():
    raw = recorded()["fine_check"]
    with pytest.raises(KeyError):
        FineCheckSummary.from_json({**raw, "extra_key": 1})
    with pytest.raises(KeyError):
        FineCheckSummary.from_json({k: v for k, v in raw.items() if k != "dt"})
