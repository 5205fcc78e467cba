"""The planner end to end: a case with a known answer, the paper's and the J3Cub cases converge
with every constraint holding between the nodes (re-integrated independently), the hierarchical
fallback, the course held modulo 2 pi, and the `plan` verb's outputs."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from rendezvous.planner import dynamics
from rendezvous.planner.hierarchy import PlanOptions, plan
from rendezvous.planner.lowlevel import LowLevelOptions
from rendezvous.planner.plan_io import load_plan
from rendezvous.planner.scenario import load_scenario, scenario_from_dict
from rendezvous.planner.scp import ScpOptions
from rendezvous.planner.transcription import TranscriptionOptions
from scipy.integrate import solve_ivp


def straight_scenario(**changes):  # noqa: ANN001
    base = {
        "name": "straight", "rendezvous_time": 80.0, "intervals": 40, "separation": 100.0,
        "origin": {"lat": 47.0, "lon": 8.0, "alt": 400.0},
        "zone": {"center": [2400.0, 0.0], "radius": 50.0},
        "formation": {"shape": "custom", "offsets": [[0.0, 0.0]]},
        "final": {"altitude": 500.0, "speed": 30.0, "course": 0.0},
        "limits": {"altitude": [200.0, 800.0], "speed": [20.0, 40.0],
                   "flight_path_angle": [-30.0, 30.0], "accel_min": [-5.0, -5.0, -10.0],
                   "accel_max": [10.0, 5.0, 5.0], "separation_margin": 0.0},
        "uavs": [{"id": 1, "position": [0.0, 0.0, 500.0], "speed": 30.0, "course": 0.0}],
    }
    base.update(changes)
    return scenario_from_dict(base)


@pytest.mark.parametrize("discretization", ["foh", "trapezoid"])
@pytest.mark.parametrize("objective", ["l2", "energy"])
def test_straight_flight_needs_no_control(discretization, objective):
    # flying north at 30 m/s for 80 s ends exactly at the zone centre: the optimum is u = 0
    s = straight_scenario()
    p = plan(s, PlanOptions(low=LowLevelOptions(transcription=TranscriptionOptions(
        objective=objective, discretization=discretization))))
    assert p.status == "converged"
    assert p.objective == pytest.approx(0.0, abs=1e-3)
    tr = p.trajectories[0]
    assert np.abs(tr.controls).max() < 1e-3
    np.testing.assert_allclose(tr.x, 30.0 * tr.t, atol=0.05)
    np.testing.assert_allclose(tr.V, 30.0, atol=1e-3)


def test_one_uav_to_a_nearer_point_must_spend_control():
    # the zone centre is 400 m short of where straight flight ends: it must slow down or detour,
    # and the cheapest way costs at least the speed change that absorbs the 400 m
    s = straight_scenario(zone={"center": [2000.0, 0.0], "radius": 1.0})
    p = plan(s)
    assert p.status == "converged"
    tr = p.trajectories[0]
    assert tr.x[-1] == pytest.approx(2000.0, abs=1.0) and tr.y[-1] == pytest.approx(0.0, abs=1.0)
    assert p.objective > 5.0


def _reintegrate(s, tr):  # noqa: ANN001
    """An independent path: scipy's adaptive integrator on the planned controls (linear in time)."""
    t = tr.t
    wind = np.array(s.wind) if any(s.wind) else None

    def rhs(time, x):  # noqa: ANN001
        u = np.array([np.interp(time, t, tr.controls[:, c]) for c in range(3)])
        return dynamics.f(x, u, wind)

    return solve_ivp(rhs, (0.0, t[-1]), tr.states[0], t_eval=np.linspace(0, t[-1], 1601),
                     max_step=0.1, rtol=1e-9, atol=1e-7)


@pytest.mark.parametrize("name", ["paper-v", "paper-line", "paper-column", "paper-v-j3cub",
                                  "paper-line-j3cub", "paper-column-j3cub"])
def test_paper_and_j3cub_cases_converge_and_hold_between_the_nodes(configs, name):
    s = load_scenario(configs / f"{name}.toml")
    p = plan(s)
    assert p.status == "converged", p.info.diagnosis
    fc = p.info.fine_check
    assert fc.formation_error_m < 3.0 and fc.separation_shortfall_m <= 0.05
    assert fc.min_clearance_m >= -0.05
    # rebuild by an independent path and check every constraint on its own fine grid
    flown = [_reintegrate(s, tr) for tr in p.trajectories]
    pos = np.array([f.y[:3].T for f in flown])  # (N, M, 3)
    ii, jj = np.triu_indices(s.n, 1)
    sep = np.linalg.norm(pos[ii] - pos[jj], axis=-1).min()
    assert sep >= s.separation - 0.05
    for o in s.obstacles:
        d = np.linalg.norm(pos[..., :2] - np.array(o.center), axis=-1).min()
        assert d >= o.radius - 0.05
    offs = s.formation.offsets[[tr.point - 1 for tr in p.trajectories]]
    end = pos[:, -1]
    ref = np.mean(end[:, :2] - offs[:, :2], axis=0)
    assert np.linalg.norm(end[:, :2] - offs[:, :2] - ref, axis=-1).max() < 3.0
    assert np.linalg.norm(ref - np.array(s.zone.center)) <= s.zone.radius + 1.0
    lim = s.limits
    for tr in p.trajectories:
        assert np.all(tr.V >= lim.planning_speed[0] - 1e-3) and np.all(tr.V <= lim.planning_speed[1] + 1e-3)
        assert np.all(tr.controls >= np.array(lim.accel_min) - 1e-3)
        assert np.all(tr.controls <= np.array(lim.accel_max) + 1e-3)
        assert np.all(tr.gamma >= lim.flight_path_angle[0] - 1e-4)


def test_an_airspeed_dip_between_the_nodes_brings_in_the_midpoint_speed_bounds():
    from rendezvous.planner.fine_check import BOUND_TOLERANCE

    from rendezvous.testing.generate import suite_case

    # a slow two-UAV column that rides its minimum speed: the quadratic airspeed between the
    # nodes dips below the band until the bound holds at the midpoints too (with the SCP run to
    # (34): the default one stops earlier on a settled objective, where the dip is within the
    # tolerance; and without the proximal term, whose steps end before the dip)
    s = suite_case(62, 0).scenario
    scp = ScpOptions(settled_tol=None)
    tro = TranscriptionOptions(prox_weight=0.0)
    dipping = plan(s, PlanOptions(low=LowLevelOptions(repair_rounds=0, scp=scp, transcription=tro),
                                  fallback_guess=None))
    assert dipping.status == "fine_check_failed"
    assert dipping.info.fine_check.bound_excess["speed"] > BOUND_TOLERANCE["speed"]
    p = plan(s, PlanOptions(low=LowLevelOptions(scp=scp, transcription=tro)))
    assert p.status == "converged"
    assert p.info.fine_check.bound_excess["speed"] <= BOUND_TOLERANCE["speed"]
    assert any("speed limit exceeded" in m for m in p.info.attempts[0].messages)


def test_course_is_held_modulo_two_pi(configs):
    s = load_scenario(configs / "paper-v.toml")
    p = plan(s)
    # UAV 3 starts at 270 deg and turns right onto north: it ends at 360 deg, not unwinding to 0
    chi3 = p.trajectories[2].chi
    assert chi3[0] == pytest.approx(1.5 * math.pi)
    assert chi3[-1] == pytest.approx(2 * math.pi, abs=1e-6)
    assert np.sum(np.abs(np.diff(chi3))) < 1.5 * math.pi  # it never turns through 270 deg


def test_hierarchy_tries_the_next_assignments_and_says_what_failed(configs):
    s = load_scenario(configs / "paper-v.toml")
    opts = PlanOptions(low=LowLevelOptions(scp=ScpOptions(max_iterations=3)), max_assignments=3)
    p = plan(s, opts)
    assert p.status != "converged"
    attempts = p.info.attempts
    # the best assignment again from the Dubins guess, then the next assignments
    assert [a.rank for a in attempts] == [1, 1, 2, 3]
    assert [a.guess for a in attempts] == ["timed", "dubins", "timed", "timed"]
    assert attempts[0].assignment == attempts[1].assignment
    attempts = attempts[1:]
    assert len({tuple(d["point"] for d in a.assignment) for a in attempts}) == 3
    totals = [a.dubins_total_m for a in attempts]
    assert totals == sorted(totals)
    assert p.info.diagnosis and all(isinstance(d, str) for d in p.info.diagnosis)
    data = p.info.attempts[1].to_json()
    assert data["guess"] == "dubins" and p.info.attempts[0].to_json()["guess"] == "timed"
    assert type(p.info.attempts[1]).from_json(data) == p.info.attempts[1]
    # without a fallback only the assignments are tried
    again = plan(s, PlanOptions(low=opts.low, max_assignments=2, fallback_guess=None))
    assert [a.rank for a in again.info.attempts] == [1, 2]


def test_plan_verb_writes_plan_json_and_png(configs, tmp_path, run_cli):
    code, out, err = run_cli("plan", configs / "paper-v-j3cub.toml", "--out", tmp_path)
    assert code == 0, err
    data = json.loads((tmp_path / "plan.json").read_text())
    for key in ("format", "scenario", "origin", "rendezvous_time", "intervals", "status",
                "objective", "assignment", "iterations", "timing", "uavs"):
        assert key in data
    assert data["format"] == "rendezvous.plan/1" and data["status"] == "converged"
    assert data["origin"] == {"lat": 47.397742, "lon": 8.545594, "alt": 488.0}
    u = data["uavs"][0]
    assert set(u) >= {"id", "point", "t", "x", "y", "h", "V", "chi", "gamma", "u1", "u2", "u3"}
    assert len(u["x"]) == data["intervals"] + 1
    row = data["iterations"][0]
    assert {"phase", "iteration", "cost", "defect", "violation", "trust", "solve_time",
            "solver_status"} <= set(row)
    assert set(data["timing"]) >= {"assignment_s", "scp_s", "total_s"}
    assert (tmp_path / "plan.png").stat().st_size > 20_000
    assert "objective" in out and "min separation" in out and "obstacle clearance" in out
    assert "ph  it" in err  # the per-iteration table goes to the log
    plan_back = load_plan(tmp_path / "plan.json")
    assert plan_back.converged and len(plan_back.trajectories) == 7


def test_plan_verb_refuses_osqp_with_the_l2_objective(configs, tmp_path, run_cli):
    code, _, err = run_cli("plan", configs / "paper-v.toml", "--out", tmp_path, "--solver", "osqp")
    assert code == 2 and "--solver" in err and "energy" in err
    assert not (tmp_path / "plan.json").exists()


def test_a_failed_plan_exits_1_and_names_what_is_violated(configs, tmp_path, run_cli):
    code, out, _ = run_cli("plan", configs / "paper-v.toml", "--out", tmp_path,
                           "--max-iterations", "2", "--max-assignments", "1", "--quiet")
    assert code == 1
    assert "max_iterations" in out or "trust_region" in out
    data = json.loads((tmp_path / "plan.json").read_text())
    assert data["status"] != "converged" and data["diagnosis"]


def test_an_scp_stopped_on_a_settled_objective_delivers_the_fine_check_of_its_plan(configs):
    from rendezvous.planner.assignment import assign
    from rendezvous.planner.fine_check import fine_check
    from rendezvous.planner.lowlevel import plan_for_assignment

    s = load_scenario(configs / "paper-v.toml")
    a = assign(s)
    # without the proximal term (its steps reach (34) before the objective settles short of it)
    low = plan_for_assignment(s, a, LowLevelOptions(
        transcription=TranscriptionOptions(prox_weight=0.0)))
    assert low.status == "converged" and low.iterations[-1].get("settled") is True
    fresh = fine_check(s, a.points, low.nominal.states, low.nominal.controls, 0.05)
    assert fresh.summary() == low.check.summary()


@pytest.mark.parametrize("verb", ["plan", "assign"])
def test_an_unusable_out_is_refused_before_any_work(configs, tmp_path, run_cli, verb):
    a_file = tmp_path / "a-file"
    a_file.write_text("keep")
    for out, words in ((a_file, "is a file, not a folder"), (a_file / "sub", "is a file")):
        code, stdout, err = run_cli(verb, configs / "paper-v.toml", "--out", out, "--quiet"
                                    if verb == "plan" else "--solver=hungarian")
        assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
        assert str(out) in err and words in err and "objective" not in stdout
    assert a_file.read_text() == "keep"


def test_a_folder_in_place_of_plan_png_keeps_the_earlier_plan(configs, tmp_path, run_cli):
    out = tmp_path / "out"
    out.mkdir()
    (out / "plan.json").write_text("earlier")
    (out / "plan.png").mkdir()
    code, _, err = run_cli("plan", configs / "paper-v.toml", "--out", out, "--quiet")
    assert code == 2 and err.count("\n") == 1 and "plan.png" in err, err
    assert (out / "plan.json").read_text() == "earlier"
