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


def test_a_uav_starting_outside_the_headroom_band_gets_a_band_of_its_own_that_closes_in(configs):
    from dataclasses import replace

    s = load_scenario(configs / "paper-v-arduplane.toml").first(2)  # 20..33 m/s, headroom 5
    fast = replace(s.uavs[0], speed=31.0)  # 3 m/s above the band's 28, inside the limits
    lim = replace(s.limits, speed_headroom_ramp=0.25)
    s2 = s.with_changes(uavs=(fast, s.uavs[1]), limits=lim)
    lo, hi = lim.planning_speed_band(np.array([31.0, 26.0, 36.0]), np.array([0.0, 4.0, 12.0, 40.0]))
    np.testing.assert_allclose(hi[0], [31.0, 30.0, 28.0, 28.0])  # closing in at 0.25 m/s^2
    np.testing.assert_allclose(hi[1], 28.0)
    np.testing.assert_allclose(lo[:2], 25.0)
    np.testing.assert_allclose(hi[2], [33.0, 33.0, 33.0, 28.0])  # never above the limits
    p = problem_data(s2, (0, 1))
    assert p.state_hi.shape == (2, s.intervals, 6)
    np.testing.assert_allclose(p.state_hi[..., 3], lim.planning_speed_band(p.s0[:, 3], p.t[1:])[1])
    assert p.state_hi[1, 0, 3] == 28.0 and p.state_hi[0, 0, 3] > 28.0
    np.testing.assert_allclose(p.state_lo[..., 2], s.limits.altitude[0])  # the others unchanged
    assert problem_data(s, (0, 1)).state_hi.shape == (6,)  # no ramp: one band for all
