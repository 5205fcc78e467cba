"""Exports read by independent readers: MAVSDK's QGroundControl and Mission Planner importers (given
a real peer on loopback UDP: a heartbeat sender claiming the autopilot type) and
pymavlink's MAVWPLoader see the same mission as the one built in memory; our own readers round
trip all three formats; the `export` verb refuses bad plans with exit 2 and writes nothing."""

from __future__ import annotations

import json
import os
import re
import socket
import stat
import threading
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavwp
from pymavlink.dialects.v20 import common as mavlink2
from rendezvous.mav.missions.build import MissionOptions, build_missions
from rendezvous.mav.missions.fence import fence_items
from rendezvous.mav.missions.formats import (
    FORMATS,
    MissionFile,
    MissionFileError,
    home_line_item,
    read_mission_file,
    read_mission_json,
    read_qgc_plan,
    read_wpl,
)
from rendezvous.mav.missions.items import CMD_NAV_WAYPOINT, MissionItem
from rendezvous.mav.missions.schedule import recover_schedule
from rendezvous.planner.assignment import assign
from rendezvous.planner.guess import guess_plan
from rendezvous.planner.plan_io import plan_to_json, save_plan
from rendezvous.planner.scenario import load_scenario

from rendezvous.infra.errors import PlanError
from rendezvous.infra.output import OutputError
from rendezvous.testing.network import free_port
from rendezvous.workflows.export import MANIFEST, export_plan, write_missions

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
MAV_AUTOPILOT = {"ardupilot": mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, "px4": mavlink2.MAV_AUTOPILOT_PX4,
                 "generic": mavlink2.MAV_AUTOPILOT_GENERIC}
FIELDS = ("seq", "frame", "command", "current", "autocontinue", "param1", "param2", "param3", "param4",
          "x", "y", "z", "mission_type")


@pytest.fixture(scope="module")
def plan():
    s = load_scenario(CONFIGS / "paper-v-j3cub.toml")
    return guess_plan(s, assign(s))  # the SCP is not in yet: its guess has the same structure


@contextmanager
def mavsdk_mission_raw(autopilot: str):
    """MAVSDK (ground station) on a loopback UDP port, discovering a real peer: heartbeats encoded
    by pymavlink and sent from a UDP socket, claiming `autopilot` (MAVSDK's importers put home at
    seq 0 for ArduPilot only). The sender uses pymavlink's dialect directly, not a mavutil
    connection, whose MAVLink 1 -> 2 auto-switch would change pymavlink's global dialect while
    other code (mavwp) uses it."""
    from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk
    from mavsdk.plugins.mission_raw import MissionRaw

    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    stop = threading.Event()
    beat = None
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for _ in range(5):
            port = free_port()
            if sdk.add_any_connection(f"udpin://127.0.0.1:{port}") == ConnectionResult.SUCCESS:
                break
        else:
            raise RuntimeError("MAVSDK could not bind a loopback port")
        sock.bind(("127.0.0.1", 0))
        sock.setblocking(False)
        encoder = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        packet = bytes(encoder.heartbeat_encode(mavlink2.MAV_TYPE_FIXED_WING, MAV_AUTOPILOT[autopilot], 0,
                                                0, mavlink2.MAV_STATE_STANDBY).pack(encoder))

        def heartbeats() -> None:
            while not stop.is_set():
                sock.sendto(packet, ("127.0.0.1", port))
                try:
                    while sock.recv(4096):  # drop what MAVSDK sends back
                        pass
                except (BlockingIOError, OSError):
                    pass
                stop.wait(0.1)

        beat = threading.Thread(target=heartbeats, daemon=True)
        beat.start()
        system = sdk.first_autopilot(10.0)
        assert system is not None, "MAVSDK did not discover the heartbeat peer"
        yield MissionRaw(system)
    finally:
        stop.set()
        if beat is not None:
            beat.join(2.0)
        sock.close()
        sdk.destroy()


def as_tuple(it) -> tuple:
    return tuple(getattr(it, f) for f in FIELDS)


def export(plan, tmp_path, fmt, autopilot, **kw):
    out = tmp_path / f"{fmt}-{autopilot}"
    files = export_plan(plan, out, fmt, autopilot, force=True, **kw)
    missions = build_missions(plan, MissionOptions(autopilot=autopilot, altitude=kw.get("altitude",
                                                                                        "relative")))
    return out, files, missions


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4", "generic"])
def test_qgc_plan_read_by_mavsdk(plan, tmp_path, autopilot):
    out, files, missions = export(plan, tmp_path, "qgc", autopilot, fence=True)
    assert sorted(p.name for p in files) == sorted(f"uav{i}.plan" for i in missions)
    fence = fence_items(plan.scenario)
    with mavsdk_mission_raw(autopilot) as raw:
        for uav, tm in missions.items():
            data = raw.import_qgroundcontrol_mission(str(out / f"uav{uav}.plan"))
            got = [as_tuple(it) for it in data.mission_items]
            assert got == [as_tuple(it) for it in tm.items]  # commands, frames, exact e7, float32
            assert [as_tuple(it) for it in data.geofence_items] == [as_tuple(it) for it in fence]
            assert data.rally_items == []
            # ours reads it the same way
            assert [as_tuple(it) for it in read_qgc_plan(out / f"uav{uav}.plan").items] == got


def test_plan_file_contents(plan, tmp_path):
    out, _, missions = export(plan, tmp_path, "qgc", "ardupilot", fence=True, fence_zone=True)
    d = json.loads((out / "uav3.plan").read_text())
    assert d["fileType"] == "Plan" and d["version"] == 1
    m = d["mission"]
    assert (m["version"], m["firmwareType"], m["vehicleType"]) == (2, 3, 1)
    assert m["cruiseSpeed"] == 30.0 and m["hoverSpeed"] > 0
    assert m["plannedHomePosition"] == [47.397742, 8.545594, 488.0]
    assert len(m["items"]) == len(missions[3].items) - 1  # ArduPilot's home is plannedHomePosition
    first = m["items"][0]
    assert first["type"] == "SimpleItem" and first["command"] == 16 and first["frame"] == 6
    assert first["AltitudeMode"] == 1 and first["Altitude"] == first["params"][6]
    assert first["doJumpId"] == 1 and m["items"][-1]["doJumpId"] == len(m["items"])
    assert first["params"][4] == missions[3].items[1].x / 1e7
    circles = d["geoFence"]["circles"]
    assert len(circles) == len(plan.scenario.obstacles) + 1 and circles[-1]["inclusion"] is True
    assert circles[0]["circle"]["radius"] == plan.scenario.obstacles[0].radius
    assert d["geoFence"]["version"] == 2 and d["rallyPoints"] == {"points": [], "version": 2}
    px4 = json.loads(export(plan, tmp_path, "qgc", "px4")[0].joinpath("uav3.plan").read_text())
    assert px4["mission"]["firmwareType"] == 12 and px4["geoFence"]["circles"] == []


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_wpl_read_by_mavsdk_and_pymavlink(plan, tmp_path, autopilot):
    out, _, missions = export(plan, tmp_path, "wpl", autopilot, altitude="amsl")
    home = (47.397742, 8.545594, 488.0)
    with mavsdk_mission_raw(autopilot) as raw:
        for uav, tm in missions.items():
            path = out / f"uav{uav}.waypoints"
            lines = path.read_text().splitlines()
            # line 0 is home for every flavour: ArduPilot's own seq-0 item, else a home line
            in_file = tm.items if autopilot == "ardupilot" else [home_line_item(home)] + [
                it.with_seq(k + 1) for k, it in enumerate(tm.items)]
            assert lines[0] == "QGC WPL 110" and len(lines) == len(in_file) + 1
            for line, it in zip(lines[1:], in_file, strict=True):
                f = line.split("\t")
                assert len(f) == 12
                if it.command < 100:
                    assert re.fullmatch(r"-?\d+\.\d{7}", f[8]) and re.fullmatch(r"-?\d+\.\d{7}", f[9])
            imported = raw.import_mission_planner_mission(str(path)).mission_items
            assert [it.current for it in imported] == [1] + [0] * (len(imported) - 1)  # MAVSDK's rule
            got = [as_tuple(it) for it in imported]
            mine = [as_tuple(it) for it in in_file]
            if autopilot == "ardupilot":
                # MAVSDK 4.1 puts home at seq 0 for ArduPilot by copying the first line, which in a
                # Mission Planner file already is home: it is there twice
                assert got[0][4:] == got[1][4:] == mine[0][4:]
                got = got[1:]
            # for PX4, MAVSDK's importer keeps line 0 (home) as a mission item, unlike QGroundControl
            assert [g[1:3] + g[4:] for g in got] == [m[1:3] + m[4:] for m in mine]  # all but seq, current
            # pymavlink's loader: MISSION_ITEM with float lat/lon in degrees
            loader = mavwp.MAVWPLoader()
            assert loader.load(str(path)) == len(in_file)
            for k, it in enumerate(in_file):
                w = loader.wp(k)
                assert (w.seq, w.current, w.frame, w.command, w.autocontinue) == (
                    it.seq, it.current, it.frame, it.command, it.autocontinue)
                assert (w.param1, w.param2, w.param3, w.param4) == (it.param1, it.param2, it.param3,
                                                                    it.param4)
                if it.command < 100:
                    assert abs(w.x - it.x * 1e-7) <= 1e-7 and abs(w.y - it.y * 1e-7) <= 1e-7
                    assert round(w.x * 1e7) == it.x and round(w.y * 1e7) == it.y
                assert w.z == pytest.approx(it.z, abs=1e-9)
            assert [as_tuple(it) for it in read_wpl(path).items] == mine
            assert [as_tuple(it) for it in read_wpl(path, autopilot=autopilot).items] == [
                as_tuple(it) for it in tm.items]  # what the vehicle holds
            assert read_wpl(path).home == home


def test_json_mission_and_schedules_from_every_file(plan, tmp_path):
    outs = {fmt: export(plan, tmp_path, fmt, "ardupilot", fence=True) for fmt in ("qgc", "wpl", "json")}
    _, _, missions = outs["json"]
    home = (47.397742, 8.545594, 488.0)
    for uav, tm in missions.items():
        path = outs["json"][0] / f"uav{uav}.mission.json"
        raw = json.loads(path.read_text())
        assert raw["format"] == "rendezvous.mission/1" and raw["autopilot"] == "ardupilot"
        assert raw["home"] == {"lat": home[0], "lon": home[1], "alt": home[2]}
        assert set(raw["items"][0]) == set(FIELDS)
        assert raw["uav"] == uav and raw["waypoints"] == len(tm.nodes)
        assert [p["t"] for p in raw["planned"]] == [w.t for w in tm.planned]
        mf = read_mission_json(path)
        assert mf.items == tm.items and mf.fence == fence_items(plan.scenario)
        assert mf.planned == raw["planned"] and mf.home == home
        planned = np.array([w.t for w in tm.planned])
        for fmt, ext in (("qgc", ".plan"), ("wpl", ".waypoints"), ("json", ".mission.json")):
            f = read_mission_file(outs[fmt][0] / f"uav{uav}{ext}")
            assert f.home == home  # WPL: from ArduPilot's home line
            sched = recover_schedule(f.items, f.home)
            assert np.max(np.abs(sched.times - planned)) < 0.05


def test_readers_name_the_file_and_field(tmp_path):
    bad = tmp_path / "x.plan"
    bad.write_text(json.dumps({"fileType": "Plan", "version": 1, "mission": {"version": 3}}))
    with pytest.raises(MissionFileError, match=r"x\.plan: mission\.version: expected 2"):
        read_qgc_plan(bad)
    wpl = tmp_path / "x.waypoints"
    wpl.write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.0\t8.0\n")
    with pytest.raises(MissionFileError, match="line 2: expected 12"):
        read_wpl(wpl)
    js = tmp_path / "x.mission.json"
    js.write_text(json.dumps({"format": "rendezvous.mission/1", "items": [{"seq": 0}]}))
    with pytest.raises(MissionFileError, match=r"items\[0\]\.frame: missing"):
        read_mission_json(js)
    with pytest.raises(MissionFileError, match="unknown mission file type"):
        read_mission_file(tmp_path / "x.kml")


def test_writers_take_items_not_plans(tmp_path):
    """A downloaded mission (here: hand-made items) goes through the same writers."""
    from rendezvous.mav.missions.formats import write_mission_file

    items = [MissionItem(seq=0, frame=0, command=16, x=473977420, y=85455940, z=488.0),
             MissionItem(seq=1, frame=3, command=16, current=1, x=474000000, y=-85455940, z=100.25)]
    mf = MissionFile(items=items, home=(47.397742, 8.545594, 488.0), autopilot="ardupilot")
    for name in ("a.plan", "a.waypoints", "a.mission.json"):
        write_mission_file(tmp_path / name, mf)
        back = read_mission_file(tmp_path / name)
        assert [(i.command, i.x, i.y, i.z) for i in back.items[1:]] == [(16, 474000000, -85455940, 100.25)]
    assert "-8.5455940" in (tmp_path / "a.waypoints").read_text()


# ------------------------------------------------------------------------------------------------
# the export verb


def write_plan(path: Path, plan, edit=None) -> Path:
    data = plan_to_json(plan)
    if edit:
        edit(data)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data))
    return path


def test_cli_export(plan, tmp_path, run_cli):
    src = tmp_path / "run" / "plan.json"
    src.parent.mkdir()
    save_plan(plan, src)
    out = tmp_path / "missions"
    code, stdout, err = run_cli("export", src, "--format", "qgc", "--autopilot", "px4", "--out", out,
                                "--force", "--fence", "--max-error", "10")
    assert code == 0, err
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted([f"uav{i}.plan" for i in range(1, 8)] + ["missions.png", MANIFEST])
    assert "not converged" in stdout and "wrote 8 files" in stdout
    d = json.loads((out / "uav1.plan").read_text())
    assert d["mission"]["firmwareType"] == 12 and len(d["geoFence"]["circles"]) == 6
    # a folder holding plan.json works too, and an existing output folder keeps other files
    (out / "notes.txt").write_text("keep")
    code, _, err = run_cli("export", src.parent, "--format", "json", "--out", out, "--force",
                           "--altitude", "amsl", "--no-plot")
    assert code == 0, err
    assert (out / "notes.txt").read_text() == "keep" and (out / "uav7.mission.json").exists()
    assert json.loads((out / "uav7.mission.json").read_text())["items"][1]["frame"] == 5
    assert not list(tmp_path.glob("**/.export-*"))


def test_cli_refuses_bad_plans_and_writes_nothing(plan, tmp_path, run_cli):
    def status_converged(d):
        d["status"] = "converged"

    cases = {
        "not-converged": (None, "status: the plan is not converged"),
        "format": (lambda d: d.update(format="rendezvous.plan/2"), "format: expected 'rendezvous.plan/1'"),
        "origin": (lambda d: d.pop("origin"), "origin: missing"),
        "limits": (lambda d: (status_converged(d), d["uavs"][2]["V"].__setitem__(5, 55.0)),
                   "uavs: the trajectory breaks the limits: UAV 3: V = 55"),
    }
    for name, (edit, message) in cases.items():
        src = write_plan(tmp_path / name / "plan.json", plan, edit)
        out = tmp_path / f"out-{name}"
        code, stdout, err = run_cli("export", src, "--out", out)
        assert code == 2, (name, err)
        assert message in err and str(src) in err and "Traceback" not in err
        assert err.count("\n") == 1
        assert not out.exists() and not list(tmp_path.glob("**/.export-*"))
    code, _, err = run_cli("export", tmp_path / "nothing.json", "--out", tmp_path / "o")
    assert code == 2 and "cannot read the file" in err
    code, _, err = run_cli("export", src, "--out", tmp_path / "o", "--max-error", "-3")
    assert code == 2 and "positive" in err


def test_failure_while_writing_leaves_no_partial_set(plan, tmp_path, monkeypatch):
    import rendezvous.workflows.export

    real = rendezvous.workflows.export.mission_file_text
    calls = []

    def failing(*args, **kw):  # fault injection: the disk fills up at the fourth file
        calls.append(1)
        if len(calls) == 4:
            raise OSError(28, "No space left on device")
        return real(*args, **kw)

    monkeypatch.setattr(rendezvous.workflows.export, "mission_file_text", failing)
    out = tmp_path / "out"
    with pytest.raises(OutputError, match="cannot write the missions: No space left on device"):
        export_plan(plan, out, "qgc", force=True)
    assert not out.exists() and list(tmp_path.iterdir()) == []
    out.mkdir()
    (out / "uav1.plan").write_text("old")
    calls.clear()
    with pytest.raises(OutputError, match=str(out)):
        export_plan(plan, out, "qgc", force=True)
    assert [p.name for p in out.iterdir()] == ["uav1.plan"] and (out / "uav1.plan").read_text() == "old"


def test_export_plan_checks(plan, tmp_path):
    with pytest.raises(PlanError, match="not converged"):
        export_plan(plan, tmp_path / "o", "qgc")
    with pytest.raises(ValueError, match="unknown format"):
        export_plan(plan, tmp_path / "o", "kml", force=True)
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------------------------------------
# read the way QGroundControl reads


def qgc_load_wpl(path: Path) -> tuple[tuple[float, float, float], list[dict]]:
    """QGroundControl's reading of a text mission (MissionController::_loadTextMissionFile with
    MissionItem::load(QTextStream&)): the first line split on spaces must be QGC WPL 110; every
    following line split on tabs must have exactly 12 fields, else "The mission file is corrupted";
    the first item's coordinate (params 5-7) becomes the planned home position and is not a mission
    item; the others are appended as mission items."""
    lines = path.read_bytes().decode("utf-8").split("\n")
    if lines and lines[-1] == "":
        lines.pop()  # QTextStream::atEnd() after the last newline
    assert lines[0].split(" ") == ["QGC", "WPL", "110"]
    home = None
    items = []
    for line in lines[1:]:
        f = line.rstrip("\r").split("\t")
        assert len(f) == 12, f"The mission file is corrupted: {line!r}"
        item = {"seq": int(f[0]), "current": int(f[1]) == 1, "frame": int(f[2]), "command": int(f[3]),
                "params": [float(v) for v in f[4:11]], "autocontinue": int(f[11]) == 1}
        if home is None:
            home = tuple(item["params"][4:7])
        else:
            items.append(item)
    assert home is not None
    return home, items


def qgc_load_plan(path: Path) -> tuple[tuple[float, float, float], list[dict], int]:
    """QGroundControl's reading of a .plan (PlanMasterController / MissionController V2): fileType
    "Plan", version 1, the mission, geoFence and rallyPoints objects; mission version 2 with
    firmwareType, vehicleType, cruiseSpeed, hoverSpeed, plannedHomePosition [lat, lon, alt] and
    items of type SimpleItem with autoContinue, command, frame and 7 params."""
    data = json.loads(path.read_text(encoding="utf-8"))
    assert data["fileType"] == "Plan" and data["version"] == 1
    assert {"mission", "geoFence", "rallyPoints", "groundStation"} <= set(data)
    m = data["mission"]
    assert m["version"] == 2
    assert {"firmwareType", "vehicleType", "cruiseSpeed", "hoverSpeed", "plannedHomePosition",
            "items"} <= set(m)
    assert len(m["plannedHomePosition"]) == 3
    items = []
    for j in m["items"]:
        assert j["type"] == "SimpleItem" and {"autoContinue", "command", "frame", "params"} <= set(j)
        assert len(j["params"]) == 7
        items.append({"frame": j["frame"], "command": j["command"],
                      "params": [float("nan") if v is None else float(v) for v in j["params"]],
                      "autocontinue": j["autoContinue"]})
    return tuple(m["plannedHomePosition"]), items, m["firmwareType"]


def _qgc_view(items: list[MissionItem]) -> list[tuple]:
    return [(it.frame, it.command, *(round(v, 4) for v in (it.param1, it.param2, it.param3, it.param4)),
             round(it.lat, 7) if it.command < 100 else 0.0, round(it.lon, 7) if it.command < 100 else 0.0,
             round(float(it.z), 3)) for it in items]


def _qgc_items(items: list[dict]) -> list[tuple]:
    out = []
    for it in items:
        p = it["params"]
        pos = it["command"] < 100
        out.append((it["frame"], it["command"], *(round(v, 4) for v in p[:4]),
                    round(p[4], 7) if pos else 0.0, round(p[5], 7) if pos else 0.0, round(p[6], 3)))
    return out


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4", "generic"])
def test_every_flavour_reads_in_qgroundcontrol_with_home_and_all_waypoints(plan, tmp_path, autopilot):
    home = (47.397742, 8.545594, 488.0)
    wpl, _, missions = export(plan, tmp_path, "wpl", autopilot)
    qgc, _, _ = export(plan, tmp_path, "qgc", autopilot)
    for uav, tm in missions.items():
        # what QGroundControl shows as the mission: the vehicle's items without its home item
        expected = _qgc_view(tm.items[1:] if autopilot == "ardupilot" else tm.items)
        qhome, qitems = qgc_load_wpl(wpl / f"uav{uav}.waypoints")
        assert qhome == pytest.approx(home, abs=1e-7)
        assert _qgc_items(qitems) == expected  # no waypoint taken for home
        assert qitems[0]["command"] == CMD_NAV_WAYPOINT and qitems[0]["current"]  # node 0 first
        phome, pitems, firmware = qgc_load_plan(qgc / f"uav{uav}.plan")
        assert phome == pytest.approx(home, abs=1e-7)
        assert _qgc_items(pitems) == expected
        assert firmware == {"ardupilot": 3, "px4": 12, "generic": 0}[autopilot]


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4", "generic"])
def test_schedule_recovered_from_every_format_and_flavour(plan, tmp_path, autopilot):
    outs = {fmt: export(plan, tmp_path, fmt, autopilot) for fmt in ("qgc", "wpl", "json")}
    missions = outs["json"][2]
    for uav, tm in missions.items():
        planned = np.array([w.t for w in tm.planned])
        for fmt, (out, _, _) in outs.items():
            f = read_mission_file(out / f"uav{uav}{FORMATS[fmt]}")
            assert f.home == pytest.approx((47.397742, 8.545594, 488.0), abs=1e-7)
            sched = recover_schedule(f.items, f.home)
            assert np.max(np.abs(sched.times - planned)) < 0.05, (fmt, uav)


def test_readers_accept_a_byte_order_mark(plan, tmp_path):
    for fmt in ("qgc", "wpl", "json"):
        out, _, missions = export(plan, tmp_path, fmt, "px4")
        path = out / f"uav1{FORMATS[fmt]}"
        plain = read_mission_file(path, autopilot="px4")
        path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
        assert read_mission_file(path, autopilot="px4").items == plain.items == missions[1].items


# ------------------------------------------------------------------------------------------------
# files people can rely on


def test_export_folder_holds_exactly_the_plans_missions_and_never_loses_a_users_file(plan, tmp_path):
    out = tmp_path / "out"
    missions = build_missions(plan, MissionOptions())
    write_missions(plan, missions, out, "qgc")  # an older export of all 7 UAVs
    (out / "uav6.plan").write_text((out / "uav6.plan").read_text() + " ")  # the user edited it
    (out / "uav9.plan").write_text("the user's own")
    (out / "notes.txt").write_text("mine")
    notes: list[str] = []
    smaller = {k: v for k, v in missions.items() if k <= 5}
    files = write_missions(plan, smaller, out, "qgc", notes=notes)
    assert sorted(p.name for p in files) == [f"uav{k}.plan" for k in range(1, 6)]
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted([f"uav{k}.plan" for k in range(1, 7)] + ["uav9.plan", "notes.txt", MANIFEST])
    assert not (out / "uav7.plan").exists()  # ours, unchanged: removed
    assert (out / "uav9.plan").read_text() == "the user's own" and (out / "notes.txt").read_text() == "mine"
    assert any("uav6.plan" in n and "changed since" in n for n in notes)
    assert any("uav9.plan" in n and "not written by export" in n for n in notes)
    manifest = json.loads((out / MANIFEST).read_text())
    assert sorted(manifest["files"]) == [f"uav{k}.plan" for k in range(1, 6)]
    # a format change replaces the earlier export's files of the other format
    write_missions(plan, smaller, out, "wpl")
    assert not any((out / f"uav{k}.plan").exists() for k in range(1, 6))
    assert all((out / f"uav{k}.waypoints").exists() for k in range(1, 6))


def test_output_files_are_readable_like_any_other_file(plan, tmp_path):
    from rendezvous.infra.output import write_json, write_text_atomic

    old = os.umask(0o022)
    try:
        out, files, _ = export(plan, tmp_path, "json", "px4")
        write_json(tmp_path / "x.json", {"a": 1})
        write_text_atomic(tmp_path / "key.txt", "secret", secret=True)
    finally:
        os.umask(old)
    for path in [*files, out / MANIFEST, tmp_path / "x.json"]:
        assert stat.S_IMODE(path.stat().st_mode) == 0o644, path
    assert stat.S_IMODE((tmp_path / "key.txt").stat().st_mode) == 0o600


def test_export_checks_its_output_folder_before_any_work(plan, tmp_path, run_cli, monkeypatch):
    src = write_plan(tmp_path / "run" / "plan.json", plan)
    a_file = tmp_path / "a-file"
    a_file.write_text("keep me")
    cases = [(a_file, "is a file, not a folder"), (a_file / "sub", "is a file, not a folder")]
    for out, message in cases:
        code, stdout, err = run_cli("export", src, "--out", out, "--force")
        assert code == 2 and message in err and str(out) in err, err
        assert err.count("\n") == 1 and "Traceback" not in err and stdout == ""
    assert a_file.read_text() == "keep me"
    if os.geteuid() != 0:  # root may write anywhere
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        code, _, err = run_cli("export", src, "--out", locked / "out", "--force")
        assert code == 2 and "permission denied" in err
    # disk full while writing: one line, and the earlier result is intact
    good = tmp_path / "good"
    assert run_cli("export", src, "--out", good, "--force", "--no-plot")[0] == 0
    before = {p.name: p.read_bytes() for p in good.iterdir()}

    def full(*args, **kw):
        raise OSError(28, "No space left on device")

    import rendezvous.workflows.export

    monkeypatch.setattr(rendezvous.workflows.export, "mission_file_text", full)
    code, _, err = run_cli("export", src, "--out", good, "--format", "wpl", "--force", "--no-plot")
    assert code == 2 and "No space left on device" in err and str(good) in err
    assert err.count("rendezvous: error") == 1 and "Traceback" not in err  # (--force's warnings aside)
    assert {p.name: p.read_bytes() for p in good.iterdir()} == before
