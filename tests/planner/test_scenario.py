"""Scenario loading: the paper configs reproduce Tables 1-3 and Eq. (35); bad input is one clear
message naming the file and key, with exit status 2."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from rendezvous.planner.scenario import load_scenario, scenario_from_dict

from rendezvous.infra.errors import ScenarioError

TABLE1 = {
    "v": [(0, 0), (-90, -60), (90, -60), (-180, -120), (180, -120), (-270, -180), (270, -180)],
    "line": [(0, 0), (-130, 0), (130, 0), (-260, 0), (260, 0), (-390, 0), (390, 0)],
    "column": [(0, 0), (0, -130), (0, 130), (0, -260), (0, 260), (0, -390), (0, 390)],
}
TABLE2 = [
    (2500, 1200, 600, 0.0), (2000, 2000, 600, -math.pi / 4), (5500, 3500, 400, 3 * math.pi / 2),
    (2500, 2800, 450, math.pi / 2), (5000, 1500, 450, 0.0), (3000, 1500, 650, math.pi),
    (5800, 2200, 400, 3 * math.pi / 2),
]
TABLE3 = [((3000, 2700), 200), ((3000, 2000), 250), ((3500, 1500), 300), ((4500, 1500), 300),
          ((5000, 2700), 200), ((5000, 2000), 250)]


@pytest.mark.parametrize("shape", ["v", "line", "column"])
@pytest.mark.parametrize("j3cub", [False, True])
def test_paper_configs_reproduce_the_tables(configs, shape, j3cub):
    s = load_scenario(configs / f"paper-{shape}{'-j3cub' if j3cub else ''}.toml")
    assert s.n == 7 and s.rendezvous_time == 80.0 and s.intervals == 40 and s.separation == 100.0
    assert s.zone.center == (4000.0, 2500.0) and s.zone.radius == 400.0
    np.testing.assert_array_equal(s.formation.offsets[:, :2], np.array(TABLE1[shape], float))
    assert [(o.center, o.radius) for o in s.obstacles] == [((float(a), float(b)), float(r))
                                                           for (a, b), r in TABLE3]
    for u, (x, y, h, chi) in zip(s.uavs, TABLE2, strict=True):
        assert u.position == (x, y, h) and u.speed == 30.0
        assert math.isclose(u.course, chi, abs_tol=1e-12) and u.flight_path_angle == 0.0
    assert (s.final.altitude, s.final.speed, s.final.course) == (500.0, 30.0, 0.0)
    lim = s.limits
    assert lim.altitude == (200.0, 800.0) and lim.speed == (20.0, 40.0)
    if j3cub:
        assert lim.accel_max[0] <= 0.5 and lim.accel_min[0] >= -0.5
        assert abs(lim.accel_min[1]) <= 5.0 and lim.accel_max[1] <= 5.0
        assert math.isclose(lim.flight_path_angle[1], math.radians(5.0))
    else:
        assert lim.accel_min == (-5.0, -5.0, -10.0) and lim.accel_max == (10.0, 5.0, 5.0)
        assert np.allclose(lim.flight_path_angle, (-math.pi / 6, math.pi / 6))
        assert lim.separation_margin == 0.0 and lim.speed_headroom == 0.0


def test_round_trip_through_the_file_form(configs):
    for path in sorted(configs.glob("*.toml")):
        s = load_scenario(path)
        again = scenario_from_dict(s.to_dict(), "<round trip>")
        assert again == s, path.name


def test_named_shapes_match_the_issue_rule():
    base = tomllib.loads(_paper_text())
    base["formation"] = {"shape": "V", "spacing": [10.0, 20.0]}
    base["separation"] = 5.0
    s = scenario_from_dict(base)
    assert s.formation.offsets[:, :2].tolist() == [[0, 0], [-10, -20], [10, -20], [-20, -40],
                                                   [20, -40], [-30, -60], [30, -60]]


def _paper_text() -> str:
    from rendezvous.infra.resources import config_path

    return config_path("paper-v.toml").read_text()


def _mutated(tmp_path, edit):  # noqa: ANN001
    data = tomllib.loads(_paper_text())
    edit(data)
    path = tmp_path / "bad.toml"
    path.write_text(_dump(data))
    return path


def _dump(data: dict) -> str:
    """A tiny TOML writer for the test scenarios (tables, arrays of tables, scalars, lists)."""
    def val(v):  # noqa: ANN001
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v + '"'
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(v)

    lines, tables, arrays = [], [], []
    for k, v in data.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            arrays.append((k, v))
        else:
            lines.append(f"{k} = {val(v)}")
    for k, v in tables:
        lines.append(f"[{k}]")
        lines += [f"{kk} = {val(vv)}" for kk, vv in v.items()]
    for k, items in arrays:
        for item in items:
            lines.append(f"[[{k}]]")
            lines += [f"{kk} = {val(vv)}" for kk, vv in item.items()]
    return "\n".join(lines) + "\n"


BAD_CASES = {
    "missing key": (lambda d: d["zone"].pop("radius"), "zone.radius", "missing"),
    "misspelt required key": (lambda d: d["zone"].__setitem__("radiuss", d["zone"].pop("radius")),
                              "zone.radiuss", "unknown key 'radiuss' (did you mean 'radius'?)"),
    "misspelt optional key": (lambda d: d["limits"].__setitem__("spead", [20.0, 40.0]), "limits.spead",
                              "unknown key 'spead' (did you mean 'speed'?)"),
    "misspelt key": (lambda d: d["limits"].__setitem__("spead", [20.0, 40.0]), "limits.spead",
                     "unknown key"),
    "misspelt top-level key": (lambda d: d.__setitem__("rendezvous_tme", 80.0), "rendezvous_tme",
                               "unknown key"),
    "wrong type": (lambda d: d.__setitem__("intervals", "forty"), "intervals", "expected an integer"),
    "bool is not a number": (lambda d: d["final"].__setitem__("speed", True), "final.speed",
                             "expected a number"),
    "negative radius": (lambda d: d["obstacles"][2].__setitem__("radius", -5.0),
                        "obstacles[2].radius", "positive"),
    "negative zone radius": (lambda d: d["zone"].__setitem__("radius", -400.0), "zone.radius",
                             "positive"),
    "speed outside limits": (lambda d: d["uavs"][1].__setitem__("speed", 45.0), "uavs[1].speed",
                             "outside limits.speed"),
    "altitude outside limits": (lambda d: d["uavs"][3]["position"].__setitem__(2, 900.0),
                                "uavs[3].position[2]", "outside limits.altitude"),
    "gamma outside limits": (lambda d: d["uavs"][0].__setitem__("flight_path_angle", 40.0),
                             "uavs[0].flight_path_angle", "outside limits.flight_path_angle"),
    "duplicate ids": (lambda d: d["uavs"][4].__setitem__("id", 2), "uavs[4].id", "duplicate UAV id"),
    "point count": (lambda d: d.__setitem__("formation", {"shape": "custom",
                                                          "offsets": [[0, 0], [200, 0]]}),
                    "formation.offsets", "expected 7 formation points"),
    "does not fit the zone": (lambda d: d["formation"].__setitem__("spacing", [300.0, 60.0]),
                              "formation", "does not fit in the zone"),
    "wrong vector length": (lambda d: d["uavs"][0].__setitem__("position", [1.0, 2.0]),
                            "uavs[0].position", "expected a list of 3 numbers"),
    "bad shape": (lambda d: d["formation"].__setitem__("shape", "W"), "formation.shape",
                  "expected one of"),
    "inverted interval": (lambda d: d["limits"].__setitem__("speed", [40.0, 20.0]), "limits.speed",
                          "min < max"),
    "starts inside an obstacle": (lambda d: d["uavs"][0].__setitem__("position",
                                                                     [3000.0, 2700.0, 500.0]),
                                  "uavs[0].position", "inside obstacles[0]"),
    "nan in a table of rows": (lambda d: d.__setitem__("formation", {
        "shape": "custom", "offsets": [[0.0, 0.0], [float("nan"), -60.0], [90.0, -60.0],
                                       [-180.0, -120.0], [180.0, -120.0], [-270.0, -180.0],
                                       [270.0, -180.0]]}),
                               "formation.offsets[1][0]", "expected a number, got nan"),
    "inf in a table of rows": (lambda d: d.__setitem__("formation", {
        "shape": "custom", "offsets": [[0.0, 0.0], [-90.0, -60.0], [90.0, float("inf")],
                                       [-180.0, -120.0], [180.0, -120.0], [-270.0, -180.0],
                                       [270.0, -180.0]]}),
                               "formation.offsets[2][1]", "expected a number, got inf"),
    "huge number in a list": (lambda d: d["limits"].__setitem__("speed", [20.0, 1e300]),
                              "limits.speed[1]", "expected a number within"),
    "huge wind": (lambda d: d.__setitem__("wind", {"velocity": [1e300, 0.0]}),
                  "wind.velocity[0]", "expected a number within"),
    "huge scalar": (lambda d: d["zone"].__setitem__("radius", 1e300), "zone.radius",
                    "expected a positive number within"),
    "huge number over its own limit": (lambda d: d["origin"].__setitem__("lat", 1e300),
                                       "origin.lat", "expected a number <= 90"),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_input_is_one_clear_message_and_status_2(tmp_path, run_cli, case):
    edit, key, words = BAD_CASES[case]
    path = _mutated(tmp_path, edit)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    msg = str(err.value)
    assert msg.startswith(str(path)) and f": {key}: " in msg and words in msg, msg
    code, out, stderr = run_cli("assign", path, "--out", tmp_path / "out")
    assert code == 2
    assert "Traceback" not in stderr and stderr.count("\n") == 1 and key in stderr
    assert not (tmp_path / "out" / "assignment.json").exists()


@pytest.mark.parametrize("edit", [lambda d: d["limits"].__setitem__("speed", [20.0, 1e300]),
                                  lambda d: d.__setitem__("wind", {"velocity": [1e300, 0.0]})])
def test_huge_numbers_are_refused_by_plan_without_a_traceback(tmp_path, run_cli, edit):
    path = _mutated(tmp_path, edit)
    code, _, stderr = run_cli("plan", path, "--out", tmp_path / "out", "--quiet")
    assert code == 2 and "Traceback" not in stderr and stderr.count("\n") == 1, stderr
    assert str(path) in stderr and "expected a number within" in stderr
    assert not (tmp_path / "out").exists()


def test_unreadable_files(tmp_path, run_cli):
    missing = tmp_path / "nope.toml"
    code, _, err = run_cli("assign", missing, "--out", tmp_path)
    assert code == 2 and str(missing) in err and "cannot read" in err
    broken = tmp_path / "broken.toml"
    broken.write_text('name = "x"\nintervals = = 3\n')
    code, _, err = run_cli("assign", broken, "--out", tmp_path)
    assert code == 2 and "not valid TOML" in err and "line 2" in err
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00name")
    code, _, err = run_cli("assign", binary, "--out", tmp_path)
    assert code == 2 and "UTF-8" in err
    code, _, err = run_cli("assign", tmp_path, "--out", tmp_path)
    assert code == 2 and "cannot read" in err


def test_the_headroom_ramp_is_read_written_and_checked(configs, tmp_path):
    text = (configs / "paper-v-arduplane.toml").read_text()
    assert "speed_headroom_ramp" not in text
    s = load_scenario(configs / "paper-v-arduplane.toml")
    assert s.limits.speed_headroom_ramp == 0.0 and "speed_headroom_ramp" not in s.to_dict()["limits"]
    path = tmp_path / "ramp.toml"
    path.write_text(text.replace("speed_headroom = 5.0", "speed_headroom = 5.0\nspeed_headroom_ramp = 0.25"))
    r = load_scenario(path)
    assert r.limits.speed_headroom_ramp == 0.25
    assert scenario_from_dict(r.to_dict(), "<round trip>") == r
    path.write_text(text.replace("speed_headroom = 5.0", "speed_headroom = 5.0\nspeed_headroom_ramp = -1"))
    with pytest.raises(ScenarioError, match="speed_headroom_ramp"):
        load_scenario(path)
