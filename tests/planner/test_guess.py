"""Initial guesses: the timed guess is time-consistent (its positions follow its speeds, the speeds
stay in the band, a path too short for the time is stretched), meets the initial and terminal
states, and handles the planned wind by planning the path in the air."""

from __future__ import annotations

import numpy as np
import pytest
from rendezvous.planner.assignment import assign
from rendezvous.planner.guess import initial_guess
from rendezvous.planner.scenario import load_scenario

from rendezvous.testing.generate import suite_case


def kinematic_defect(states: np.ndarray, h: float, wind: np.ndarray) -> np.ndarray:
    """Trapezoidal horizontal position defects (m) of a node sequence."""
    v, chi, gam = states[:, 3], states[:, 4], states[:, 5]
    vel = np.column_stack([v * np.cos(gam) * np.cos(chi), v * np.cos(gam) * np.sin(chi)]) + wind
    return np.linalg.norm(np.diff(states[:, :2], axis=0) - 0.5 * h * (vel[1:] + vel[:-1]), axis=1)


@pytest.mark.parametrize("index", [6, 16, 8])  # loose (3 UAVs), loose (7), with wind
def test_timed_guess_is_time_consistent(index):
    s = suite_case(index, 0).scenario
    a = assign(s)
    wind = np.array(s.wind)
    timed = initial_guess(s, a, "timed")
    dubins = initial_guess(s, a, "dubins")
    vlo, vhi = s.limits.planning_speed
    timed_defects, dubins_defects = [], []
    for g, d, u, j in zip(timed, dubins, s.uavs, a.points, strict=True):
        assert np.allclose(g.states[0], u.state)
        goal = a.costs.goals[j]
        assert np.hypot(*(g.states[-1, :2] - goal[:2])) < 1e-6
        assert g.states[-1, 3] == pytest.approx(s.final.speed)
        assert g.states[-1, 4] == pytest.approx(goal[2] + 2 * np.pi * round(
            (g.states[-1, 4] - goal[2]) / (2 * np.pi)))
        assert np.all(g.states[:, 3] >= min(vlo, u.speed) - 1e-9)
        assert np.all(g.states[:, 3] <= max(vhi, u.speed) + 1e-9)
        timed_defects.append(float(np.max(kinematic_defect(g.states, s.step, wind))))
        dubins_defects.append(float(np.max(kinematic_defect(d.states, s.step, wind))))
    # per interval of 2.5-4.5 s: a few metres against tens for the constant-rate guess (more only
    # for a UAV no stretched path fits, whose speed is held at the band's edge)
    assert np.median(timed_defects) < 8.0
    assert all(a < 0.8 * b for a, b in zip(timed_defects, dubins_defects, strict=True))


def test_timed_guess_stretches_a_path_too_short_for_the_time():
    s = suite_case(6, 0).scenario  # loose: 40 % more time than the longest path needs at V_min
    a = assign(s)
    vlo = s.limits.planning_speed[0]
    for g, p in zip(initial_guess(s, a, "timed"), a.paths, strict=True):
        if p.length < vlo * s.rendezvous_time:
            flown = np.sum(np.hypot(*np.diff(g.states[:, :2], axis=0).T))
            assert flown > p.length + 0.5 * (vlo * s.rendezvous_time - p.length)


def test_timed_guess_leaves_a_path_that_fits_the_time(configs):
    s = load_scenario(configs / "paper-v.toml")
    a = assign(s)
    for g, d in zip(initial_guess(s, a, "timed"), initial_guess(s, a, "dubins"), strict=True):
        # same path: the end course (its multiple of 2 pi) and the end point agree
        assert g.states[-1, 4] == pytest.approx(d.states[-1, 4])
        assert np.allclose(g.states[-1, :3], d.states[-1, :3])


def test_the_timed_cruise_covers_the_path_and_the_stretch_takes_the_smallest_radius():
    from rendezvous.planner import guess
    from rendezvous.planner.dubins import shortest_path

    t = np.linspace(0.0, 80.0, 801)
    for length in (1800.0, 2400.0, 3000.0):
        vc = guess._cruise_for(length, t, 30.0, 30.0, 2.5, (22.0, 40.0))
        covered = guess._distance(t, guess._profile(t, 30.0, vc, 30.0, 2.5))[-1]
        assert abs(covered - length) < 1e-6
    # out of reach: the nearest bound of the band
    assert guess._cruise_for(1.0, t, 30.0, 30.0, 2.5, (22.0, 40.0)) == pytest.approx(22.0)
    assert guess._cruise_for(1e6, t, 30.0, 30.0, 2.5, (22.0, 40.0)) == pytest.approx(40.0)
    start, goal = np.array([0.0, 0.0, 0.0]), np.array([0.0, 600.0, np.pi])
    path = guess._stretched(start, goal, 100.0, 50.0, 1300.0, 1600.0)
    assert 1300.0 <= path.length <= 1300.0 + 1e-3
    assert shortest_path(start, goal, path.radius * (1.0 - 1e-6)).length < 1300.0
    # nothing fits: the radius whose path is nearest the interval
    near = guess._stretched(start, goal, 100.0, 50.0, 1000.0, 1010.0)
    radii = 100.0 * np.geomspace(1.0, guess.MAX_RADIUS_FACTOR, 48)
    gaps = [max(1000.0 - p.length, p.length - 1010.0, 0.0)
            for p in (shortest_path(start, goal, float(r)) for r in radii)]
    assert near.radius == pytest.approx(float(radii[int(np.argmin(gaps))]))
