"""`rendezvous campaign` on a short two-UAV case (tests/workflows/campaign_scenario.toml, every
dispersion on): the local engine through the CLI, the same seed on a local Ray instance, a campaign
killed with SIGKILL mid-way and resumed, a run that raises; all compared row by row."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from rendezvous.cli.campaign import load_spec
from rendezvous.workflows.campaign import (
    CampaignOptions,
    read_stream,
    run_campaign,
)
from rendezvous.workflows.campaign_stats import tail_figures, wilson_interval

ROOT = Path(__file__).resolve().parents[2]
PAIR = ROOT / "tests" / "workflows" / "campaign_scenario.toml"
RUNS = 2


def table(out: Path) -> list[dict[str, str]]:
    """runs.csv without the columns that depend on where and how fast a run went."""
    with open(out / "runs.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    volatile = ("wall_", "cpu_", "worker")
    return [{k: v for k, v in r.items() if not k.startswith(volatile)} for r in rows]


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    from rendezvous.cli.main import main

    out = tmp_path_factory.mktemp("campaign") / "local"
    code = main(["campaign", str(PAIR), "--runs", str(RUNS), "--out", str(out), "--workers", "2",
                 "--keep-worst", "1", "--quiet"])
    return out, code


def test_local_campaign_writes_table_summary_pictures_and_worst_folder(local):
    out, code = local
    s = json.loads((out / "summary.json").read_text())
    assert code == (0 if s["passed"] == RUNS else 1)
    rows = table(out)
    assert [int(r["run"]) for r in rows] == list(range(RUNS))
    assert all(r["status"] == "flown" for r in rows)
    assert {"wind_speed_mps", "wind_from_deg", "turbulence", "uav1_dx_m", "uav2_mass_pct",
            "arrival_spread_s", "formation_error_max_m", "min_separation_m", "separation_pass",
            "pass"} <= set(rows[0])
    assert s["runs"] == RUNS and s["errors"] == 0
    lo, hi = s["pass_rate_ci95"]
    assert lo <= s["pass_rate"] <= hi
    for name in ("arrival_spread_s", "formation_error_max_m", "min_separation_m"):
        f = s["figures"][name]
        vals = [float(r[name]) for r in rows]
        worst = min(vals) if name == "min_separation_m" else max(vals)
        assert f["worst"] == pytest.approx(worst) and f["n"] == RUNS
    for pic in ("histograms.png", "cdf.png", "polar.png", "worst.png"):
        assert (out / pic).stat().st_size > 5000
    (w,) = s["worst_runs"]
    folder = out / w["folder"]
    for name in ("plan.json", "plan.png", "missions", "flight.csv", "report.json", "flight.png",
                 "draw.json"):
        assert (folder / name).exists(), name
    assert s["replay_mismatches"] == []  # the worst run flown again reproduces its row
    report = json.loads((folder / "report.json").read_text())
    row = rows[w["run"]]
    assert float(row["arrival_spread_s"]) == pytest.approx(report["arrival_spread_s"], rel=1e-12)


def test_replay_writes_one_runs_fly_folder_with_the_same_figures(local, run_cli):
    out, _ = local
    code, stdout, stderr = run_cli("campaign", PAIR, "--out", out, "--replay", "1")
    assert code in (0, 1), stderr
    rep = json.loads((out / "replay" / "run-000001" / "report.json").read_text())
    row = table(out)[1]
    assert float(row["min_separation_m"]) == pytest.approx(rep["min_separation_m"]["value"], rel=1e-12)
    assert float(row["formation_error_max_m"]) == pytest.approx(rep["formation_error_m"]["max"], rel=1e-12)


def test_ray_engine_gives_the_same_table_for_the_same_seed(local, tmp_path):
    pytest.importorskip("ray", reason="Ray is in the test extra: pip install -e '.[test]'")
    out, _ = local
    spec = load_spec(PAIR, None, None, False)
    s = run_campaign(spec, RUNS, tmp_path / "ray", CampaignOptions(engine="ray", workers=2, keep_worst=0,
                                                                  pictures=False, quiet=True,
                                                                  source=str(PAIR)))
    assert s["throughput"]["engine"] == "ray"
    assert table(tmp_path / "ray") == table(out)


def test_killed_campaign_resumes_to_the_same_table_without_redoing_finished_runs(local, tmp_path):
    ref, _ = local
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "rendezvous.cli.main", "campaign", str(PAIR), "--runs", str(RUNS),
           "--out", str(out), "--workers", "1", "--quiet", "--no-pictures"]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 180
        while len(read_stream(out)) < 1:
            assert proc.poll() is None, "the campaign ended before it could be killed"
            assert time.monotonic() < deadline
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the campaign and its worker pool
        proc.wait()
    before = read_stream(out)
    assert 1 <= len(before) < RUNS and not (out / "summary.json").exists()
    with open(out / "runs.jsonl", "a") as f:  # as if killed in the middle of writing a line
        f.write('{"run": 2, "status": "fl')
    spec = load_spec(PAIR, None, None, False)
    s = run_campaign(spec, RUNS, out, CampaignOptions(workers=1, resume=True, keep_worst=0,
                                                      pictures=False, quiet=True, source=str(PAIR)))
    assert s["throughput"]["runs_this_session"] == RUNS - len(before)
    after = read_stream(out)
    for i, row in before.items():
        assert after[i] == row  # finished runs were not redone
    assert table(out) == table(ref)
    # without --resume a campaign folder is never overwritten
    from rendezvous.infra.errors import InputError

    with pytest.raises(InputError, match="--resume"):
        run_campaign(spec, RUNS, out, CampaignOptions(workers=1, quiet=True, source=str(PAIR)))
    # nor resumed as another campaign
    with pytest.raises(InputError, match="seed"):
        run_campaign(replace(spec, seed=99, dispersions=replace(spec.dispersions, seed=99)), RUNS, out,
                     CampaignOptions(workers=1, resume=True, quiet=True, source=str(PAIR)))


def test_a_run_that_raises_is_recorded_with_its_error(local, tmp_path):
    ref, _ = local
    spec = replace(load_spec(PAIR, None, None, False), fail_runs=(0,))
    s = run_campaign(spec, 2, tmp_path / "err", CampaignOptions(workers=1, keep_worst=0, pictures=False,
                                                                quiet=True, source=str(PAIR)))
    rows = table(tmp_path / "err")
    assert rows[0]["status"] == "error" and rows[0]["pass"] == "false"
    assert rows[0]["error"] == "InjectedFailure: run 0 was asked to fail"
    assert "campaign_run.py" in read_stream(tmp_path / "err")[0]["traceback"]
    assert rows[0]["wind_speed_mps"] == table(ref)[0]["wind_speed_mps"]  # its draw is kept
    assert rows[1] == table(ref)[1]  # the others carry on, unchanged
    assert s["errors"] == 1 and s["errors_list"][0]["run"] == 0 and s["runs"] == 2
    assert s["pass_rate"] <= 0.5


def test_wilson_interval_and_tail_figures():
    assert wilson_interval(0, 0) == (0.0, 1.0)
    lo, hi = wilson_interval(190, 200)  # 95 %: the textbook Wilson interval 0.910 .. 0.973
    assert lo == pytest.approx(0.9102, abs=5e-4) and hi == pytest.approx(0.9727, abs=5e-4)
    lo, hi = wilson_interval(10, 10)
    assert hi == pytest.approx(1.0) and lo == pytest.approx(0.7225, abs=5e-4)
    f = tail_figures(list(range(1, 101)), "max")
    assert f["worst"] == 100 and f["p95"] == pytest.approx(95.05) and f["p50"] == pytest.approx(50.5)
    g = tail_figures(list(range(1, 101)), "min")
    assert g["worst"] == 1 and g["p95"] == pytest.approx(5.95)


@pytest.mark.slow
def test_mavlink_campaign_uploads_through_a_lossy_link_and_replays_identically(tmp_path, run_cli):
    d = tmp_path / "mav.toml"
    d.write_text("[campaign]\nseed = 3\n[campaign.initial]\nposition = 10.0\n"
                 "[campaign.wind]\nspeed = [0.0, 2.0]\n[campaign.link]\nloss = 0.2\n")
    out = tmp_path / "mav"
    code, stdout, stderr = run_cli("campaign", PAIR, "--dispersions", d, "--mavlink", "--runs", "2",
                                   "--workers", "1", "--out", out, "--keep-worst", "1", "--quiet")
    s = json.loads((out / "summary.json").read_text())
    rows = table(out)
    assert all(r["status"] == "flown" for r in rows), rows
    assert all(int(r["upload_attempts"]) >= 2 for r in rows)  # one mission per UAV, verified
    assert s["replay_mismatches"] == [] and code == (0 if s["passed"] == 2 else 1)
    folder = out / s["worst_runs"][0]["folder"]
    assert (folder / "missions" / "uav1.plan").is_file() and (folder / "flight.png").is_file()


def test_nominal_mode_with_a_uav_lost_in_flight():
    import numpy as np
    from rendezvous.planner.dispersions import load_dispersions

    from rendezvous.workflows.campaign import nominal_plan
    from rendezvous.workflows.campaign_run import CampaignSpec, fly_run

    base = load_spec(PAIR, None, None, False)
    d = load_dispersions({"mode": "nominal", "initial": {"position": 20.0},
                          "uav_loss": {"probability": 1.0, "after": [10.0, 20.0]}}, "<test>")
    spec = nominal_plan(CampaignSpec(base.scenario, d, 5))
    res = fly_run(spec, 0)
    assert res.plan is spec.nominal_plan  # flown from the dispersed states, not replanned
    start = {tr.id: tr.states[0, :2] for tr in res.plan.trajectories}
    flown0 = {u.id: np.array(u.position[:2]) for u in res.flown.uavs}
    assert all(np.linalg.norm(start[u] - flown0[u]) > 1.0 for u in start)
    lost, at = res.draw.lost_uav, res.draw.lost_at
    assert lost in (1, 2) and 10.0 <= at <= 20.0
    r = res.report
    assert r["lost_uav"] == {"uav": lost, "t_s": at}
    assert set(r["arrival_time_s"]) == {str(u) for u in (1, 2) if u != lost}  # survivors only
    before = res.log.t <= at + 1e-9
    p = res.log.positions[before]
    sep = float(np.linalg.norm(p[:, 0] - p[:, 1], axis=1).min())  # the pair, until the loss
    assert r["min_separation_m"]["value"] == pytest.approx(sep, rel=1e-9)
    assert r["checks"]["separation"]["pass"] == (sep >= 100.0)


def test_an_unknown_airframe_is_refused_before_any_run(tmp_path, run_cli):
    bad = tmp_path / "bad.toml"
    bad.write_text(PAIR.read_text().replace('airframe = "J3Cub"', 'airframe = "Nope"'))
    out = tmp_path / "out"
    code, _, stderr = run_cli("campaign", bad, "--runs", "1", "--out", out, "--workers", "1",
                              "--quiet")
    assert code == 2 and stderr.count("\n") == 1, stderr
    assert f"{bad}: sim.airframe: unknown airframe 'Nope'" in stderr
    assert not out.exists()


@pytest.mark.parametrize("extra", [("--runs", "1"), ("--replay", "0")])
def test_out_that_is_a_file_is_refused_before_any_run(tmp_path, run_cli, extra):
    a_file = tmp_path / "a-file"
    a_file.write_text("keep")
    code, _, stderr = run_cli("campaign", PAIR, *extra, "--out", a_file, "--workers", "1", "--quiet")
    assert code == 2 and stderr.count("\n") == 1 and "Traceback" not in stderr, stderr
    assert str(a_file) in stderr and "is a file, not a folder" in stderr
    assert a_file.read_text() == "keep"
