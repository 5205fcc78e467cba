"""`rendezvous sitl --backend arduplane`: bad input is one line and exit 2; with the binary
($RENDEZVOUS_ARDUPLANE; slow) seven ArduPlane SITL aircraft take off and hold in loiters at their
scenario starts, the vehicles file reaches them, and Ctrl-C (SIGINT) ends every process."""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from rendezvous.mav.gcs.protocol import MavlinkLink, PymavlinkSession
from rendezvous.mav.gcs.vehicles import load_vehicles
from rendezvous.mav.links import LinkOpenError
from rendezvous.mav.missions.geodesy import geodetic_to_local, home_of
from rendezvous.planner.scenario import load_scenario
from rendezvous.sim.arduplane import (
    ArduPlaneError,
    ArduPlaneInstance,
    claim_instance,
    find_arduplane,
    why_no_arduplane,
)
from rendezvous.sim.arduplane_fleet import (
    ArduPlaneFleetOptions,
    airspeed_band,
    fleet_parameters,
    open_serial1,
)

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "configs" / "paper-v-j3cub.toml"
BINARY = find_arduplane()


def test_bad_input_is_one_line_and_exit_2(tmp_path, run_cli, monkeypatch):
    monkeypatch.delenv("RENDEZVOUS_ARDUPLANE", raising=False)
    code, _, err = run_cli("sitl", SCENARIO, "--backend", "arduplane")
    assert code == 2 and err.count("\n") == 1 and "RENDEZVOUS_ARDUPLANE is not set" in err
    code, _, err = run_cli("sitl", SCENARIO, "--backend", "arduplane", "--arduplane", tmp_path / "nope")
    assert code == 2 and "--arduplane" in err and "no such file" in err
    code, _, err = run_cli("sitl", SCENARIO, "--backend", "arduplane", "--hold")
    assert code == 2 and "--hold: not with --backend arduplane" in err
    out = tmp_path / "out"
    code, _, err = run_cli("fly", SCENARIO, "--out", out, "--live")
    assert code == 2 and err.count("\n") == 1 and "--live: needs --vehicles FILE" in err
    code, _, err = run_cli("fly", SCENARIO, "--out", out, "--live", "--vehicles", tmp_path / "v.toml",
                           "--wind", 1, 2)
    assert code == 2 and "--wind: not with --live" in err
    code, _, err = run_cli("fly", SCENARIO, "--out", out, "--live", "--vehicles", tmp_path / "v.toml")
    assert code == 2 and "v.toml: no such file" in err and not out.exists()


def test_airspeed_band_holds_the_scenario_limits_as_eas():
    s = load_scenario(SCENARIO)  # 20..40 m/s true at 688..1288 m AMSL
    assert airspeed_band(s) == (18, 39)


def test_fleet_parameters_tighten_the_navigation_and_take_overrides():
    s = load_scenario(SCENARIO)
    p = fleet_parameters(s, 27.0, ArduPlaneFleetOptions(binary=Path("arduplane"), wind=(5.0, 0.0)))
    assert p["NAVL1_PERIOD"] == 10.0 and (p["AIRSPEED_MIN"], p["AIRSPEED_MAX"]) == (18, 39)
    assert p["SIM_WIND_SPD"] == 5.0 and p["SIM_WIND_DIR"] == 180.0  # from the south
    p = fleet_parameters(s, 27.0, ArduPlaneFleetOptions(binary=Path("arduplane"),
                                                        params=(("NAVL1_PERIOD", 15.0), ("WP_RADIUS", 30.0))))
    assert p["NAVL1_PERIOD"] == 15.0 and p["WP_RADIUS"] == 30.0


def stand_in(tmp_path: Path, seconds: float) -> ArduPlaneInstance:
    """An instance record on a free instance number whose process is a real `sleep` (no ArduPlane)."""
    proc = subprocess.Popen(["sleep", f"{seconds:g}"])
    return ArduPlaneInstance(binary=Path("sleep"), instance=claim_instance(), system_id=1,
                             workdir=tmp_path / "inst", process=proc)


def test_serial1_is_retried_until_the_instance_opens_it(tmp_path):
    inst = stand_in(tmp_path, 30.0)
    server = socket.socket()
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)

    def listen_late() -> None:
        time.sleep(1.0)
        server.bind(("127.0.0.1", inst.port + 2))
        server.listen(1)

    late = threading.Thread(target=listen_late)
    late.start()
    try:
        t0 = time.monotonic()
        link = open_serial1(inst, 10.0)
        assert 0.9 < time.monotonic() - t0 < 5.0 and link.conn is not None
        link.close()
        nobody = stand_in(tmp_path, 30.0)
        try:
            with pytest.raises(LinkOpenError, match="cannot open tcp:127.0.0.1"):  # nobody listens
                open_serial1(nobody, 0.5)
        finally:
            nobody.stop()
    finally:
        late.join()
        server.close()
        inst.stop()


def test_serial1_of_an_instance_that_ended_names_its_exit(tmp_path):
    inst = stand_in(tmp_path, 0.0)
    inst.process.wait(5.0)
    try:
        with pytest.raises(ArduPlaneError, match="ArduPlane exited with status 0"):
            open_serial1(inst, 10.0)
    finally:
        inst.stop()


@pytest.mark.slow
@pytest.mark.skipif(BINARY is None, reason=f"no ArduPlane SITL: {why_no_arduplane()}")
def test_seven_arduplanes_hold_at_their_starts_and_stop_on_ctrl_c(tmp_path):
    vehicles = tmp_path / "vehicles.toml"
    proc = subprocess.Popen([sys.executable, "-m", "rendezvous.cli.main", "sitl", str(SCENARIO), "--backend",
                             "arduplane", "--arduplane", str(BINARY), "--speed", "10", "--vehicles",
                             str(vehicles)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 240
        while not vehicles.exists():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the fleet did not hold at its starts in 240 s"
            time.sleep(0.5)
        scenario = load_scenario(SCENARIO)
        home = home_of(scenario.origin)
        vs = load_vehicles(vehicles)
        assert [v.uav for v in vs] == [u.id for u in scenario.uavs]
        for v in (vs[0], vs[4]):
            link = MavlinkLink(v.link)
            try:
                s = PymavlinkSession(link, v.system_id)
                info = s.connect(10.0)
                assert info.autopilot_name == "ardupilot" and info.armed and info.custom_mode == 15  # GUIDED
                assert s.channel.wait_for(lambda s=s: "GLOBAL_POSITION_INT" in s.channel.latest, 5.0)
                m = s.channel.latest["GLOBAL_POSITION_INT"]
                x, y, h = geodetic_to_local(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, home)
                u = scenario.uavs[scenario.uav_index(v.uav)]
                assert math.hypot(float(x) - u.position[0], float(y) - u.position[1]) < 300.0
                assert abs(float(h) - u.position[2]) < 20.0
            finally:
                link.close()
        pids = _arduplane_children(proc.pid)
        assert len(pids) == 7
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
        assert proc.returncode == 0, err
        assert "every ArduPlane process ended" in out
        assert not any(_alive(p) for p in pids)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _arduplane_children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text().split()
                if int(stat[3]) == pid and "arduplane" in stat[1]:
                    out.append(int(entry.name))
            except (OSError, IndexError, ValueError):
                continue
    return out


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}").exists() and "Z" not in (Path(f"/proc/{pid}/stat").read_text().split()[2])
