"""`rendezvous upload` and `rendezvous download` end to end: a plan.json, a vehicles file, seven of our
vehicle endpoints on loopback; success, start together, failures named per vehicle, bad input
(exit 2, one line), signing from the environment, MAVSDK backend, and downloads in every format."""

from __future__ import annotations

import pytest
from rendezvous.mav.gcs.compare import compare_missions
from rendezvous.mav.gcs.vehicles import vehicles_toml
from rendezvous.mav.missions.build import build_mission
from rendezvous.mav.missions.formats import read_mission_file
from rendezvous.mav.signing import key_from_text
from rendezvous.mav.vehicle.endpoint import MAV_AUTOPILOT_ARDUPILOTMEGA
from rendezvous.planner.assignment import assign
from rendezvous.planner.guess import guess_plan
from rendezvous.planner.plan_io import save_plan
from rendezvous.planner.scenario import load_scenario

from rendezvous.testing.network import free_port
from rendezvous.testing.standalone import StandaloneFleet

# the vehicles here do not sit at their UAVs' planned starts (that check is tested on its own)
UPLOAD = ("upload", "--no-position-check")


HEX = "a1" * 32


@pytest.fixture(scope="module")
def plan_and_path(tmp_path_factory):
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    scenario = load_scenario(root / "configs" / "paper-v.toml")
    plan = guess_plan(scenario, assign(scenario))
    d = tmp_path_factory.mktemp("plan")
    save_plan(plan, d / "plan.json")
    return plan, d / "plan.json"


def write_vehicles(tmp_path, fleet, replace=None):
    pairs = zip(fleet.uav_ids, fleet.endpoints, strict=True)
    entries = [(uav, ep.connection, ep.system_id) for uav, ep in pairs]
    for uav, conn in (replace or {}).items():
        entries = [(u, conn if u == uav else c, s) for u, c, s in entries]
    p = tmp_path / "vehicles.toml"
    p.write_text(vehicles_toml(entries))
    return p


def test_upload_all_seven_and_start_together(tmp_path, plan_and_path, run_cli):
    plan, path = plan_and_path
    with StandaloneFleet.create(7, moving=False, max_seconds=90) as fleet:
        vehicles = write_vehicles(tmp_path, fleet)
        code, out, err = run_cli(*UPLOAD, path, "--vehicles", vehicles, "--force", "--autopilot", "generic",
                                 "--start", "--quiet")
        assert code == 0, err
        assert "7 missions uploaded, verified and started" in out
        assert "start: released together" in out
        for uav, ep in zip(fleet.uav_ids, fleet.endpoints, strict=True):
            assert compare_missions(build_mission(plan, uav, autopilot="generic"), ep.missions.items()) == []
            assert ep.vehicle.mode == "AUTO" and ep.vehicle.first_event("start") is not None
        starts = [ep.vehicle.first_event("start").t for ep in fleet.endpoints]
        assert max(starts) - min(starts) < 0.25  # one moment (the vehicles' clock, loaded test machine)
        assert len(out.strip().splitlines()) == 1 + 7 + 2


def test_autopilot_detected_from_the_heartbeat_and_fence(tmp_path, plan_and_path, run_cli):
    plan, path = plan_and_path
    ardupilot = MAV_AUTOPILOT_ARDUPILOTMEGA
    with StandaloneFleet.create(7, autopilot=ardupilot, moving=False, max_seconds=90) as fleet:
        vehicles = write_vehicles(tmp_path, fleet)
        code, out, err = run_cli(*UPLOAD, path, "--vehicles", vehicles, "--force", "--fence", "--quiet")
        assert code == 0, err
        ep = fleet.endpoint(3)
        held = ep.missions.items()
        assert compare_missions(build_mission(plan, 3, autopilot="ardupilot"), held, "ardupilot") == []
        assert held[0].command == 16 and held[0].frame == 5  # ArduPilot's home item
        assert len(ep.missions.items(1)) == len(plan.scenario.obstacles)
        assert "ardupilot" in out

        qgc = tmp_path / "uav3.plan"
        code, out, err = run_cli("download", "--vehicles", vehicles, "--uav", 3, "--format", "qgc",
                                 "--out", qgc, "--fence")
        assert code == 0, err
        mf = read_mission_file(qgc)
        # the .plan keeps ArduPilot's item 0 as plannedHomePosition: the vehicle's home
        assert compare_missions(held, mf.items, "ardupilot") == []
        assert len(mf.fence) == len(plan.scenario.obstacles)
        assert mf.home == pytest.approx(ep.vehicle.home, abs=1e-6)


def test_downloads_in_every_format(tmp_path, plan_and_path, run_cli):
    plan, path = plan_and_path
    with StandaloneFleet.create(7, moving=False, max_seconds=90) as fleet:
        vehicles = write_vehicles(tmp_path, fleet)
        code, _, err = run_cli(*UPLOAD, path, "--vehicles", vehicles, "--force", "--autopilot", "px4",
                               "--quiet")
        assert code == 0, err
        held = fleet.endpoint(5).missions.items()
        for fmt, name in (("json", "uav5.mission.json"), ("wpl", "uav5.waypoints"), ("qgc", "uav5.plan")):
            out_file = tmp_path / name
            code, out, err = run_cli("download", "--connection", fleet.endpoint(5).connection,
                                     "--system-id", 5, "--format", fmt, "--out", out_file)
            assert code == 0, err
            assert f"{len(held)} mission items" in out
            assert "timed waypoints over" in out  # what timing the downloaded mission carries
            assert compare_missions(held, read_mission_file(out_file, autopilot="px4").items) == []
        code, _, err = run_cli("download", "--connection", f"udpout:127.0.0.1:{free_port()}",
                               "--system-id", 5, "--format", "json", "--out", tmp_path / "none.json",
                               "--timeout", "0.5")
        assert code == 1 and "no HEARTBEAT from system 5" in err
        assert not (tmp_path / "none.json").exists()


def test_a_missing_vehicle_is_named_and_nobody_starts(tmp_path, plan_and_path, run_cli):
    plan, path = plan_and_path
    with StandaloneFleet.create(7, moving=False, max_seconds=90) as fleet:
        vehicles = write_vehicles(tmp_path, fleet, replace={3: f"udpout:127.0.0.1:{free_port()}"})
        code, out, err = run_cli(*UPLOAD, path, "--vehicles", vehicles, "--force", "--autopilot", "generic",
                                 "--start", "--timeout", "1", "--quiet")
        assert code == 1
        assert "UAV 3 failed (connect)" in err and "no HEARTBEAT from system 3" in err
        assert "none started; 1 of 7 vehicles failed: UAV 3\n" in err
        assert "not started because of the failures above (missions uploaded and verified): " \
               "UAV 1, 2, 4, 5, 6, 7" in err
        assert out.count("verified, not started") == 6
        for ep in fleet.endpoints:
            assert ep.vehicle.mode != "AUTO" and ep.vehicle.first_event("start") is None
        assert len(fleet.endpoint(1).missions.items()) == 84  # uploaded and verified all the same


def test_bad_input_is_one_line_and_exit_2(tmp_path, plan_and_path, run_cli):
    plan, path = plan_and_path
    bad = tmp_path / "bad.toml"
    bad.write_text('[[vehicles]]\nuav = 1\nconnection = "udpout:127.0.0.1:14560"\nsystem_id = 1\nsysid = 1\n')
    code, out, err = run_cli(*UPLOAD, path, "--vehicles", bad, "--force")
    assert code == 2 and err.count("rendezvous: error") == 1 and "Traceback" not in err
    assert f"{bad}: vehicles[0].sysid: unknown key" in err
    code, _, err = run_cli(*UPLOAD, path, "--vehicles", bad)
    assert code == 2 and "not converged" in err and "--force" in err
    few = tmp_path / "few.toml"
    few.write_text(vehicles_toml([(1, "udpout:127.0.0.1:14560", 1)]))
    code, _, err = run_cli(*UPLOAD, path, "--vehicles", few, "--force", "--start")
    assert code == 2 and f"{few}: vehicles: no vehicle for UAV 2, 3, 4, 5, 6, 7 of the plan" in err
    assert "--start needs a vehicle for every UAV" in err and err.count("rendezvous: error") == 1
    code, _, err = run_cli(*UPLOAD, path, "--vehicles", few, "--force", "--uav", 1, 9)
    assert code == 2 and "--uav: UAV 9 is not in the plan" in err
    code, _, err = run_cli(*UPLOAD, path, "--vehicles", few, "--force", "--uav", 2)
    assert code == 2 and f"{few}: vehicles: no vehicle for UAV 2 given with --uav" in err
    code, _, err = run_cli(*UPLOAD, path, "--vehicles", few, "--force", "--signing-key-env", "RV_UNSET_VAR")
    assert code == 2 and "RV_UNSET_VAR: not set" in err
    code, _, err = run_cli("download", "--uav", 1, "--format", "qgc", "--out", tmp_path / "x.plan")
    assert code == 2 and "--vehicles" in err
    code, _, err = run_cli("download", "--connection", "udp-out:1", "--system-id", 1, "--format", "qgc",
                           "--out", tmp_path / "x.plan")
    assert code == 2 and "--connection: 'udp-out:1' is not a connection string" in err


def test_signed_upload_from_an_environment_key(tmp_path, plan_and_path, run_cli, monkeypatch):
    plan, path = plan_and_path
    key = key_from_text(HEX)
    with StandaloneFleet.create(7, moving=False, signing_key=key, require_signing=True,
                                max_seconds=90) as fleet:
        vehicles = write_vehicles(tmp_path, fleet)
        monkeypatch.setenv("RV_SIGNING_KEY", HEX)
        code, out, err = run_cli(*UPLOAD, path, "--vehicles", vehicles, "--force", "--autopilot", "generic",
                                 "--signing-key-env", "RV_SIGNING_KEY", "--quiet")
        assert code == 0, err
        assert HEX not in out + err
        assert all(len(ep.missions.items()) == 84 for ep in fleet.endpoints)
        code, _, err = run_cli(*UPLOAD, path, "--vehicles", vehicles, "--force", "--backend", "mavsdk",
                               "--signing-key-env", "RV_SIGNING_KEY")
        assert code == 2 and "MAVSDK has no MAVLink2 signing" in err


def test_mavsdk_backend_from_the_cli(tmp_path, plan_and_path, run_cli):
    plan, path = plan_and_path
    with StandaloneFleet.create(7, moving=False, max_seconds=90) as fleet:
        vehicles = write_vehicles(tmp_path, fleet)
        code, out, err = run_cli(*UPLOAD, path, "--vehicles", vehicles, "--force", "--autopilot", "generic",
                                 "--backend", "mavsdk", "--quiet")
        assert code == 0, err
        for uav, ep in zip(fleet.uav_ids, fleet.endpoints, strict=True):
            assert compare_missions(build_mission(plan, uav, autopilot="generic"), ep.missions.items()) == []


# ------------------------------------------------------------------------------------------------
# check-mission, and download's paths and timing


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4", "generic"])
def test_check_mission_reads_every_format_and_says_its_timing(tmp_path, plan_and_path, run_cli, autopilot):
    from rendezvous.mav.missions.build import MissionOptions, build_missions

    from rendezvous.workflows.export import export_plan

    plan, _ = plan_and_path
    planned = build_missions(plan, MissionOptions(autopilot=autopilot))[2].planned
    for fmt, suffix in (("qgc", ".plan"), ("wpl", ".waypoints"), ("json", ".mission.json")):
        out = tmp_path / fmt
        export_plan(plan, out, fmt, autopilot, force=True)
        path = out / f"uav2{suffix}"
        path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())  # and with a byte order mark
        code, stdout, err = run_cli("check-mission", path)
        assert code == 0 and err == "", err
        lines = stdout.splitlines()
        assert lines[0].startswith(f"{path}: ") and "home 47.3977420, 8.5455940, 488.00 m AMSL" in lines[0]
        assert lines[1].startswith(f"timing: {len(planned)} timed waypoints over {planned[-1].t:.2f} s")
        rows = lines[3:]
        assert len(rows) == len(planned)
        for row, w in zip(rows, planned, strict=True):
            seq, t = row.split()[:2]
            # a .waypoints file of a flavour without a home item: line 0 is home, items follow it
            assert int(seq) == w.seq + (1 if fmt == "wpl" and autopilot != "ardupilot" else 0)
            assert abs(float(t) - w.t) < 0.05


def test_check_mission_bad_and_untimed_files(tmp_path, run_cli):
    bad = tmp_path / "bad.waypoints"
    bad.write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.0\n")
    code, out, err = run_cli("check-mission", bad)
    assert code == 2 and f"{bad}: line 2: expected 12" in err and err.count("\n") == 1 and out == ""
    code, _, err = run_cli("check-mission", tmp_path / "none.plan")
    assert code == 2 and "cannot read the file" in err
    code, _, err = run_cli("check-mission", tmp_path / "x.kml")
    assert code == 2 and "unknown mission file type" in err
    untimed = tmp_path / "u.waypoints"
    untimed.write_text("QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\t0\t47.0\t8.0\t400.0\t1\n"
                       "1\t1\t3\t16\t0\t0\t0\t0\t47.001\t8.0\t100.0\t1\n")
    code, out, err = run_cli("check-mission", untimed)
    assert code == 1 and "timing: none (carries no timing" in out and err == ""


def test_download_checks_its_output_path_before_any_work(tmp_path, run_cli):
    a_file = tmp_path / "f"
    a_file.write_text("keep")
    folder = tmp_path / "d"
    folder.mkdir()
    for out, message in ((folder, "is an existing folder"), (a_file / "x.plan", "is a file, not a folder")):
        code, stdout, err = run_cli("download", "--connection", f"udpout:127.0.0.1:{free_port()}",
                                    "--system-id", 1, "--format", "qgc", "--out", out, "--timeout", "5")
        assert code == 2 and message in err and str(out) in err and err.count("\n") == 1, err
        assert "HEARTBEAT" not in err  # refused before trying the vehicle
    assert a_file.read_text() == "keep" and list(folder.iterdir()) == []


def test_ctrl_c_is_one_line_and_leaves_no_output(tmp_path):
    """SIGINT to a real `rendezvous download` waiting for a vehicle: one line, status 130, no file."""
    import os
    import signal
    import socket
    import subprocess
    import sys
    import time

    out = tmp_path / "m.mission.json"
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # a "vehicle" that never answers
    silent.bind(("127.0.0.1", 0))
    proc = subprocess.Popen([sys.executable, "-m", "rendezvous.cli.main", "download", "--connection",
                             f"udpout:127.0.0.1:{silent.getsockname()[1]}", "--system-id", "1", "--format",
                             "json", "--out", str(out), "--timeout", "30"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        # interrupted while it waits for the vehicle (its first HEARTBEAT has arrived), not while
        # Python is still starting (slow on a loaded machine)
        silent.settimeout(0.5)
        deadline = time.monotonic() + 60.0
        while True:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the download never sent a HEARTBEAT in 60 s"
            try:
                silent.recv(65535)
                break
            except TimeoutError:
                pass
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=10)
    finally:
        proc.kill()
        silent.close()
    assert proc.returncode == 130 and stderr == "rendezvous: interrupted\n", stderr
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_while_exporting_leaves_the_earlier_result(tmp_path, plan_and_path, run_cli, monkeypatch):
    import rendezvous.workflows.export

    _, path = plan_and_path
    out = tmp_path / "out"
    assert run_cli("export", path, "--out", out, "--force", "--no-plot")[0] == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    real = rendezvous.workflows.export.mission_file_text
    calls = []

    def interrupted(*args, **kw):  # Ctrl-C arrives while the third file is being written
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*args, **kw)

    monkeypatch.setattr(rendezvous.workflows.export, "mission_file_text", interrupted)
    code, _, err = run_cli("export", path, "--out", out, "--force", "--no-plot", "--format", "wpl")
    assert code == 130 and err.endswith("rendezvous: interrupted\n")  # after --force's warnings
    assert "Traceback" not in err and err.count("rendezvous: error") == 0
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["out"]
def test_a_vehicles_file_for_some_uavs_and_the_uav_option(tmp_path, plan_and_path, run_cli):
    plan, path = plan_and_path
    with StandaloneFleet.create(7, moving=False, max_seconds=90) as fleet:
        entries = [(uav, ep.connection, ep.system_id) for uav, ep in zip(fleet.uav_ids, fleet.endpoints,
                                                                         strict=True) if uav in (2, 5)]
        some = tmp_path / "some.toml"
        some.write_text(vehicles_toml(entries))
        code, out, err = run_cli(*UPLOAD, path, "--vehicles", some, "--force", "--autopilot", "generic",
                                 "--quiet")
        assert code == 0, err
        assert "note: no vehicle for UAV 1, 3, 4, 6, 7 of the plan: not uploaded" in err
        assert "2 missions uploaded and verified" in out
        assert fleet.endpoint(2).missions.items() and not fleet.endpoint(3).missions.items()
        code, out, err = run_cli(*UPLOAD, path, "--vehicles", some, "--force", "--autopilot", "generic",
                                 "--uav", 5, "--start", "--quiet")
        assert code == 0, err
        assert "1 missions uploaded, verified and started" in out
        assert fleet.endpoint(5).vehicle.mode == "AUTO" and fleet.endpoint(2).vehicle.mode != "AUTO"
