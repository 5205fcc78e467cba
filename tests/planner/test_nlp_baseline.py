"""The NLP baseline (P5 by CasADi + IPOPT): a known answer, the constraints of P5 on a 2-UAV paper
case checked independently of the module, honest statuses and the missing-extra message."""

from __future__ import annotations

import importlib.util
import math
import sys

import numpy as np
import pytest
from rendezvous.planner.assignment import assign
from rendezvous.planner.guess import initial_guess
from rendezvous.planner.plan_io import Trajectory
from rendezvous.planner.scenario import load_scenario, scenario_from_dict

from rendezvous.infra.errors import InputError

needs_casadi = pytest.mark.skipif(importlib.util.find_spec("casadi") is None,
                                  reason="casadi is not installed (pip install rendezvous[bench])")


def _one_uav(course_deg: float = 0.0, zone: tuple[float, float] = (2400.0, 0.0),
             intervals: int = 20) -> dict:
    return {
        "name": "one", "rendezvous_time": 80.0, "intervals": intervals, "separation": 100.0,
        "origin": {"lat": 47.397742, "lon": 8.545594, "alt": 488.0},
        "zone": {"center": list(zone), "radius": 100.0},
        "formation": {"shape": "custom", "offsets": [[0.0, 0.0]]},
        "final": {"altitude": 500.0, "speed": 30.0, "course": 0.0, "flight_path_angle": 0.0},
        "limits": {"altitude": [200.0, 800.0], "speed": [20.0, 40.0], "flight_path_angle": [-30, 30],
                   "accel_min": [-5.0, -5.0, -10.0], "accel_max": [10.0, 5.0, 5.0],
                   "separation_margin": 0.0},
        "uavs": [{"id": 1, "position": [0.0, 0.0, 500.0], "speed": 30.0, "course": course_deg,
                  "flight_path_angle": 0.0}],
    }


def _f(s, u):
    """Eq. (6), written out again here so that the check does not reuse the module's code."""
    x, y, h, v, chi, gam = s
    return np.array([v * math.cos(gam) * math.cos(chi), v * math.cos(gam) * math.sin(chi),
                     v * math.sin(gam), u[0], u[1] / (v * math.cos(gam)), u[2] / v])


@needs_casadi
@pytest.mark.parametrize("objective", ["l2", "energy"])
def test_straight_flight_needs_no_control(objective):
    from rendezvous.planner.nlp_baseline import SMOOTHING, solve_nlp

    # north at 30 m/s for 80 s lands exactly on the zone centre 2400 m ahead: u = 0 is optimal
    s = scenario_from_dict(_one_uav(), "<one uav>")
    a = assign(s)
    guess = initial_guess(s, a, "dubins")
    # spoil the guess so that the answer is found, not handed over
    tr = guess[0]
    st, ctl = tr.states.copy(), tr.controls.copy()
    st[1:, 1] += 150.0 * np.sin(np.pi * tr.t[1:] / 80.0)
    st[1:, 3] += 3.0
    ctl[:, 1] = 2.0
    guess = [Trajectory(tr.id, tr.point, tr.t, st, ctl)]
    r = solve_nlp(s, a, guess, objective=objective)
    assert r.success, r.status
    assert r.objective < 1e-3
    assert np.abs(r.trajectories[0].controls).max() < 2e-3
    out = r.trajectories[0].states
    np.testing.assert_allclose(out[:, 0], 30.0 * tr.t, atol=0.05)
    np.testing.assert_allclose(out[:, 1:3], np.tile([0.0, 500.0], (len(tr.t), 1)), atol=0.05)
    np.testing.assert_allclose(out[:, 3], 30.0, atol=1e-3)
    np.testing.assert_allclose(r.formation_reference, (2400.0, 0.0), atol=0.05)
    if objective == "l2":  # the smoothed norm at u = 0 is sqrt(eps) per node
        assert r.smoothed_objective == pytest.approx(math.sqrt(SMOOTHING) * s.step * (s.intervals + 1),
                                                     rel=1e-3)
    assert r.max_defect < 1e-6 and r.max_violation < 1e-4


def _paper_pair() -> dict:
    """Paper V UAVs 1 and 6 with their points 4 and 6 (as in the 7-UAV optimum), K = 20: both
    pass an obstacle and they would come within 40 m of each other without (22)."""
    d = load_scenario("configs/paper-v.toml").to_dict()
    d["uavs"] = [d["uavs"][0], d["uavs"][5]]
    d["formation"] = {"shape": "custom", "offsets": [[0.0, 0.0], [-90.0, -60.0]]}
    d["intervals"] = 20
    d["name"] = "paper-v-pair"
    return d


@needs_casadi
@pytest.mark.parametrize("case", ["first-2", "pair-1-6"])
def test_two_uav_paper_case_satisfies_p5(case):
    from rendezvous.planner.nlp_baseline import solve_nlp

    if case == "first-2":
        s = load_scenario("configs/paper-v.toml").first(2)
    else:
        s = scenario_from_dict(_paper_pair(), "<paper pair>")
    a = assign(s)
    guess = initial_guess(s, a, "dubins")
    r = solve_nlp(s, a, guess)
    assert r.success and r.status == "Solve_Succeeded" and r.iterations > 0
    k1 = s.intervals + 1
    assert len(r.trajectories) == 2 and r.n_variables == 2 * 9 * k1 + 2
    h, lim = s.step, s.limits
    for tr, g, u0 in zip(r.trajectories, guess, s.uavs, strict=True):
        assert (tr.id, tr.point) == (g.id, g.point)
        np.testing.assert_array_equal(tr.t, g.t)
        S, U = tr.states, tr.controls
        np.testing.assert_allclose(S[0], u0.state, atol=1e-9)  # (18)
        for k in range(1, s.intervals + 1):  # (17)
            d = S[k] - S[k - 1] - 0.5 * h * (_f(S[k], U[k]) + _f(S[k - 1], U[k - 1]))
            assert np.abs(d).max() < 1e-6, (tr.id, k, d)
        assert np.all(U >= np.array(lim.accel_min) - 1e-6) and np.all(U <= np.array(lim.accel_max) + 1e-6)
        assert np.all(S[:, 2] >= lim.altitude[0] - 1e-6) and np.all(S[:, 2] <= lim.altitude[1] + 1e-6)
        assert np.all(S[:, 3] >= lim.speed[0] - 1e-6) and np.all(S[:, 3] <= lim.speed[1] + 1e-6)
        assert np.all(np.abs(S[:, 5]) <= lim.flight_path_angle[1] + 1e-6)
        for o in s.obstacles:  # (21)
            assert np.hypot(S[:, 0] - o.center[0], S[:, 1] - o.center[1]).min() >= o.radius - 1e-3
        # terminal h, V, gamma and the course at the multiple of 2 pi the guess ends at
        assert S[-1, 2] == pytest.approx(s.final.altitude + s.formation.offsets[tr.point - 1, 2])
        assert S[-1, 3] == pytest.approx(s.final.speed)
        assert abs(S[-1, 5] - s.final.flight_path_angle) < 1e-9
        turns = round((g.states[-1, 4] - s.final.course) / (2 * math.pi))
        assert S[-1, 4] == pytest.approx(s.final.course + 2 * math.pi * turns, abs=1e-9)
    a1, a2 = r.trajectories
    gap = np.linalg.norm(a1.states[:, :3] - a2.states[:, :3], axis=1)  # (22)
    assert gap.min() >= s.separation - 1e-3
    clearance = min(np.hypot(tr.states[:, 0] - o.center[0], tr.states[:, 1] - o.center[1]).min()
                    - o.radius for tr in r.trajectories for o in s.obstacles)
    assert clearance < 1e-2  # an obstacle constraint is active: the case tests (21)
    if case == "pair-1-6":  # ... and here the separation is active too
        assert gap[:-1].min() < s.separation + 1e-2
    offs = s.formation.offsets
    # (23): the terminal positions keep the formation, point 1 at the returned reference
    for tr in r.trajectories:
        np.testing.assert_allclose(tr.states[-1, :2], np.array(r.formation_reference)
                                   + offs[tr.point - 1, :2], atol=1e-6)
    for dx, dy in offs[:, :2]:  # (24)
        assert math.hypot(r.formation_reference[0] + dx - s.zone.center[0],
                          r.formation_reference[1] + dy - s.zone.center[1]) <= s.zone.radius + 1e-3
    cost = sum(np.linalg.norm(tr.controls, axis=1).sum() * h for tr in r.trajectories)
    assert r.objective == pytest.approx(cost, rel=1e-12) and r.l2_cost == r.objective
    assert r.smoothed_objective > r.objective  # sqrt(||u||^2 + eps) > ||u||
    assert r.max_defect < 1e-6 and r.max_violation < 1e-3
    assert set(r.violations) == {"initial", "controls", "states", "terminal", "zone", "obstacles",
                                 "separation"}


@needs_casadi
def test_terminal_course_keeps_the_guess_multiple_of_two_pi():
    from rendezvous.planner.nlp_baseline import solve_nlp

    # heading west, the zone to the north: the guess turns right and ends at 2 pi, not 0
    s = scenario_from_dict(_one_uav(course_deg=270.0, zone=(2000.0, 300.0)), "<one uav west>")
    a = assign(s)
    guess = initial_guess(s, a, "dubins")
    assert guess[0].states[-1, 4] == pytest.approx(2 * math.pi, abs=1e-6)
    r = solve_nlp(s, a, guess)
    assert r.success, r.status
    chi = r.trajectories[0].states[:, 4]
    assert chi[-1] == pytest.approx(2 * math.pi, abs=1e-9)
    assert chi.min() >= 1.5 * math.pi - 0.3  # no unwinding through south
    assert r.max_violation < 1e-3


@needs_casadi
def test_iteration_cap_is_reported_honestly():
    from rendezvous.planner.nlp_baseline import solve_nlp

    s = load_scenario("configs/paper-v.toml").first(2)
    a = assign(s)
    r = solve_nlp(s, a, initial_guess(s, a, "dubins"), max_iter=3)
    assert not r.success and r.status == "Maximum_Iterations_Exceeded" and r.iterations == 3
    assert r.max_defect > 1e-3  # three iterations from the guess do not close the dynamics


def test_inconsistent_arguments_are_input_errors():
    from rendezvous.planner.nlp_baseline import solve_nlp

    s = load_scenario("configs/paper-v.toml").first(2)
    a = assign(s)
    guess = initial_guess(s, a, "dubins")
    with pytest.raises(InputError, match="objective.*expected one of l2, energy"):
        solve_nlp(s, a, guess, objective="l1")
    with pytest.raises(InputError, match="expected 2 trajectories"):
        solve_nlp(s, a, guess[:1])


def test_missing_casadi_says_how_to_install(monkeypatch):
    from rendezvous.planner.nlp_baseline import solve_nlp

    s = scenario_from_dict(_one_uav(), "<one uav>")
    a = assign(s)
    monkeypatch.setitem(sys.modules, "casadi", None)  # makes `import casadi` raise ImportError
    with pytest.raises(InputError, match=r"pip install rendezvous\[bench\]"):
        solve_nlp(s, a, initial_guess(s, a, "dubins"))


@needs_casadi
@pytest.mark.slow
def test_seven_uav_paper_v_case():
    from rendezvous.planner.nlp_baseline import solve_nlp

    s = load_scenario("configs/paper-v.toml")
    a = assign(s)
    r = solve_nlp(s, a, initial_guess(s, a, "dubins"))
    assert r.success, r.status
    # measured here: 552.0-553.5 (IPOPT's path depends on the BLAS threads); the issue: 553.9
    assert 540.0 < r.objective < 565.0
    assert r.max_defect < 1e-6 and r.max_violation < 1e-3


@needs_casadi
def test_progress_reports_iterations():
    import io

    from rendezvous.planner.nlp_baseline import solve_nlp

    from rendezvous.infra.progress import Progress

    s = scenario_from_dict(_one_uav(course_deg=270.0, zone=(2000.0, 300.0)), "<one uav west>")
    a = assign(s)
    stream = io.StringIO()
    r = solve_nlp(s, a, initial_guess(s, a, "dubins"), progress=Progress("nlp", stream=stream))
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith("nlp: IPOPT iteration 1, objective ")
    assert lines[-1].startswith(f"nlp: IPOPT Solve_Succeeded after {r.iterations} iterations")


@needs_casadi
def test_the_energy_rate_table_in_the_nlp_is_the_scenario_s():
    import casadi as ca
    from rendezvous.planner.nlp_baseline import _table

    from rendezvous.infra.resources import config_path

    e = load_scenario(config_path("paper-v-j3cub.toml")).limits.energy_rate
    assert e is not None and len(e.speed) > 1 and len(e.lateral) > 1
    v, a = ca.SX.sym("v"), ca.SX.sym("a")
    f = ca.Function("f", [v, a], [_table(ca, e.speed, e.lateral, e.maximum, v, a)])
    rng = np.random.default_rng(3)
    for vv, aa in zip(rng.uniform(e.speed[0] - 3, e.speed[-1] + 3, 40),
                      rng.uniform(0.0, e.lateral[-1] + 1.0, 40), strict=True):
        assert float(f(vv, aa)) == pytest.approx(float(e.bounds(np.array(vv), np.array(aa))[1]), abs=1e-9)


@needs_casadi
def test_a_windy_j3cub_case_is_solved_in_its_wind_within_its_energy_rate():
    from rendezvous.planner.nlp_baseline import solve_nlp

    from rendezvous.infra.resources import config_path

    s = load_scenario(config_path("paper-v-j3cub.toml")).first(2).with_changes(wind=(0.0, 3.0))
    a = assign(s)
    r = solve_nlp(s, a, initial_guess(s, a, "timed"), ipopt_options={"max_cpu_time": 60.0})
    assert r.success, r.status
    assert r.max_defect < 1e-4 and r.violations["energy_rate"] < 1e-4  # both with the wind
    S = np.array([t.states for t in r.trajectories])
    U = np.array([t.controls for t in r.trajectories])
    from rendezvous.planner.nlp_baseline import trapezoidal_defects

    calm = max(float(np.abs(trapezoidal_defects(S[i], U[i], s.step)).max()) for i in range(2))
    assert calm > 1.0  # the same trajectories are not a solution in still air
