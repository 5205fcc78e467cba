"""`rendezvous sitl` and `rendezvous bench sitl` from the command line."""

from __future__ import annotations

import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from rendezvous.mav.gcs.protocol import MavlinkLink, PymavlinkSession
from rendezvous.mav.gcs.vehicles import load_vehicles
from rendezvous.mav.links import parse_link

ROOT = Path(__file__).resolve().parents[2]


def _ephemeral_low() -> int:
    """The first port the kernel hands out on its own (bind to 0, connect, sendto)."""
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


def free_base_port(n: int) -> int:
    """A base port with n free consecutive UDP ports on 127.0.0.1, below the ephemeral range: the
    `rendezvous sitl` child binds them seconds later, and meanwhile no socket bound to port 0
    (anywhere on the machine) can be given one of them."""
    top = min(40000, _ephemeral_low()) - n
    top = top if top > 20000 else 40000  # an unusual range: as before
    for _ in range(50):
        base = random.randint(20000, top)
        socks = []
        try:
            for k in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free UDP ports")


def test_sitl_serves_vehicles_writes_the_vehicles_file_and_stops_on_ctrl_c(configs, tmp_path):
    base = free_base_port(7)
    vehicles_file = tmp_path / "vehicles.toml"
    proc = subprocess.Popen([sys.executable, "-m", "rendezvous.cli.main", "sitl",
                             str(configs / "paper-v-j3cub.toml"), "--base-port", str(base),
                             "--speed", "1", "--vehicles", str(vehicles_file)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines = []
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if "Ctrl-C stops" in line:
                break
        text = "".join(lines)
        for k in range(7):
            assert f"UAV {k + 1}: udpout:127.0.0.1:{base + k}" in text
        vehicles = load_vehicles(vehicles_file)
        assert [(v.uav, v.connection, v.system_id) for v in vehicles] == [
            (k + 1, f"udpout:127.0.0.1:{base + k}", k + 1) for k in range(7)]
        with MavlinkLink(parse_link(vehicles[2].connection)) as link:
            info = PymavlinkSession(link, 3).connect(5.0)
            assert info.system_id == 3 and info.vehicle_type == 1
            pos = link.channel(3).latest
            assert link.channel(3).wait_for(lambda: "GLOBAL_POSITION_INT" in pos, 3.0)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=15.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert "stopped (Ctrl-C)" in out
    assert "Traceback" not in err


def test_sitl_runs_a_duration_as_fast_as_possible_and_writes_the_log(run_cli, configs, tmp_path):
    base = free_base_port(2)
    scenario = tmp_path / "two.toml"  # the paper V with its first two UAVs
    text = (configs / "paper-v-j3cub.toml").read_text()
    head, *uavs = text.split("[[uavs]]")
    sim_section = "[sim]" + text.split("[sim]")[1]
    scenario.write_text(head + "".join("[[uavs]]" + u for u in uavs[:2]) + sim_section)
    code, out, err = run_cli("sitl", scenario, "--base-port", base, "--speed", "0", "--duration", "3",
                             "--log", tmp_path / "flight.csv", "--vehicles", tmp_path / "v.toml")
    assert code == 0, err
    rows = (tmp_path / "flight.csv").read_text().splitlines()
    assert rows[0].startswith("t_s,uav,lat,lon,alt_m,x_m,y_m,h_m,speed_mps,course_rad,gamma_rad,"
                              "roll_rad,pitch_rad,mission_seq")
    assert len(rows) == 1 + 2 * 31  # 10 Hz for 3 s, both UAVs
    assert (tmp_path / "flight.png").stat().st_size > 10000


def test_sitl_bad_input_is_one_line_and_exit_2(run_cli, configs, tmp_path):
    code, out, err = run_cli("sitl", tmp_path / "missing.toml")
    assert code == 2 and err.count("\n") == 1 and "missing.toml" in err
    bad = tmp_path / "bad.toml"
    bad.write_text((configs / "paper-v-j3cub.toml").read_text().replace('airframe = "J3Cub"',
                                                                       'airframe = "Nope"'))
    code, out, err = run_cli("sitl", bad, "--duration", "1")
    assert code == 2 and "sim.airframe: unknown airframe 'Nope'" in err and err.count("\n") == 1
    base = free_base_port(7)
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", base + 3))
    try:
        code, out, err = run_cli("sitl", configs / "paper-v-j3cub.toml", "--base-port", base,
                                 "--duration", "1")
    finally:
        taken.close()
    assert code == 2 and "--base-port" in err and err.count("\n") == 1


def test_bench_sitl_reports_the_real_time_factor(run_cli):
    code, out, err = run_cli("bench", "sitl", "--seconds", "5")
    assert code == 0, err
    assert "real-time factor" in out and "target >= 50x" in out


def test_gcs_outputs_stream_every_vehicle_to_a_listening_ground_station(configs, run_cli):
    """`--gcs udp:HOST:PORT`: every vehicle streams there before anyone talks to it (ArduPilot SITL's
    --out), one system id per UAV, and answers what the ground station sends back."""
    from rendezvous.mav.links import mavlink_module
    from rendezvous.planner.scenario import load_scenario
    from rendezvous.sim.fleet import Fleet, FleetOptions

    from rendezvous.cli.sitl import gcs_output

    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(0.05)
    host, port = gcs_output(f"udp:127.0.0.1:{gcs.getsockname()[1]}")
    sc = load_scenario(configs / "paper-v-j3cub.toml").first(3)
    ml = mavlink_module()
    parser = ml.MAVLink(None)
    parser.robust_parsing = True
    seen: dict[int, tuple[str, int]] = {}
    try:
        with Fleet(sc, FleetOptions(base_port=0, speed=None, mavlink=True, gcs=((host, port),))) as fleet:
            for _ in range(100):
                fleet.step()
                try:
                    while True:
                        data, addr = gcs.recvfrom(65535)
                        for msg in parser.parse_buffer(data) or []:
                            if msg.get_type() == "HEARTBEAT":
                                seen[msg.get_srcSystem()] = addr
                except TimeoutError:
                    pass
                if len(seen) == sc.n:
                    break
            assert sorted(seen) == [u.id for u in sc.uavs]
            # the ground station answers each vehicle at the address it came from
            uav = sc.uavs[0].id
            me = ml.MAVLink(None, srcSystem=255, srcComponent=190)
            gcs.sendto(ml.MAVLink_param_request_read_message(uav, 1, b"WP_RADIUS", -1).pack(me), seen[uav])
            value = None
            for _ in range(50):
                fleet.step()
                try:
                    data, _ = gcs.recvfrom(65535)
                except TimeoutError:
                    continue
                for msg in parser.parse_buffer(data) or []:
                    if msg.get_type() == "PARAM_VALUE" and msg.get_srcSystem() == uav:
                        value = msg
                if value is not None:
                    break
            assert value is not None and value.param_id == "WP_RADIUS"
    finally:
        gcs.close()
    code, _, err = run_cli("sitl", configs / "paper-v-j3cub.toml", "--gcs", "tcp:127.0.0.1:5760")
    assert code == 2 and "--gcs" in err and "udp:HOST:PORT" in err
