"""`rendezvous fly` end to end: the paper V J3Cub case planned, exported, uploaded over MAVLink
(pymavlink, verified by download) into the SITL fleet, flown and reported, through the real CLI.

The report's figures are recomputed here from flight.csv (10 Hz), the exported missions and
plan.json alone, by other means than rendezvous.sim.report (parabola through the squared distances for the
arrival, brute-force pair distances), and compared with report.json. A deliberately bad plan (two
UAVs' trajectories swapped after planning) is flown too and must fail, saying so. Input errors and
Ctrl-C leave nothing behind. The other configs, MAVSDK and unknown wind are under `-m slow`.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from rendezvous.mav.missions.build import build_missions
from rendezvous.mav.missions.formats import read_qgc_plan
from rendezvous.mav.missions.items import CMD_NAV_WAYPOINT
from rendezvous.planner.plan_io import load_plan
from rendezvous.sim.flightlog import CONTRACT_FIELDS
from rendezvous.sim.localframe import LocalFrame

from rendezvous.cli.main import main

ROOT = Path(__file__).resolve().parents[2]
V_CONFIG = ROOT / "configs" / "paper-v-j3cub.toml"
REPORT_KEYS = ("format", "pass", "checks", "arrival_time_s", "arrival_spread_s", "formation_error_m",
               "min_separation_m", "min_obstacle_clearance_m", "tracking_error_m", "wall_time_s")


def run(*args):
    """The CLI in-process: (exit status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in args])
        except SystemExit as exc:
            code = int(exc.code or 0)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    out = tmp_path_factory.mktemp("fly") / "v"
    t0 = time.perf_counter()
    code, stdout, stderr = run("fly", V_CONFIG, "--out", out)
    return {"out": out, "code": code, "stdout": stdout, "stderr": stderr,
            "wall": time.perf_counter() - t0}


def read_flight(path):
    header = path.read_text().splitlines()[0].split(",")
    data = np.genfromtxt(path, delimiter=",", skip_header=1)
    return header, data


def recompute(out: Path):
    """Every figure of the report, from flight.csv, plan.json and missions/ only."""
    plan = load_plan(out / "plan.json")
    sc = plan.scenario
    header, data = read_flight(out / "flight.csv")
    col = {n: header.index(n) for n in header}
    ids = [tr.id for tr in plan.trajectories]
    t = np.unique(data[:, col["t_s"]])
    pos = np.empty((len(t), len(ids), 3))
    seq = np.empty((len(t), len(ids)))
    for i, u in enumerate(ids):
        rows = data[data[:, col["uav"]] == u]
        assert np.array_equal(rows[:, col["t_s"]], t)
        pos[:, i] = rows[:, [col["x_m"], col["y_m"], col["h_m"]]]
        seq[:, i] = rows[:, col["mission_seq"]]
    fig = {"t": t, "pos": pos, "seq": seq, "plan": plan, "arrival": {}, "rdv_seq": {}}
    for i, tr in enumerate(plan.trajectories):
        d2 = np.sum((pos[:, i] - tr.states[-1, :3]) ** 2, axis=1)
        k = int(np.argmin(d2))
        if 0 < k < len(t) - 1:
            a, b, c = np.polyfit(t[k - 1:k + 2] - t[k], d2[k - 1:k + 2], 2)
            fig["arrival"][tr.id] = t[k] - b / (2 * a)
        else:  # still approaching when the log ends (or from its start): the closest sample
            fig["arrival"][tr.id] = t[k]
        # the rendezvous item: the mission's waypoint at the plan's last node
        items = read_qgc_plan(out / "missions" / f"uav{tr.id}.plan").items
        frame = LocalFrame(sc.origin.lat, sc.origin.lon, sc.origin.alt)
        lat, lon, _ = frame.to_geodetic(*tr.states[-1, :3])
        nav = [it for it in items if it.command == CMD_NAV_WAYPOINT and it.seq > 0]
        best = min(nav, key=lambda it: (it.x / 1e7 - lat) ** 2 + ((it.y / 1e7 - lon) * 0.67) ** 2)
        fig["rdv_seq"][tr.id] = best.seq
    k_f = int(np.argmin(np.abs(t - sc.rendezvous_time)))
    assert abs(t[k_f] - sc.rendezvous_time) < 1e-6  # a sample at the rendezvous time
    offs = sc.formation.offsets[[tr.point - 1 for tr in plan.trajectories]]
    diff = pos[k_f] - offs
    resid = np.linalg.norm(diff - diff.mean(axis=0), axis=1)
    fig["formation"] = resid
    d = np.linalg.norm(pos[:, :, None] - pos[:, None, :], axis=-1)
    d[:, np.arange(len(ids)), np.arange(len(ids))] = np.inf
    fig["separation"] = float(d.min())
    clr = [np.hypot(pos[:, :, 0] - o.center[0], pos[:, :, 1] - o.center[1]) - o.radius for o in sc.obstacles]
    fig["clearance"] = float(np.min(clr))
    node_err = []
    for i, tr in enumerate(plan.trajectories):
        kn = [int(np.argmin(np.abs(t - tn))) for tn in tr.t]
        node_err.append(np.linalg.norm(pos[kn, i] - tr.states[:, :3], axis=1))
    fig["node_error"] = node_err
    return fig


def assert_report_matches_log(out: Path, stdout: str, code: int):
    report = json.loads((out / "report.json").read_text())
    fig = recompute(out)
    plan, sc = fig["plan"], fig["plan"].scenario
    for key in REPORT_KEYS:
        assert key in report, key
    assert report["format"] == "rendezvous.report/1"
    ids = [tr.id for tr in plan.trajectories]
    # arrival
    for u in ids:
        assert report["arrival_time_s"][str(u)] == pytest.approx(fig["arrival"][u], abs=0.02), u
    arr = np.array(list(fig["arrival"].values()))
    assert report["arrival_spread_s"] == pytest.approx(arr.max() - arr.min(), abs=0.03)
    # formation at the planned arrival time
    assert report["formation_error_m"]["max"] == pytest.approx(fig["formation"].max(), abs=0.05)
    assert report["formation_error_m"]["rms"] == pytest.approx(np.sqrt(np.mean(fig["formation"] ** 2)),
                                                               abs=0.05)
    # separation and clearance: the report's are over the 50 Hz positions, the CSV's 10 Hz
    # samples are a subset of them
    sep = report["min_separation_m"]
    assert sep["value"] <= fig["separation"] + 1e-3
    assert fig["separation"] - sep["value"] < 3.0
    i, j = ids.index(sep["uavs"][0]), ids.index(sep["uavs"][1])  # the pair named, when it is named
    pair = np.linalg.norm(fig["pos"][:, i] - fig["pos"][:, j], axis=1)
    assert np.interp(sep["t_s"], fig["t"], pair) == pytest.approx(sep["value"], abs=3.0)
    assert report["min_obstacle_clearance_m"] <= fig["clearance"] + 1e-3
    assert fig["clearance"] - report["min_obstacle_clearance_m"] < 3.0
    # tracking: the flown positions at the node times against the planned nodes
    for i, u in enumerate(ids):
        tr = report["tracking_error_m"][str(u)]
        assert fig["node_error"][i].max() <= tr["max"] + 1.0
        assert tr["max"] - fig["node_error"][i].max() <= max(3.0, 0.3 * tr["max"])
    # every UAV went past its rendezvous item (MISSION_CURRENT moved beyond it)
    reached = sum(fig["seq"][-1, i] > fig["rdv_seq"][u] for i, u in enumerate(ids))
    # the checks, against the thresholds of [verify] (defaults: 1 s, 15 m, R, 0 m)
    ver = sc.verify
    ch = report["checks"]
    assert (ch["arrival_spread"]["limit"], ch["formation_error"]["limit"], ch["separation"]["limit"],
            ch["obstacle_clearance"]["limit"]) == (ver.arrival_spread, ver.formation_error,
                                                    ver.separation or sc.separation, ver.obstacle_clearance)
    assert ch["arrival_spread"]["pass"] == (arr.max() - arr.min() <= ver.arrival_spread)
    assert ch["formation_error"]["pass"] == (fig["formation"].max() <= ver.formation_error)
    assert ch["separation"]["pass"] == (sep["value"] >= sc.separation)
    assert ch["obstacle_clearance"]["pass"] == (report["min_obstacle_clearance_m"] >= 0.0)
    assert ch["rendezvous_reached"]["value"] == reached
    assert report["pass"] == all(c["pass"] for c in ch.values())
    assert code == (0 if report["pass"] else 1)
    for name, c in ch.items():  # each check is printed with its figure
        line = next(ln for ln in stdout.splitlines() if ln.strip().startswith(name))
        assert ("pass" if c["pass"] else "FAIL") in line
    return report, fig


def test_fly_writes_every_output(flown):
    out = flown["out"]
    assert flown["code"] in (0, 1), flown["stderr"][-2000:]
    for name in ("plan.json", "plan.png", "flight.csv", "report.json", "flight.png"):
        assert (out / name).is_file(), name
    plan = load_plan(out / "plan.json")
    assert plan.converged
    missions = build_missions(plan)
    for u, m in missions.items():
        got = read_qgc_plan(out / "missions" / f"uav{u}.plan").items
        assert [(it.command, it.x, it.y, it.z) for it in got] == [(it.command, it.x, it.y, it.z)
                                                                  for it in m.items]
    header, data = read_flight(out / "flight.csv")
    assert tuple(header[:len(CONTRACT_FIELDS)]) == CONTRACT_FIELDS
    for u in (tr.id for tr in plan.trajectories):
        t = data[data[:, 1] == u, 0]
        assert np.max(np.diff(t)) <= 0.1 + 1e-6  # at least 10 Hz
        assert t[0] == 0.0 and t[-1] >= plan.scenario.rendezvous_time + plan.scenario.verify.margin_after
    assert (out / "flight.png").stat().st_size > 20_000
    assert not list(out.parent.glob(".v.fly-*"))  # the temporary folder was moved into place
    assert "planning" in flown["stderr"] and "upload:" in flown["stderr"] and "flight:" in flown["stderr"]


def test_report_agrees_with_the_flight_log(flown, capsys):
    report, fig = assert_report_matches_log(flown["out"], flown["stdout"], flown["code"])
    with capsys.disabled():
        print(f"\npaper V J3Cub closed loop ({flown['wall']:.1f} s wall): spread "
              f"{report['arrival_spread_s']:.2f} s, formation max "
              f"{report['formation_error_m']['max']:.1f} m, "
              f"min separation {report['min_separation_m']['value']:.1f} m, min clearance "
              f"{report['min_obstacle_clearance_m']:.1f} m, failed {report['failed']}")
    # what this loop achieves today (the plan has no energy-rate constraint yet)
    assert report["checks"]["rendezvous_reached"]["pass"]
    assert report["arrival_spread_s"] <= 0.5
    assert report["checks"]["formation_error"]["pass"]
    assert report["flight"]["stopped"] == "finished"
    assert report["flight"]["wind_mps"] == [0.0, 0.0]
    assert all(n >= 1 for n in report["flight"]["upload_attempts"].values())
    assert all(a is not None for a in report["flight"]["start_ack_s"].values())


def swap_trajectories(plan_json: Path, a: int, b: int, dest: Path) -> None:
    data = json.loads(plan_json.read_text())
    for entry in data["uavs"]:
        if entry["id"] in (a, b):
            entry["id"] = b if entry["id"] == a else a
    dest.write_text(json.dumps(data))


def test_swapped_trajectories_are_caught_by_the_report(flown, tmp_path):
    bad = tmp_path / "swapped.json"
    swap_trajectories(flown["out"] / "plan.json", 2, 4, bad)
    out = tmp_path / "bad"
    code, stdout, stderr = run("fly", V_CONFIG, "--plan", bad, "--out", out, "--quiet")
    assert code == 2 and "UAV 2" in stderr and "start" in stderr  # refused before anything flies
    code, stdout, stderr = run("fly", V_CONFIG, "--plan", bad, "--out", out, "--quiet", "--force")
    assert code == 1, stderr
    assert "warning" in stderr and "UAV 2" in stderr
    report, fig = assert_report_matches_log(out, stdout, code)
    assert not report["pass"]
    failed = set(report["failed"])
    assert failed & {"formation_error", "separation"}, failed
    assert fig["formation"].max() > 15.0  # seen in the log itself
    assert "FAILED: formation error" in stdout or "FAILED: separation" in stdout
    assert any("UAV 4's trajectory does not start" in w for w in report["warnings"])


def test_a_plan_for_another_scenario_is_refused_and_nothing_is_written(flown, tmp_path):
    out = tmp_path / "x"
    code, stdout, stderr = run("fly", ROOT / "configs" / "paper-line-j3cub.toml", "--plan",
                               flown["out"] / "plan.json", "--out", out)
    assert code == 2
    line = stderr.strip().splitlines()[-1]
    assert "plan.json" in line and "scenario." in line and "another scenario" in line
    assert not out.exists() and not list(tmp_path.iterdir())


def test_an_unconverged_plan_needs_force(flown, tmp_path):
    data = json.loads((flown["out"] / "plan.json").read_text())
    data["status"] = "max_iterations"
    p = tmp_path / "plan.json"
    p.write_text(json.dumps(data))
    code, _, stderr = run("fly", V_CONFIG, "--plan", p, "--out", tmp_path / "x")
    assert code == 2 and "not converged" in stderr and "--force" in stderr
    assert not (tmp_path / "x").exists()


def test_bad_flight_options_are_input_errors(tmp_path):
    code, _, stderr = run("fly", V_CONFIG, "--out", tmp_path / "x", "--turbulence", "9")
    assert code == 2 and "--turbulence" in stderr
    code, _, stderr = run("fly", tmp_path / "missing.toml", "--out", tmp_path / "x")
    assert code == 2 and "missing.toml" in stderr
    assert not (tmp_path / "x").exists()


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            cmd = (d / "cmdline").read_bytes()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if ppid == pid and b"rendezvous.sim.fleetproc" in cmd:
            out.append(int(d.name))
    return out


def test_ctrl_c_stops_the_fleet_and_leaves_nothing_behind(flown, tmp_path):
    out = tmp_path / "x"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "rendezvous.cli.main", "fly", str(V_CONFIG), "--plan",
                             str(flown["out"] / "plan.json"), "--out", str(out)],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: queue.Queue = queue.Queue()

    def reader():
        for line in proc.stderr:
            lines.put(line)
        lines.put(None)

    threading.Thread(target=reader, daemon=True).start()
    try:
        fleet = []
        deadline = time.monotonic() + 60.0
        while not fleet and time.monotonic() < deadline:  # wait until the fleet is up
            line = lines.get(timeout=max(0.1, deadline - time.monotonic()))
            assert line is not None, "fly ended before the fleet was up"
            if line.startswith("SITL fleet:"):
                fleet = _children(proc.pid)
        assert fleet, "no fleet process seen"
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30.0)
        rest = []
        while (line := lines.get(timeout=5.0)) is not None:
            rest.append(line)
        rest = "".join(rest)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    # 130 from the CLI; an interrupt that lands inside the interpreter's own thread start-up can
    # also end it by SIGINT after the message (seen once under load), which is still a clean stop
    assert proc.returncode in (130, -signal.SIGINT), rest
    assert "interrupted" in rest and "Traceback" not in rest
    assert not out.exists() and not list(tmp_path.iterdir())
    deadline = time.monotonic() + 10.0
    while any(Path(f"/proc/{pid}").exists() for pid in fleet) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(Path(f"/proc/{pid}").exists() for pid in fleet)


# -- slow: the other configs, MAVSDK, unknown wind --------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("config", ["paper-line-j3cub.toml", "paper-column-j3cub.toml"])
def test_other_j3cub_configs_fly_and_report_consistently(config, tmp_path, capsys):
    out = tmp_path / "out"
    code, stdout, stderr = run("fly", ROOT / "configs" / config, "--out", out, "--quiet")
    report, _ = assert_report_matches_log(out, stdout, code)
    with capsys.disabled():
        print(f"\n{config}: spread {report['arrival_spread_s']:.2f} s, formation max "
              f"{report['formation_error_m']['max']:.1f} m, min separation "
              f"{report['min_separation_m']['value']:.1f} m, failed {report['failed']}")
    assert report["checks"]["rendezvous_reached"]["pass"]
    assert report["arrival_spread_s"] <= 0.5


@pytest.mark.slow
def test_mavsdk_upload_backend_flies_the_same_plan(flown, tmp_path):
    out = tmp_path / "out"
    code, stdout, stderr = run("fly", V_CONFIG, "--plan", flown["out"] / "plan.json", "--out", out,
                               "--backend", "mavsdk", "--quiet")
    assert code in (0, 1), stderr
    report, _ = assert_report_matches_log(out, stdout, code)
    first = json.loads((flown["out"] / "report.json").read_text())
    assert report["flight"]["backend"] == "mavsdk"
    # the same missions flown from the same held start: the same flight
    for u, t in first["arrival_time_s"].items():
        assert report["arrival_time_s"][u] == pytest.approx(t, abs=0.05)


@pytest.mark.slow
def test_unknown_wind_is_flown_and_reported(flown, tmp_path, capsys):
    out = tmp_path / "out"
    code, stdout, stderr = run("fly", V_CONFIG, "--plan", flown["out"] / "plan.json", "--out", out,
                               "--wind", "5", "0", "--quiet")
    report, _ = assert_report_matches_log(out, stdout, code)
    assert report["flight"]["wind_mps"] == [5.0, 0.0] and report["flight"]["planned_wind_mps"] == [0.0, 0.0]
    with capsys.disabled():
        print(f"\nunknown 5 m/s wind from the south: spread {report['arrival_spread_s']:.2f} s, formation "
              f"max {report['formation_error_m']['max']:.1f} m, min separation "
              f"{report['min_separation_m']['value']:.1f} m, failed {report['failed']}")
    assert report["checks"]["rendezvous_reached"]["pass"]
    assert report["arrival_spread_s"] <= 1.0


def test_output_problems_are_found_before_flying(flown, tmp_path):
    a_file = tmp_path / "a-file"
    a_file.write_text("keep")
    for out, message in ((a_file, "is a file, not a folder"), (a_file / "sub", "is a file")):
        t0 = time.perf_counter()
        code, stdout, stderr = run("fly", V_CONFIG, "--plan", flown["out"] / "plan.json", "--out", out)
        assert code == 2 and message in stderr and len(stderr.strip().splitlines()) == 1
        assert time.perf_counter() - t0 < 5.0 and "Traceback" not in stderr  # nothing was flown
    assert a_file.read_text() == "keep"
    taken = tmp_path / "taken"
    (taken / "report.json").mkdir(parents=True)
    code, _, stderr = run("fly", V_CONFIG, "--plan", flown["out"] / "plan.json", "--out", taken)
    assert code == 2 and "report.json" in stderr and "is a folder" in stderr


def test_fly_leaves_the_users_files_in_missions(flown, tmp_path):
    out = tmp_path / "v"
    (out / "missions").mkdir(parents=True)
    (out / "missions" / "notes.txt").write_text("mine")
    (out / "missions" / "uav9.plan").write_text("not written by rendezvous")
    code, _, stderr = run("fly", V_CONFIG, "--plan", flown["out"] / "plan.json", "--out", out, "--quiet")
    assert code == 0, stderr
    assert (out / "missions" / "notes.txt").read_text() == "mine"
    assert (out / "missions" / "uav9.plan").read_text() == "not written by rendezvous"
    ours = sorted(p.name for p in (out / "missions").glob("uav?.plan") if p.name != "uav9.plan")
    assert ours == [f"uav{i}.plan" for i in range(1, 8)]
    assert not list(tmp_path.glob(".*fly-*"))


def test_a_wind_no_aircraft_can_fly_is_refused_before_flying(flown, tmp_path):
    code, _, stderr = run("fly", V_CONFIG, "--plan", flown["out"] / "plan.json", "--wind", "120", "0",
                          "--out", tmp_path / "w")
    assert code == 2 and len(stderr.strip().splitlines()) == 1
    assert "--wind: 120 m/s is at or above the UAVs' minimum airspeed (20 m/s" in stderr
    assert not (tmp_path / "w").exists()


def test_an_unknown_airframe_is_refused_before_planning(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(V_CONFIG.read_text().replace('airframe = "J3Cub"', 'airframe = "Nope"'))
    out = tmp_path / "out"
    code, stdout, stderr = run("fly", bad, "--out", out, "--quiet")
    assert code == 2 and len(stderr.strip().splitlines()) == 1, stderr
    assert f"{bad}: sim.airframe: unknown airframe 'Nope'" in stderr and "planning" not in stdout
    assert not out.exists()
