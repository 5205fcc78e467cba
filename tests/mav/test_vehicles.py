"""The vehicles file: strict reading, errors naming the file and key, and writing it back."""

from __future__ import annotations

import pytest
from rendezvous.mav.gcs.vehicles import VehiclesError, load_vehicles, save_vehicles, vehicles_toml

GOOD = """
[[vehicles]]
uav = 1
connection = "udpout:127.0.0.1:14560"
system_id = 1

[[vehicles]]
uav = 2
connection = "udpin:127.0.0.1:14550"
system_id = 2
component_id = 1
autopilot = "ardupilot"
name = "left"

[[vehicles]]
uav = 3
connection = "udpin:127.0.0.1:14550"   # shares the link with UAV 2
system_id = 3

[[vehicles]]
uav = 4
connection = "/dev/ttyUSB0"
baud = 57600
system_id = 4
"""


def write(tmp_path, text, name="vehicles.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_reads_the_file(tmp_path):
    vs = load_vehicles(write(tmp_path, GOOD))
    assert [v.uav for v in vs] == [1, 2, 3, 4]
    assert vs[0].link.kind == "udpout" and vs[0].link.port == 14560 and vs[0].component_id == 1
    assert vs[1].autopilot == "ardupilot" and vs[1].name == "left" and vs[0].autopilot is None
    assert vs[1].link.key == vs[2].link.key  # one shared link
    assert vs[3].link.baud == 57600 and vs[3].link.device == "/dev/ttyUSB0"
    assert vs[1].label == "UAV 2 'left' (system 2 on udpin:127.0.0.1:14550)"


def test_round_trip(tmp_path):
    vs = load_vehicles(write(tmp_path, GOOD))
    out = tmp_path / "again.toml"
    save_vehicles(out, vs, comment="written by a test")
    again = load_vehicles(out)
    assert [(v.uav, v.link, v.system_id, v.component_id, v.autopilot, v.name) for v in again] == \
           [(v.uav, v.link, v.system_id, v.component_id, v.autopilot, v.name) for v in vs]
    assert out.read_text().startswith("# written by a test")


def test_tuples_are_accepted_by_the_writer(tmp_path):
    text = vehicles_toml([(5, "udpout:127.0.0.1:14564", 5)])
    vs = load_vehicles(write(tmp_path, text))
    assert vs[0].uav == 5 and vs[0].connection == "udpout:127.0.0.1:14564"


@pytest.mark.parametrize("text, key, fragment", [
    ('[[vehicles]]\nuav = 1\nconnection = "udpout:127.0.0.1:1"\nsystem_id = 1\nsystem = 2\n',
     "vehicles[0].system", "unknown key"),
    ('[[vehicles]]\nuav = 1\nconnection = "udpout:127.0.0.1:1"\n', "vehicles[0].system_id", "missing"),
    ('[[vehicles]]\nuav = 1\nconnection = "udpout:127.0.0.1:1"\nsystem_id = 300\n',
     "vehicles[0].system_id", "<= 255"),
    ('[[vehicles]]\nuav = 1\nconnection = "udp-out:1"\nsystem_id = 1\n',
     "vehicles[0].connection", "is not a connection string"),
    ('[[vehicles]]\nuav = 1\nconnection = "udpout:127.0.0.1:1"\nsystem_id = 1\nbaud = 57600\n',
     "vehicles[0].baud", "only serial links"),
    ('[[vehicles]]\nuav = 1\nconnection = "udpout:127.0.0.1:1"\nsystem_id = 1\nautopilot = "inav"\n',
     "vehicles[0].autopilot", "expected one of"),
    ('[[vehicles]]\nuav = 1\nconnection = "udpout:127.0.0.1:1"\nsystem_id = 1\n'
     '[[vehicles]]\nuav = 1\nconnection = "udpout:127.0.0.1:2"\nsystem_id = 2\n',
     "vehicles[1].uav", "already given in vehicles[0]"),
    ('[[vehicles]]\nuav = 1\nconnection = "udpin:127.0.0.1:9"\nsystem_id = 1\n'
     '[[vehicles]]\nuav = 2\nconnection = "udpin:localhost:9"\nsystem_id = 1\n',
     "vehicles[1].system_id", "need different system ids"),
    ('vehicle = []\n', "vehicle", "unknown key 'vehicle' (did you mean 'vehicles'?)"),
    ('name = "x"\n', "vehicles", "missing"),
    ('[[vehicles]]\nuav = 1\nconection = "udpout:127.0.0.1:1"\nsystem_id = 1\n',
     "vehicles[0].conection", "unknown key 'conection' (did you mean 'connection'?)"),
    ('[[vehicles]]\nuav = "one"\nconnection = "udpout:127.0.0.1:1"\nsystem_id = 1\n',
     "vehicles[0].uav", "expected an integer"),
])
def test_errors(tmp_path, text, key, fragment):
    p = write(tmp_path, text)
    with pytest.raises(VehiclesError) as exc:
        load_vehicles(p)
    assert str(exc.value).startswith(f"{p}: {key}: "), str(exc.value)
    assert fragment in str(exc.value)


def test_unreadable_files(tmp_path):
    with pytest.raises(VehiclesError, match="no such file"):
        load_vehicles(tmp_path / "none.toml")
    with pytest.raises(VehiclesError, match="not valid TOML"):
        load_vehicles(write(tmp_path, "[[vehicles]\nuav = 1\n"))
    with pytest.raises(VehiclesError, match="no vehicles"):
        load_vehicles(write(tmp_path, "vehicles = []\n"))


def test_a_byte_order_mark_is_accepted(tmp_path):
    p = tmp_path / "vehicles.toml"
    p.write_bytes(b"\xef\xbb\xbf" + b'[[vehicles]]\nuav = 1\nconnection = "udpout:127.0.0.1:14560"\n'
                  b"system_id = 1\n")
    assert [v.uav for v in load_vehicles(p)] == [1]


def test_a_binary_vehicles_file_is_one_line_and_exit_2(tmp_path, run_cli):
    p = tmp_path / "vehicles.toml"
    p.write_bytes(b"\xb9\x00\xff garbage")
    with pytest.raises(VehiclesError, match="UTF-8"):
        load_vehicles(p)
    code, _, err = run_cli("download", "--vehicles", p, "--uav", "1", "--format", "qgc",
                           "--out", tmp_path / "m.plan")
    assert code == 2 and err.count("\n") == 1 and str(p) in err and "Traceback" not in err
