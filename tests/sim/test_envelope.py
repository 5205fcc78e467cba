"""`rendezvous envelope`: the J3Cub's limits flown on JSBSim against its measured facts
(docs/j3cub.md), the TOML snippet loading into a scenario, bad input.

Like with like: the reference figures were flown in the SITL, i.e. in the paper configs' local
frame at h = 500 m over the origin at 488 m, which is 988 m above sea level (the air is ~5 % thinner
than at 500 m: at 500 m the full-throttle rates come out 5-8 % higher). The reference's energy-rate
ranges are over 21-30 m/s; the module's run flies 21, 24, 30 and 35 m/s (24 m/s is the reference's
idle glide; 35 makes the suggested speed band hold the paper configs' final speed with their
headroom) with lateral accelerations 0 and 5 m/s^2, at full throttle and idle, sustained (after
the transient). The ranges are compared over 21-30 m/s, every figure within 10 % unless said
otherwise.
"""

from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pytest
from rendezvous.planner.scenario import load_scenario
from rendezvous.sim.envelope import TrimBand, _edge_search, default_speeds

from rendezvous.workflows.envelope import merge_limits

G = 9.80665
SITL_ALTITUDE = 988.0  # m above sea level: h = 500 m over the paper configs' origin (488 m)


def within(measured: float, reference: float, rel: float = 0.10) -> bool:
    return abs(measured - reference) <= rel * abs(reference)


@pytest.fixture(scope="module")
def j3cub(tmp_path_factory):
    """`rendezvous envelope J3Cub` at the SITL's altitude on a reduced grid, through the CLI."""
    from rendezvous.cli.main import main

    out = tmp_path_factory.mktemp("envelope") / "j3cub.toml"
    code = main(["envelope", "J3Cub", "--altitude", str(SITL_ALTITUDE), "--speeds", "21", "24", "30", "35",
                 "--lateral", "0", "5", "--out", str(out), "--quiet"])
    assert code == 0
    record = json.loads(out.with_suffix(".json").read_text())
    return out, record


def cell(record: dict, speed: float, lateral: float, bound: str) -> dict:
    (c,) = [c for c in record["cells"] if c["speed_mps"] == speed and c["lateral_mps2"] == lateral
            and c["bound"] == bound]
    return c


def sustained(record: dict, lateral: float, bound: str) -> list[float]:
    return [cell(record, v, lateral, bound)["energy_rate_mps2"] for v in (21.0, 24.0, 30.0)]


def test_writes_the_snippet_the_record_and_the_picture(j3cub):
    out, record = j3cub
    assert out.with_suffix(".png").stat().st_size > 10_000
    assert record["format"] == "rendezvous.envelope/1"
    assert record["conditions"]["altitude_m"] == SITL_ALTITUDE
    assert record["energy_rate"]["speed_mps"] == [21.0, 24.0, 30.0, 35.0]
    assert record["energy_rate"]["lateral_mps2"] == [0.0, 5.0]
    assert record["dropped_speeds"] == []
    # every cell's bound was flown and held (speed within 1 m/s, bank within 3 deg)
    for c in record["cells"]:
        assert c["run"]["ok"], c
        assert c["run"]["max_speed_error_mps"] <= 1.0
        assert abs(c["run"]["mean_altitude_m"] - SITL_ALTITUDE) <= 10.0  # window centred on it


def test_the_snippet_pastes_into_a_scenario_and_loads(j3cub, configs, tmp_path):
    out, record = j3cub
    snippet = out.read_text()
    keys = tomllib.loads("[limits]\n" + snippet)["limits"]
    assert set(keys) == {"speed", "flight_path_angle", "accel_min", "accel_max", "energy_rate"}
    merged = tmp_path / "paper-v-j3cub-envelope.toml"
    merged.write_text(merge_limits((configs / "paper-v-j3cub.toml").read_text(), snippet))
    scenario = load_scenario(merged)
    lim = scenario.limits
    e = lim.energy_rate
    assert e.speed == (21.0, 24.0, 30.0, 35.0) and e.lateral == (0.0, 5.0)
    np.testing.assert_array_equal(e.minimum, record["energy_rate"]["min_rounded"])
    np.testing.assert_array_equal(e.maximum, record["energy_rate"]["max_rounded"])
    # rounded towards the inside of the envelope, by at most 0.01
    assert np.all(e.maximum <= np.array(record["energy_rate"]["max"]) + 1e-12)
    assert np.all(e.minimum >= np.array(record["energy_rate"]["min"]) - 1e-12)
    assert np.all(np.array(record["energy_rate"]["max"]) - e.maximum < 0.01 + 1e-12)
    s = record["suggestion"]
    assert lim.speed == (21.0, 35.0) == tuple(s["speed"])
    assert lim.flight_path_angle == pytest.approx(tuple(math.radians(a) for a in s["flight_path_angle_deg"]))
    assert lim.accel_max[1] == 5.0 and lim.accel_min[1] == -5.0
    assert lim.accel_min[0] < 0.0 < lim.accel_max[0]
    # the rest of the scenario is untouched
    original = load_scenario(configs / "paper-v-j3cub.toml")
    assert lim.altitude == original.limits.altitude
    assert lim.speed_headroom == original.limits.speed_headroom
    assert scenario.uavs == original.uavs and scenario.obstacles == original.obstacles


def test_level_trim_band_covers_20_to_40_ms(j3cub):
    band = j3cub[1]["trim_band"]
    # reference: trims level over 17.5..46.5 m/s at 200-800 m
    assert band["low_mps"] <= 20.0 and band["high_mps"] >= 40.0
    assert within(band["low_mps"], 17.5) and within(band["high_mps"], 46.5)


def test_wings_level_energy_rates_match_the_reference(j3cub):
    record = j3cub[1]
    # reference: idle -0.60 to -0.74 at 21-30 m/s; full throttle +0.80 to +0.97 (same speeds)
    idle = sustained(record, 0.0, "min")
    full = sustained(record, 0.0, "max")
    assert within(max(idle), -0.60) and within(min(idle), -0.74), idle
    assert within(min(full), 0.80) and within(max(full), 0.97), full
    for c in (cell(record, v, 0.0, b) for v in (21.0, 24.0, 30.0) for b in ("min", "max")):
        assert c["run"]["throttle"] == (1.0 if c["bound"] == "max" else 0.0)
        assert c["note"] == ""


def test_turn_energy_rates_match_the_reference_where_it_reports_sustained_rates(j3cub):
    record = j3cub[1]
    # reference, in a 5 m/s^2 turn: idle -0.80 to -0.88. Compared with our idle runs (the first
    # attempt of each cell: at 21 m/s idle cannot hold the speed in this turn, the elevator is at
    # its stop and the aircraft speeds up by ~0.8 m/s, so the table's bound there comes from the
    # lowest throttle that holds 21 m/s; the reference flew idle)
    idle_runs = [cell(record, v, 5.0, "min")["attempts"][0] for v in (21.0, 24.0, 30.0)]
    assert all(r["throttle"] == 0.0 for r in idle_runs)
    idle = [r["energy_rate_mps2"] for r in idle_runs]
    assert within(max(idle), -0.80) and within(min(idle), -0.88), idle
    slow = cell(record, 21.0, 5.0, "min")
    assert slow["attempts"][0]["elevator_saturated_share"] > 0.5
    assert 0.0 < slow["run"]["throttle"] < 1.0 and slow["energy_rate_mps2"] > max(idle)
    # full throttle: the reference's upper figure +0.83 is reproduced at 30 m/s ...
    full = sustained(record, 5.0, "max")
    assert within(max(full), 0.83), full
    # ... its +0.38 at 21 m/s is not a sustained rate: flown, the J3Cub holds about 0.66 there,
    # and JSBSim's own steady state (the steepest climb it trims at full throttle in that turn)
    # agrees; the rate is near 0.38 only while the engine spools up in the first seconds
    c21 = cell(record, 21.0, 5.0, "max")
    assert within(c21["energy_rate_mps2"], c21["trim_rate_mps2"], 0.05)
    assert c21["run"]["onset_mps2"] < 0.6 * c21["energy_rate_mps2"]
    assert c21["run"]["rise_time_s"] > 2.0


def test_the_turns_are_coordinated_at_the_asked_lateral_acceleration(j3cub):
    record = j3cub[1]
    assert record["suggestion"]["safe_bank_deg"] == pytest.approx(27.0, abs=0.1)
    for v in (21.0, 24.0, 30.0, 35.0):
        for b in ("min", "max"):
            run = cell(record, v, 5.0, b)["run"]
            assert run["lateral_measured_mps2"] == pytest.approx(5.0, abs=0.25)
            assert run["max_sideslip_deg"] < 3.0


def test_flown_rates_agree_with_the_trimmed_steady_state(j3cub):
    # an independent method: per cell, the steepest climb (full throttle) or descent (idle) that
    # JSBSim trims at that speed and bank, as g sin(gamma). Wings level they agree within 5 %
    # (within 1 % at full throttle). JSBSim's turn trim is not coordinated (0.4-0.5 deg of
    # sideslip at the full-throttle edge) and holds a little less than the flown coordinated
    # turn: 2-6 % at full throttle
    for c in j3cub[1]["cells"]:
        e, trim = c["energy_rate_mps2"], c["trim_rate_mps2"]
        if c["lateral_mps2"] == 0.0:
            assert within(e, trim, 0.01 if c["bound"] == "max" else 0.05), c
        else:
            assert within(e, trim, 0.10), c
            if c["bound"] == "max":
                assert e >= trim - 0.005, c


def test_climb_sink_and_glide_match_the_reference(j3cub):
    record = j3cub[1]
    cs = record["climb_sink"]
    assert cs["speed_mps"] == 30.0  # the grid speed nearest the middle of the grid
    at30_up = cell(record, 30.0, 0.0, "max")["energy_rate_mps2"]
    at30_down = cell(record, 30.0, 0.0, "min")["energy_rate_mps2"]
    # reference near 30 m/s: climb 5.5 deg / 2.9 m/s (trim limit); idle descent 2.2 m/s
    climb = math.asin(at30_up / G)
    assert within(math.degrees(climb), 5.5) and within(30.0 * math.sin(climb), 2.9)
    assert within(-30.0 * math.sin(math.asin(at30_down / G)), 2.2)
    # reference: an idle glide at 24 m/s sinks ~1.5 m/s, gamma ~ -3.5 deg
    glide = math.asin(cell(record, 24.0, 0.0, "min")["energy_rate_mps2"] / G)
    assert within(math.degrees(glide), -3.5) and within(-24.0 * math.sin(glide), 1.5)
    # the planning-speed figures are the same runs
    assert cs["climb_rate_mps"] > 0.0 and cs["sink_rate_mps"] > 0.0
    assert cs["climb_gamma_deg"] == pytest.approx(math.degrees(math.asin(
        cell(record, cs["speed_mps"], 0.0, "max")["energy_rate_mps2"] / G)))


def test_bank_limit_is_the_elevator_near_60_deg_at_30_ms(j3cub):
    (b30,) = [b for b in j3cub[1]["bank_limits"] if b["speed_mps"] == 30.0]
    # reference: 60 deg holds (17 m/s^2, elevator nearly saturated), 62 deg fails
    assert 60.0 <= b30["bank_deg"] < 62.0
    assert b30["limited_by"] == "elevator"
    assert within(b30["lateral_mps2"], 17.0)
    # slower, the elevator runs out at a shallower bank, still beyond the 27 deg of 5 m/s^2
    (b21,) = [b for b in j3cub[1]["bank_limits"] if b["speed_mps"] == 21.0]
    assert 27.0 < b21["bank_deg"] < b30["bank_deg"]


# -- pieces ---------------------------------------------------------------------------------------

def test_merge_replaces_the_limits_it_sets_and_keeps_the_rest():
    scenario = "\n".join([
        'name = "x"', "", "[limits]", "altitude = [200.0, 800.0]", "speed = [20.0, 40.0]  # old",
        "accel_min = [", "  -0.5, -5.0, -2.0,", "]", "accel_max = [0.5, 5.0, 2.0]",
        "speed_headroom = 3.0", "", "[limits.energy_rate]", "speed = [1.0]", "min = [[-1.0]]",
        "max = [[1.0]]", "", "[[obstacles]]", "center = [0.0, 0.0]", "radius = 1.0", ""])
    snippet = "\n".join([
        "speed = [21.0, 30.0]", "flight_path_angle = [-4.0, 5.0]", "accel_min = [-0.5, -5.0, -1.2]",
        "accel_max = [0.4, 5.0, 1.2]", "", "[limits.energy_rate]", "speed = [21.0, 30.0]",
        "lateral = [0.0]", "min = [[-0.6, -0.7]]", "max = [[0.8, 0.9]]", ""])
    data = tomllib.loads(merge_limits(scenario, snippet))
    assert data["name"] == "x"
    assert data["limits"]["altitude"] == [200.0, 800.0] and data["limits"]["speed_headroom"] == 3.0
    assert data["limits"]["speed"] == [21.0, 30.0]
    assert data["limits"]["accel_min"] == [-0.5, -5.0, -1.2]
    assert data["limits"]["energy_rate"] == {"speed": [21.0, 30.0], "lateral": [0.0],
                                             "min": [[-0.6, -0.7]], "max": [[0.8, 0.9]]}
    assert data["obstacles"] == [{"center": [0.0, 0.0], "radius": 1.0}]


def test_merge_needs_a_limits_table():
    from rendezvous.infra.errors import ScenarioError

    with pytest.raises(ScenarioError, match="limits"):
        merge_limits('name = "x"\n', "speed = [1.0, 2.0]\n", source="s.toml")


def test_default_grid_is_round_speeds_inside_the_band():
    band = TrimBand(low=17.4, high=46.5, points=(), failed=())
    assert default_speeds(band) == (20.0, 25.0, 30.0, 35.0, 40.0)
    wide = TrimBand(low=24.7, high=68.7, points=(), failed=())
    assert default_speeds(wide) == (30.0, 35.0, 40.0, 45.0, 50.0, 55.0, 60.0)
    narrow = TrimBand(low=39.0, high=51.0, points=(), failed=())
    assert default_speeds(narrow) == (43.0, 44.0, 45.0)


@pytest.mark.parametrize("edge", [0.05, 0.31, 0.7, 2.0])
@pytest.mark.parametrize("guess", [0.0, 0.3, 1.2])
def test_edge_search_brackets_and_bisects(edge, guess):
    calls = []

    def ok(x: float) -> bool:
        calls.append(x)
        return x <= edge

    found = _edge_search(ok, guess, 0.1, 1.0, 0.01)
    if edge >= 1.0:
        assert found == 1.0
    else:
        assert edge - 0.01 <= found <= edge
    assert len(calls) < 30


# -- bad input --------------------------------------------------------------------------------------

def test_unknown_airframe_is_one_line_and_exit_status_2(run_cli, tmp_path):
    out = tmp_path / "env.toml"
    code, stdout, stderr = run_cli("envelope", "NoSuchPlane", "--out", out)
    assert code == 2
    assert stderr.strip().count("\n") == 0
    assert "AIRFRAME" in stderr and "NoSuchPlane" in stderr and "configs/aircraft" in stderr
    assert "Traceback" not in stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args, field", [
    (("--lateral", "0"), "--lateral"),
    (("--out", "x.json"), "--out"),
    (("--altitude", "30000"), "--altitude"),
])
def test_bad_options_are_one_line_and_exit_status_2(run_cli, tmp_path, args, field):
    code, stdout, stderr = run_cli("envelope", "J3Cub", *args)
    assert code == 2
    assert field in stderr and "Traceback" not in stderr
    assert stderr.strip().count("\n") == 0


def test_speeds_outside_the_trim_band_are_refused(run_cli, tmp_path):
    out = tmp_path / "env.toml"
    code, stdout, stderr = run_cli("envelope", "J3Cub", "--speeds", "5", "80", "--out", out, "--quiet")
    assert code == 2
    assert "--speeds" in stderr and "trim band" in stderr
    assert list(tmp_path.iterdir()) == []


# -- long runs --------------------------------------------------------------------------------------

@pytest.mark.slow
def test_default_j3cub_envelope_to_stdout(run_cli):
    """The whole default grid at the default 500 m, printed: every cell flown, the table loads."""
    code, stdout, stderr = run_cli("envelope", "J3Cub")
    assert code == 0
    assert "flight 20/20" in stderr  # progress
    keys = tomllib.loads("[limits]\n" + stdout)["limits"]
    e = keys["energy_rate"]
    assert e["speed"] == [20.0, 25.0, 30.0, 35.0, 40.0] and e["lateral"] == [0.0, 5.0]
    assert keys["speed"] == [20.0, 40.0]
    mins, maxs = np.array(e["min"]), np.array(e["max"])
    assert np.all(mins < 0.0) and np.all(maxs > 0.0)
    # full throttle gives less at both ends of the band (low: induced drag, high: parasite drag)
    assert maxs[0, 2] > maxs[0, 0] and maxs[0, 2] > maxs[0, 4]
    # turning costs energy: the turn's bounds lie inside the level ones, except where the idle
    # bound is throttle-limited by the elevator (20 m/s in the turn)
    assert np.all(maxs[1] <= maxs[0] + 0.005)
    assert np.all(mins[1, 1:] <= mins[0, 1:] + 0.005)


@pytest.mark.slow
def test_another_airframe_gets_a_consistent_envelope(tmp_path):
    """c172p: a different band (it needs ~25 m/s), same method, every cell flown and held."""
    from rendezvous.sim.envelope import measure_envelope

    env = measure_envelope("c172p", speeds=(30.0, 45.0, 60.0), trim_check=False)
    assert 22.0 < env.band.low < 28.0 and env.band.high > 60.0
    assert env.speeds == (30.0, 45.0, 60.0) and not env.dropped
    assert all(c.run is not None and c.run.ok for c in env.cells)
    assert np.all(env.e_max > 0.3) and np.all(env.e_min < -0.3)
    assert env.climb.climb_rate > 2.0 and env.climb.sink_rate > 1.0


def test_out_under_a_file_is_refused_before_measuring(run_cli, tmp_path):
    a_file = tmp_path / "a-file"
    a_file.write_text("keep")
    code, _, stderr = run_cli("envelope", "J3Cub", "--out", a_file / "env.toml", "--quiet")
    assert code == 2 and stderr.count("\n") == 1 and "Traceback" not in stderr, stderr
    assert str(a_file) in stderr and "is a file, not a folder" in stderr
    assert a_file.read_text() == "keep"
