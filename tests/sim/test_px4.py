"""PX4 SITL (fixed-wing SIH) as a real second autopilot: ports per instance, `rendezvous upload
--autopilot px4` verified by download, the fleet's start/stop. Needs $RENDEZVOUS_PX4 (a PX4
px4_sitl_default build folder or a .tgz of it); without it every test here skips and says why."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

import pytest
from rendezvous.mav.gcs.compare import compare_missions
from rendezvous.mav.missions.build import build_mission
from rendezvous.planner.assignment import assign
from rendezvous.planner.guess import guess_plan
from rendezvous.planner.plan_io import save_plan
from rendezvous.planner.scenario import scenario_from_dict
from rendezvous.sim.px4 import PX4_ENV, Px4Fleet, Px4Ports, resolve_runtime

# the vehicles here do not sit at their UAVs' planned starts (that check is tested on its own)
UPLOAD = ("upload", "--no-position-check")


ROOT = Path(__file__).resolve().parents[2]


def _runtime() -> str:
    value = os.environ.get(PX4_ENV)
    if not value:
        pytest.skip(f"{PX4_ENV} is not set (a PX4 px4_sitl_default build folder or a .tgz of it)")
    if not Path(value).exists():
        pytest.skip(f"{PX4_ENV}={value} does not exist")
    return value


def one_uav_scenario(uav: int = 1):
    """The paper V J3Cub scenario reduced to one UAV (a formation of one)."""
    d = tomllib.loads((ROOT / "configs" / "paper-v-j3cub.toml").read_text())
    d["uavs"] = [u for u in d["uavs"] if u["id"] == uav]
    d["formation"] = {"shape": "custom", "offsets": [[0.0, 0.0]]}
    d["name"] = f"paper-v-j3cub-uav{uav}"
    return scenario_from_dict(d, "<one UAV of paper-v-j3cub>")


def test_instance_ports_follow_px4_rc_mavlink():
    p = Px4Ports(3)
    assert (p.gcs, p.onboard, p.onboard_remote) == (18573, 14583, 14543)
    assert p.connection == "udpin:127.0.0.1:18673" and p.control == "udpin:127.0.0.1:14543"
    assert p.listening == (18573, 14583, 14283, 13033, 19453)


def test_missing_runtime_is_one_line(tmp_path, monkeypatch):
    from rendezvous.infra.errors import InputError

    monkeypatch.delenv(PX4_ENV, raising=False)
    with pytest.raises(InputError, match="RENDEZVOUS_PX4"):
        resolve_runtime(None)
    with pytest.raises(InputError, match="no such file"):
        resolve_runtime(tmp_path / "nothing.tgz")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="bin/px4"):
        resolve_runtime(tmp_path / "empty")


def test_upload_to_px4_sitl_verifies_by_download(tmp_path, run_cli):
    runtime = _runtime()
    scenario = one_uav_scenario()
    plan = guess_plan(scenario, assign(scenario))
    save_plan(plan, tmp_path / "plan.json")
    with Px4Fleet(scenario, runtime, max_seconds=120) as fleet:
        (uav, connection, system_id), = fleet.connections
        assert (uav, system_id) == (1, 1) and connection.startswith("udpin:127.0.0.1:1867")
        fleet.write_vehicles(tmp_path / "vehicles.toml")
        assert 'autopilot = "px4"' in (tmp_path / "vehicles.toml").read_text()
        code, out, err = run_cli(*UPLOAD, tmp_path / "plan.json", "--vehicles", tmp_path / "vehicles.toml",
                                 "--autopilot", "px4", "--force", "--quiet")
        assert code == 0, err
        assert "1 missions uploaded and verified" in out
        row = out.splitlines()[1].split()
        assert row[:2] == ["1", "px4"] and row[-1] == "ok"

        qgc = tmp_path / "held.json"
        code, out, err = run_cli("download", "--vehicles", tmp_path / "vehicles.toml", "--uav", 1,
                                 "--format", "json", "--out", qgc)
        assert code == 0, err
        from rendezvous.mav.missions.formats import read_mission_file

        held = read_mission_file(qgc).items
        sent = build_mission(plan, 1, autopilot="px4")
        assert len(held) == len(sent) > 100
        assert compare_missions(sent, held, "px4") == []
        assert held[0].current == 1  # PX4 reports item 0 as current
        process = fleet.instances[1].process
    assert process is not None and process.poll() is not None  # stopped by the fleet


def two_uav_scenario_toml(tmp_path) -> Path:
    """A twin of paper-v-j3cub with two UAVs starting 500 m north of home (the SIH runway) at
    60 and 80 m, speeds the SIH airplane flies (10..20 m/s)."""
    text = (ROOT / "configs" / "paper-v-j3cub.toml").read_text()
    head = text[: text.index("[[uavs]]")].replace('name = "paper-v-j3cub"', 'name = "px4-twin-two"')
    head = head.replace("altitude = [200.0, 800.0]", "altitude = [20.0, 800.0]")
    head = head.replace("speed = [20.0, 40.0]", "speed = [10.0, 40.0]")
    head = head.replace('shape = "V"', 'shape = "custom"\noffsets = [[0.0, 0.0], [-90.0, -60.0]]')
    head = head.replace("spacing = [90.0, 60.0]", "")
    uavs = "".join(f"[[uavs]]\nid = {i}\nposition = [500.0, {e}, {h}]\nspeed = 15.0\ncourse = 0.0\n"
                   "flight_path_angle = 0.0\n\n" for i, e, h in ((1, 0.0, 60.0), (2, 300.0, 80.0)))
    p = tmp_path / "px4-twin-two.toml"
    p.write_text(head + uavs + text[text.index("[sim]"):])
    return p


def test_sitl_px4_without_runtime_is_one_line(tmp_path, run_cli, monkeypatch):
    monkeypatch.delenv(PX4_ENV, raising=False)
    scenario = two_uav_scenario_toml(tmp_path)
    code, out, err = run_cli("sitl", scenario, "--backend", "px4", "--vehicles", tmp_path / "v.toml")
    assert code == 2 and err.count("\n") == 1 and "RENDEZVOUS_PX4" in err
    assert not (tmp_path / "v.toml").exists()
    code, out, err = run_cli("sitl", scenario, "--backend", "px4", "--px4", tmp_path / "none.tgz")
    assert code == 2 and "none.tgz" in err and "no such file" in err


@pytest.mark.slow
def test_sitl_px4_fleet_takes_off_towards_the_starts_and_stops(tmp_path, run_cli):
    runtime = _runtime()
    scenario = two_uav_scenario_toml(tmp_path)
    vehicles = tmp_path / "vehicles.toml"
    code, out, err = run_cli("sitl", scenario, "--backend", "px4", "--px4", runtime, "--vehicles", vehicles,
                             "--duration", "40")
    assert code == 0, err
    from rendezvous.mav.gcs.vehicles import load_vehicles

    vs = load_vehicles(vehicles)
    assert [(v.uav, v.system_id, v.autopilot) for v in vs] == [(1, 1, "px4"), (2, 2, "px4")]
    assert all(v.connection.startswith("udpin:127.0.0.1:1867") for v in vs)
    lines = [ln for ln in out.splitlines() if ln.strip().startswith("UAV ") and "from its start" in ln]
    first = {int(ln.split()[1].rstrip(":")): ln for ln in lines[:2]}
    last = {int(ln.split()[1].rstrip(":")): ln for ln in lines[-2:]}
    for uav in (1, 2):
        d0 = float(first[uav].split(",")[1].split()[0])
        d1 = float(last[uav].split(",")[1].split()[0])
        assert "armed" in last[uav] and d1 < d0 - 150, (first[uav], last[uav])  # flew towards its start
    assert "every PX4 stopped" in out
    import subprocess

    assert "rendezvous-px4-" not in subprocess.run(["ps", "-eo", "args"], capture_output=True,
                                                     text=True).stdout  # nothing left running


def test_build_folder_runtime_and_instances_side_by_side(tmp_path):
    """A px4_sitl_default build folder works like the .tgz (bin linked, etc copied per instance);
    two instances get their own ports and answer on their own fixed ground-station address."""
    import tarfile

    from rendezvous.mav.gcs.protocol import MavlinkLink, PymavlinkSession
    from rendezvous.mav.links import parse_link

    runtime = Path(_runtime())
    if runtime.is_file():
        folder = tmp_path / "build"
        with tarfile.open(runtime) as tar:
            tar.extractall(folder, filter="tar")
        assert (folder / "bin" / "px4-commander").is_symlink()  # the symlinks survive
        runtime = folder
    scenario = scenario_from_dict({**tomllib.loads((ROOT / "configs" / "paper-v-j3cub.toml").read_text()),
                                   "name": "two"}, "<paper-v-j3cub>")
    with Px4Fleet(scenario, runtime, uav_ids=[3, 5], max_seconds=60) as fleet:
        ports = [inst.ports for inst in fleet.instances.values()]
        assert ports[1].instance > ports[0].instance
        assert [s for _, _, s in fleet.connections] == [3, 5]
        for _uav, connection, system_id in fleet.connections:
            link = MavlinkLink(parse_link(connection)).open()
            session = PymavlinkSession(link, system_id)
            try:
                info = session.connect(10)
                assert (info.system_id, info.autopilot, info.vehicle_type) == (system_id, 12, 1)
            finally:
                session.close()
                link.close()
        rc = fleet.instances[3].root / "etc" / "init.d-posix" / "px4-rc.mavlink"
        assert "-o $((18670+px4_instance))" in rc.read_text()
        assert not (runtime / "etc" / "init.d-posix" / "px4-rc.mavlink").read_text().count("18670")
