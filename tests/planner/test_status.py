"""Statuses: the enums' values are the strings plan.json holds, and docs/planner.md documents
exactly the values the planner returns."""

from __future__ import annotations

import json
import re
from pathlib import Path

from rendezvous.planner.status import PlanStatus, ScpStatus

DOC = Path(__file__).resolve().parents[2] / "docs" / "planner.md"


def documented() -> list[str]:
    text = DOC.read_text()
    section = text.split("## Statuses", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"^\| `([^`]+)` \|", section, flags=re.M)


def test_the_documented_statuses_are_the_returned_ones():
    assert documented() == [v.value for v in PlanStatus]
    assert {v.value for v in ScpStatus} <= {v.value for v in PlanStatus}
    assert all(PlanStatus.of(v).value == v.value for v in ScpStatus)


def test_a_status_is_its_string_in_json_text_and_repr():
    s = PlanStatus.FINE_CHECK_FAILED
    assert s == "fine_check_failed" and f"{s}" == "fine_check_failed" and str(s) == s.value
    assert repr(s) == "'fine_check_failed'"  # messages quoting a status read as before
    assert json.dumps({"status": s}) == '{"status": "fine_check_failed"}'
    assert PlanStatus("initial-guess") is PlanStatus.INITIAL_GUESS
