"""Feasibility analysis: every impossible scenario is refused with the key and the numbers (exit 2,
no output written), the six configs and the generated suite cases are not, and the arrival bound
is a bound (a rendezvous time just above it is accepted, just below it refused)."""

from __future__ import annotations

import importlib.util
import math
import tomllib

import numpy as np
import pytest
from rendezvous.planner.feasibility import (
    InfeasibleScenario,
    analyse,
    lower_bounds,
    memory_estimate,
    require_feasible,
    turn_bounds,
)
from rendezvous.planner.hierarchy import plan
from rendezvous.planner.scenario import load_scenario, scenario_from_dict

from rendezvous.infra.errors import InputError
from rendezvous.testing.generate import suite_case

CONFIG_NAMES = ("paper-v", "paper-line", "paper-column", "paper-v-j3cub", "paper-line-j3cub",
                "paper-column-j3cub")


def paper_v(configs, **changes):  # noqa: ANN001
    data = tomllib.loads((configs / "paper-v.toml").read_text())
    for key, value in changes.items():
        data[key] = value
    return data


def refused(data: dict) -> InfeasibleScenario:
    s = scenario_from_dict(data, "case.toml")
    with pytest.raises(InfeasibleScenario) as err:
        require_feasible(s)
    assert isinstance(err.value, InputError)  # the CLI's one line and exit 2
    assert str(err.value).startswith("case.toml: ")
    return err.value


@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_the_six_configs_are_feasible(configs, name):
    r = analyse(load_scenario(configs / f"{name}.toml"))
    assert r.feasible, r.reasons
    assert r.seconds < 1.0
    assert np.all(r.lower_bound_s < 80.0) and np.all(r.lower_bound_s > 20.0)


def test_generated_suite_cases_are_feasible():
    for i in range(30):
        c = suite_case(i, 0)
        r = analyse(c.scenario)
        assert r.feasible, (i, r.reasons)


def test_rendezvous_time_too_short_names_the_uav_and_the_numbers(configs):
    s = load_scenario(configs / "paper-v.toml")
    lb = lower_bounds(s)
    worst = int(np.argmax(lb))
    err = refused(paper_v(configs, rendezvous_time=math.floor(lb[worst]) - 1.0))
    assert err.key == "rendezvous_time"
    assert f"UAV {s.uavs[worst].id} needs at least {lb[worst]:.1f} s to reach the zone at 40 m/s" \
        in err.message
    # just above the bound: accepted
    ok = scenario_from_dict(paper_v(configs, rendezvous_time=math.ceil(lb[worst]) + 1.0))
    assert analyse(ok).feasible


def test_lower_bound_is_the_distance_to_the_zone_at_the_top_speed(configs):
    data = paper_v(configs)
    data["uavs"] = [{"id": 1, "position": [0.0, 2500.0, 500.0], "speed": 40.0, "course": 0.0}]
    data["formation"] = {"shape": "custom", "offsets": [[0.0, 0.0]]}
    data["obstacles"] = []
    s = scenario_from_dict(data)
    # 4000 m to the zone centre, radius 400: 3600 m at 40 m/s
    assert lower_bounds(s)[0] == pytest.approx(90.0)


def test_zone_inside_an_obstacle(configs):
    data = paper_v(configs)
    data["obstacles"] = [{"center": [4000.0, 2500.0], "radius": 700.0}]
    err = refused(data)
    assert err.key == "zone" and "obstacles" in err.message
    # an obstacle covering half of the zone leaves room for the formation
    data["obstacles"] = [{"center": [4000.0, 2900.0], "radius": 380.0}]
    assert analyse(scenario_from_dict(data)).feasible


def test_coincident_and_too_close_starts(configs):
    data = paper_v(configs)
    data["uavs"][1]["position"] = list(data["uavs"][0]["position"])
    err = refused(data)
    assert err.key == "uavs[1].position"
    assert "UAVs 1 and 2 start at the same point; separation is 100 m" in err.message
    data["uavs"][1]["position"] = [2500.0, 1260.0, 600.0]
    assert "start 60.0 m apart" in refused(data).message


def test_wind_at_the_minimum_airspeed(configs):
    data = paper_v(configs, wind={"velocity": [16.0, 12.0]})
    err = refused(data)
    assert err.key == "wind.velocity" and "20.0 m/s" in err.message and "20 m/s" in err.message
    data["wind"] = {"velocity": [4.0, 3.0]}
    assert analyse(scenario_from_dict(data)).feasible


def test_a_final_course_out_of_turning_reach(configs):
    """Lateral acceleration limits too small to turn some UAV to the final course in time, either
    way round: refused naming a limit and the numbers (not a traceback from the assignment); a
    turn that the other side's limit makes in time is not refused; the bound is a bound."""
    data = paper_v(configs)
    data["limits"] = dict(data["limits"], accel_min=[-5.0, -1e-12, -10.0], accel_max=[10.0, 1e-12, 5.0])
    err = refused(data)
    assert err.key in ("limits.accel_min", "limits.accel_max")
    assert "to turn from its course" in err.message and "-1e-12..1e-12 m/s^2" in err.message
    # left turns ruled out, right turns at 5 m/s^2: every course is reached in time turning right
    data["limits"] = dict(data["limits"], accel_min=[-5.0, -1e-12, -10.0], accel_max=[10.0, 5.0, 5.0])
    s = scenario_from_dict(data)
    assert float(np.max(turn_bounds(s))) < 30.0
    assert not any("to turn" in f.message for f in analyse(s).findings)
    # limits that make the slowest turn take about a minute: refused below that, accepted above it
    turns = np.abs(np.angle(np.exp(1j * (s.final.course - np.array([u.course for u in s.uavs])))))
    u2 = float(np.max(turns)) * (s.limits.speed[0] - 1.0) / 60.0
    data["limits"] = dict(data["limits"], accel_min=[-5.0, -u2, -10.0], accel_max=[10.0, u2, 5.0])
    tb = float(np.max(turn_bounds(scenario_from_dict(data))))
    assert 40.0 < tb < 65.0
    data["rendezvous_time"] = math.floor(tb) - 1.0
    assert refused(data).key in ("limits.accel_min", "limits.accel_max")
    data["rendezvous_time"] = math.ceil(tb) + 1.0
    assert not any("to turn" in f.message for f in analyse(scenario_from_dict(data)).findings)


@pytest.mark.skipif(importlib.util.find_spec("casadi") is None, reason="casadi is not installed")
def test_the_turn_bound_passes_a_turn_the_nlp_baseline_flies():
    """The NLP baseline (CasADi + IPOPT, an independent transcription) turns one UAV round from
    south to north in 40 s, to the right, with the left-turn limit at 0.2 m/s^2: the turn bound
    (either way round, each side at its own limit) lets it through."""
    from rendezvous.planner.assignment import assign
    from rendezvous.planner.guess import initial_guess
    from rendezvous.planner.nlp_baseline import solve_nlp

    data = {
        "name": "turn", "rendezvous_time": 40.0, "intervals": 20, "separation": 100.0,
        "origin": {"lat": 47.397742, "lon": 8.545594, "alt": 488.0},
        "zone": {"center": [-200.0, -700.0], "radius": 100.0},
        "formation": {"shape": "custom", "offsets": [[0.0, 0.0]]},
        "final": {"altitude": 500.0, "speed": 30.0, "course": 0.0, "flight_path_angle": 0.0},
        "limits": {"altitude": [200.0, 800.0], "speed": [20.0, 40.0], "flight_path_angle": [-30, 30],
                   "accel_min": [-5.0, -0.2, -10.0], "accel_max": [10.0, 5.0, 5.0],
                   "separation_margin": 0.0},
        "uavs": [{"id": 1, "position": [0.0, 0.0, 500.0], "speed": 30.0, "course": 180.0,
                  "flight_path_angle": 0.0}],
    }
    s = scenario_from_dict(data, "turn.toml")
    a = assign(s)
    r = solve_nlp(s, a, initial_guess(s, a, "dubins"))
    assert r.success and r.max_violation < 1e-3, r.status
    assert np.max(r.trajectories[0].controls[:, 1]) > 1.0  # it turned right, at the right limit
    assert float(turn_bounds(s)[0]) < s.rendezvous_time
    assert not any("to turn" in f.message for f in analyse(s).findings)


def test_zero_separation(configs):
    err = refused(paper_v(configs, separation=0.0))
    assert err.key == "separation" and "0 m" in err.message


def test_problem_too_large_for_memory(configs):
    err = refused(paper_v(configs, rendezvous_time=1e7))
    assert err.key == "rendezvous_time" and "GiB" in err.message
    # the estimate grows with the intervals; a small memory limit refuses them by name
    big = scenario_from_dict(paper_v(configs, intervals=2000))
    assert memory_estimate(big) > 20 * memory_estimate(scenario_from_dict(paper_v(configs)))
    with pytest.raises(InfeasibleScenario) as e:
        require_feasible(big, memory_limit=2 ** 28)
    assert e.value.key == "intervals"


def test_plan_refuses_before_solving(configs):
    s = scenario_from_dict(paper_v(configs, rendezvous_time=30.0), "short.toml")
    with pytest.raises(InfeasibleScenario):
        plan(s)


def test_plan_verb_exits_2_with_one_line_and_writes_nothing(configs, run_cli, tmp_path):
    text = (configs / "paper-v.toml").read_text().replace("rendezvous_time = 80.0",
                                                           "rendezvous_time = 30.0")
    path = tmp_path / "short.toml"
    path.write_text(text)
    out = tmp_path / "out"
    code, stdout, err = run_cli("plan", path, "--out", out, "--quiet")
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "rendezvous_time: UAV 2 needs at least" in lines[0]
    assert "rendezvous_time is 30 s" in lines[0] and "Traceback" not in err
    assert not out.exists()


def test_fly_refuses_before_starting_anything(configs, run_cli, tmp_path):
    text = (configs / "paper-v-j3cub.toml").read_text().replace("rendezvous_time = 80.0",
                                                                 "rendezvous_time = 30.0")
    path = tmp_path / "short.toml"
    path.write_text(text)
    code, _, err = run_cli("fly", path, "--out", tmp_path / "out")
    assert code == 2 and "rendezvous_time: UAV" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()
