"""Dubins paths: known cases, the classic pitfalls, sampling, and OMPL as an independent check."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ompl import base as ob
from rendezvous.planner.dubins import shortest, shortest_path


def ompl_length(q0, q1, radius):  # noqa: ANN001
    space = ob.DubinsStateSpace(radius)  # isSymmetric=False: the true (asymmetric) distance
    a, b = space.allocState(), space.allocState()
    a.setX(q0[0]), a.setY(q0[1]), a.setYaw(q0[2])
    b.setX(q1[0]), b.setY(q1[1]), b.setYaw(q1[2])
    return space.distance(a, b)


def test_straight_line():
    p = shortest_path((0.0, 0.0, 0.0), (500.0, 0.0, 0.0), 50.0)
    assert p.length == pytest.approx(500.0) and p.segments[1] == pytest.approx(500.0)
    q = shortest_path((0.0, 0.0, math.pi / 2), (0.0, 300.0, math.pi / 2), 50.0)  # due east
    assert q.length == pytest.approx(300.0)


def test_pure_turn_clockwise_is_a_right_turn():
    r = 100.0
    # course 0 (north) to course 90 (east): a quarter circle to the right, centre 100 m east
    p = shortest_path((0.0, 0.0, 0.0), (r, r, math.pi / 2), r)
    assert p.length == pytest.approx(math.pi / 2 * r)
    assert p.word[0] == "R" and p.segments[1] == pytest.approx(0.0, abs=1e-9)
    left = shortest_path((0.0, 0.0, 0.0), (r, -r, -math.pi / 2), r)
    assert left.length == pytest.approx(math.pi / 2 * r) and left.word[0] == "L"


def test_goal_on_the_start_circle_is_not_a_full_loop():
    p = shortest_path((0.0, 0.0, 0.0), (math.sin(1.0), 1.0 - math.cos(1.0), 1.0), 1.0)
    assert p.length == pytest.approx(1.0, abs=1e-9)
    p = shortest_path((0.0, 0.0, 0.0), (math.sin(1.0), -(1.0 - math.cos(1.0)), -1.0), 1.0)
    assert p.length == pytest.approx(1.0, abs=1e-9)


def test_coincident_poses_have_length_zero():
    for chi in (0.0, 1.0, -2.5, 2 * math.pi):
        p = shortest_path((10.0, -4.0, chi), (10.0, -4.0, chi), 30.0)
        assert p.length == pytest.approx(0.0, abs=1e-9)
    # the same heading written another way round
    assert shortest_path((0, 0, 0.3), (0, 0, 0.3 + 2 * math.pi), 5.0).length == pytest.approx(0.0)


def test_ccc_words_when_the_goal_is_close():
    # a reversal in place needs a CCC word: R L R or L R L with the middle arc longer than pi
    p = shortest_path((0.0, 0.0, 0.0), (0.0, 20.0, math.pi), 100.0)
    assert p.word in ("RLR", "LRL")
    assert p.segments[1] > math.pi * 100.0
    assert p.length == pytest.approx(ompl_length((0, 0, 0), (0, 20, math.pi), 100.0))


def test_random_poses_against_ompl():
    rng = np.random.default_rng(42)
    m = 3000
    q0 = np.column_stack([rng.uniform(-800, 800, (m, 2)), rng.uniform(-7, 7, m)])
    q1 = np.column_stack([rng.uniform(-800, 800, (m, 2)), rng.uniform(-7, 7, m)])
    # include near-coincident and very close pairs, where the pitfalls live
    q1[:300, :2] = q0[:300, :2] + rng.normal(0, 5, (300, 2))
    radius = rng.uniform(5.0, 250.0, m)
    ours, _, _ = shortest(q0, q1, radius)
    theirs = np.array([ompl_length(a, b, r) for a, b, r in zip(q0, q1, radius, strict=True)])
    np.testing.assert_allclose(ours, theirs, rtol=1e-9, atol=1e-7)


def test_sampling_reaches_the_goal_and_respects_the_radius():
    rng = np.random.default_rng(7)
    for _ in range(200):
        q0 = (*rng.uniform(-500, 500, 2), rng.uniform(-4, 4))
        q1 = (*rng.uniform(-500, 500, 2), rng.uniform(-4, 4))
        r = float(rng.uniform(20, 200))
        p = shortest_path(q0, q1, r)
        assert p.end_error() < 1e-7
        s = np.linspace(0.0, p.length, 400)
        pts = p.sample(s)
        assert np.allclose(pts[0], q0)
        assert np.hypot(*(pts[-1, :2] - np.array(q1[:2]))) < 1e-7
        assert abs(math.remainder(pts[-1, 2] - q1[2], 2 * math.pi)) < 1e-9
        step = np.hypot(*np.diff(pts[:, :2], axis=0).T)
        assert np.all(step <= s[1] - s[0] + 1e-9)  # arc length parametrization (chords <= arcs)
        dchi = np.abs(np.diff(pts[:, 2]))
        assert np.all(dchi <= (s[1] - s[0]) / r + 1e-9)  # curvature at most 1 / r


def test_sampled_course_follows_the_direction_of_motion():
    p = shortest_path((0.0, 0.0, 0.2), (400.0, 300.0, 2.0), 60.0)
    s = np.linspace(0.0, p.length, 2000)
    pts = p.sample(s)
    d = np.diff(pts[:, :2], axis=0)
    chord_course = np.arctan2(d[:, 1], d[:, 0])  # x north, y east: atan2(east, north)
    mid = 0.5 * (pts[1:, 2] + pts[:-1, 2])
    err = np.abs(np.angle(np.exp(1j * (chord_course - mid))))
    assert err.max() < 1e-3
