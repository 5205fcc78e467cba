"""The generated suite: reproducible families covering the issue's ranges, the J3Cub limits as in
its config, the time slack from tight to loose; a few small cases planned end to end (the 20-case
subset and the NLP column are slow)."""

from __future__ import annotations

import csv
import json
import math
import tomllib

import numpy as np
import pytest
from rendezvous.planner.assignment import assign

from rendezvous.testing.generate import FAMILIES, J3CUB_LIMITS, suite_case, suite_case_dict

SMALL = (6, 13, 22)  # 3, 3 and 2 UAVs: a few seconds each


def test_cases_are_reproducible_and_independent_of_each_other():
    assert suite_case_dict(17, 3) == suite_case_dict(17, 3)
    assert suite_case_dict(17, 3) != suite_case_dict(17, 4)
    assert suite_case_dict(17, 3) != suite_case_dict(18, 3)


def test_families_cover_the_ranges():
    cases = [suite_case(i, 0) for i in range(100)]
    assert {c.family for c in cases} == set(FAMILIES)
    ns = [c.scenario.n for c in cases]
    assert min(ns) == 2 and max(ns) == 20
    assert {c.tags["shape"] for c in cases} == {"V", "line", "column", "custom"}
    assert {c.tags["limits"] for c in cases} == {"paper", "j3cub"}
    assert any(c.tags["wind"] for c in cases) and not all(c.tags["wind"] for c in cases)
    assert max(len(c.scenario.obstacles) for c in cases) >= 3
    assert len({c.scenario.final.course for c in cases}) > 50
    for c in cases:
        if c.family == "spacing=R":  # neighbours exactly at the separation
            offs = c.scenario.formation.offsets
            d = np.linalg.norm(offs[:, None] - offs[None], axis=-1)
            d[np.diag_indices(len(d))] = np.inf
            assert d.min() == pytest.approx(c.scenario.separation)


def test_j3cub_limits_are_the_configs(configs):
    data = tomllib.loads((configs / "paper-v-j3cub.toml").read_text())
    assert data["limits"] == J3CUB_LIMITS


def test_time_slack_runs_from_tight_to_loose():
    for i in range(100):
        c = suite_case(i, 0)
        s = c.scenario
        # the generator assigns before it knows the time (at 100 s, as its file form starts)
        longest = max(p.length for p in assign(s.with_changes(rendezvous_time=100.0)).paths)
        vlo, vhi = s.limits.planning_speed
        tight = longest / (0.9 * vhi - math.hypot(*s.wind))
        loose = 1.4 * longest / vlo
        assert s.rendezvous_time == pytest.approx(tight + c.tags["slack"] * (loose - tight), abs=0.2)
        if c.family == "tight":
            assert c.tags["slack"] <= 0.1
        if c.family == "loose":
            assert c.tags["slack"] >= 0.9


def test_small_cases_plan_and_the_verb_writes_its_table(run_cli, tmp_path):
    from rendezvous.planner.hierarchy import PlanOptions

    from rendezvous.bench.suite import run_case

    for i in SMALL[1:]:
        row = run_case(suite_case(i, 0), PlanOptions(), None)
        assert row["status"] == "converged", row["reason"]
    code, out, err = run_cli("bench", "suite", "--cases", 1, "--start", SMALL[0], "--out", tmp_path)
    assert code == 0
    assert "converged" in out and "family" in out
    rows = list(csv.DictReader((tmp_path / "suite.csv").open()))
    assert len(rows) == 1 and rows[0]["case"] == str(SMALL[0])
    record = json.loads((tmp_path / "suite.json").read_text())
    assert record["summary"]["total"]["cases"] == 1
    assert "bench suite: case" in err  # progress


@pytest.mark.slow
def test_twenty_case_subset_converges_or_names_the_reason():
    from rendezvous.planner.hierarchy import PlanOptions

    from rendezvous.bench.suite import run_case

    rows = [run_case(suite_case(i, 0), PlanOptions(), None) for i in range(20)]
    for r in rows:
        assert r["status"] == "converged" or r["reason"]
    assert sum(r["status"] == "converged" for r in rows) >= 17


@pytest.mark.slow
def test_nlp_column_on_a_small_case():
    pytest.importorskip("casadi")
    from rendezvous.planner.hierarchy import PlanOptions

    from rendezvous.bench.suite import run_case

    row = run_case(suite_case(SMALL[1], 0), PlanOptions(), 60.0)
    assert row["nlp_feasible"], row["nlp_status"]
    assert 0.8 < row["ratio"] < 1.1
    assert isinstance(row["nlp_fine_ok"], bool) and isinstance(row["nlp_fine_failures"], list)
    assert row["nlp_fine_ok"] == (row["nlp_fine_failures"] == [])


def test_the_summary_counts_the_nlp_solutions_that_pass_our_fine_grid_check():
    from rendezvous.bench.suite import summarize

    def row(case, status, nlp, fine=None):
        r = {"case": case, "family": "V", "n": 3, "status": status, "reason": "", "time_s": 1.0,
             "cpu_s": 1.0, "nlp_feasible": nlp, "nlp_time_s": 2.0, "nlp_cpu_s": 2.0, "ratio": 1.0}
        if fine is not None:
            r["nlp_fine_ok"] = fine
        return r

    s = summarize([row(0, "converged", True, True), row(1, "trust_region_collapsed", True, False),
                   row(2, "converged", True, True), row(3, "converged", False)])
    t = s["total"]
    assert (t["nlp_solved"], t["converged_of_nlp_solved"]) == (3, 2)
    assert (t["nlp_solved_fine"], t["converged_of_nlp_solved_fine"]) == (2, 2)
    assert s["converged_fraction_of_nlp_solved_fine"] == 1.0


def test_the_speedups_compare_the_same_cases_and_show_the_nlps_threads():
    from rendezvous.bench.suite import summarize, table

    def row(case, n, time_s, nlp=None):
        r = {"case": case, "family": "V", "n": n, "status": "converged", "reason": "",
             "time_s": time_s, "cpu_s": time_s, "nlp_feasible": None, "ratio": None}
        if nlp is not None:  # (wall, CPU) of the NLP
            r.update(nlp_feasible=True, nlp_time_s=nlp[0], nlp_cpu_s=nlp[1], ratio=1.0)
        return r

    # two small cases with the NLP, two large ones without: the large ones' times stay out
    s = summarize([row(0, 3, 0.5, (10.0, 15.0)), row(1, 4, 0.5, (10.0, 15.0)),
                   row(2, 20, 9.0), row(3, 20, 9.0)])
    assert s["speedup_median"] == pytest.approx(20.0)
    assert s["cpu_speedup_median"] == pytest.approx(30.0)
    assert s["total"]["nlp_cpu_per_wall"] == pytest.approx(1.5)
    assert "20.0x wall, 30.0x CPU on the NLP cases (target 20x; IPOPT 1.50 CPU s per wall s)" in (
        table([], s))
