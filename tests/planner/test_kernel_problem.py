"""The problem data: pairs and their planned separation, grown obstacles, bounds, terminal targets."""

from __future__ import annotations

import math

import numpy as np
from rendezvous.planner.kernel.problem import problem_data
from rendezvous.planner.scenario import load_scenario
from rendezvous.planner.separation import required_separation


def test_pairs_obstacles_and_bounds_come_from_the_scenario(configs):
    s = load_scenario(configs / "paper-v-j3cub.toml")
    points = tuple(range(s.n))[::-1]
    p = problem_data(s, points)
    assert (p.N, p.K, p.K1) == (s.n, s.intervals, s.intervals + 1)
    assert p.h == s.step and p.t[-1] == s.rendezvous_time and len(p.t) == p.K1
    assert [tuple(ij) for ij in p.pairs] == [(i, j) for i in range(s.n) for j in range(i + 1, s.n)]
    need = required_separation(s, points)
    assert all(p.pair_need[k] == need[i, j] for k, (i, j) in enumerate(p.pairs))
    np.testing.assert_array_equal(p.obs_radius, [o.radius + s.limits.obstacle_margin
                                                 for o in s.obstacles])
    assert p.n_obs == len(s.obstacles) and p.energy is s.limits.energy_rate
    assert p.state_lo[4] == -math.inf and p.state_hi[4] == math.inf  # the course is free
    assert (p.state_lo[3], p.state_hi[3]) == s.limits.planning_speed
    np.testing.assert_array_equal(p.s0, [u.state for u in s.uavs])
    assert p.wind is None and np.all(p.course_turns == 0.0)


def test_terminal_targets_hold_each_course_at_its_turns_and_each_point_at_its_altitude(configs):
    s = load_scenario(configs / "paper-v.toml").first(3)
    p = problem_data(s, (2, 0, 1), course_turns=np.array([1.0, 0.0, -1.0]))
    t = p.terminal_targets
    offs = s.formation.offsets
    np.testing.assert_allclose(t[:, 0], [s.final.altitude + offs[j, 2] for j in (2, 0, 1)])
    np.testing.assert_allclose(t[:, 2], s.final.course + 2 * math.pi * np.array([1.0, 0.0, -1.0]))
    assert np.all(t[:, 1] == s.final.speed) and np.all(t[:, 3] == s.final.flight_path_angle)


def test_one_uav_has_no_pairs(configs):
    p = problem_data(load_scenario(configs / "paper-v.toml").first(1), (0,))
    assert p.pairs.shape == (0, 2) and p.pair_need.shape == (0,)
