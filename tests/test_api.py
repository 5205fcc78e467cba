"""The public API as the README shows it: load, plan, build and write missions, fly, read the
typed report (a 3-UAV cut of the paper V J3Cub case to keep it short); the report round-trips
through its JSON form."""

from __future__ import annotations

import json

import rendezvous as rz


def test_the_readme_flow(tmp_path):
    scenario = rz.load_scenario(rz.config_path("paper-v-j3cub.toml")).first(3)
    plan = rz.plan(scenario)
    assert plan.converged, plan.status
    missions = rz.build_missions(plan)
    assert sorted(missions) == [1, 2, 3]
    files = rz.write_missions(plan, missions, tmp_path / "missions", "qgc")
    assert sorted(p.name for p in files) == ["uav1.plan", "uav2.plan", "uav3.plan"]
    result = rz.fly(scenario, tmp_path / "flight", plan=plan, options=rz.FlyOptions(quiet=True))
    report = rz.Report.from_json(result.report)
    assert report.passed == result.passed
    assert set(report.uavs) == {1, 2, 3} and report.arrival_spread_s < 0.5
    on_disk = json.loads((tmp_path / "flight" / "report.json").read_text())
    assert rz.Report.from_json(on_disk).to_json() == on_disk
