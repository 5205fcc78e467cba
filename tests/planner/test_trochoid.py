"""Trochoidal (wind-aware) path lengths: calm air is Dubins, OMPL's TrochoidStateSpace agrees in
wind, a tailwind shortens and a headwind lengthens the air path, and the crab angle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rendezvous.planner.dubins import shortest
from rendezvous.planner.trochoid import crab_heading, trochoid_lengths, wind_cost_matrix

RNG = np.random.default_rng(7)
A = np.column_stack([RNG.uniform(-1500, 1500, (12, 2)), RNG.uniform(-3, 3, 12)])
B = np.column_stack([RNG.uniform(-1500, 1500, (12, 2)), RNG.uniform(-3, 3, 12)])


def test_calm_air_is_the_dubins_length():
    res = trochoid_lengths(A, B, 180.0, 30.0, (0.0, 0.0))
    assert np.allclose(res.air_length, shortest(A, B, 180.0)[0])


@pytest.mark.parametrize("wind", [(0.0, 5.0), (-8.0, 0.0), (3.0, -4.0)])
def test_ompl_trochoid_state_space_gives_the_same_lengths(wind):
    ob = pytest.importorskip("ompl.base", reason="the ompl wheel is not installed")
    v = 30.0
    space = ob.TrochoidStateSpace(180.0, math.hypot(*wind) / v, math.atan2(wind[1], wind[0]))
    ours = trochoid_lengths(A[:6], B[:6], 180.0, v, wind, goal_course=False).air_length
    same = 0
    for k in range(6):
        s1, s2 = space.allocState(), space.allocState()
        for s, q in ((s1, A[k]), (s2, B[k])):
            s.setX(float(q[0]))
            s.setY(float(q[1]))
            s.setYaw(float(q[2]))
        theirs = space.distance(s1, s2)
        # never longer; shorter only where the moving goal crosses a jump of the Dubins length
        assert ours[k] <= theirs + 0.5
        same += abs(ours[k] - theirs) <= 0.5
    assert same >= 4


def test_a_tailwind_shortens_and_a_headwind_lengthens_a_straight_leg():
    a, b = np.array([[0.0, 0.0, 0.0]]), np.array([[3000.0, 0.0, 0.0]])
    tail = trochoid_lengths(a, b, 180.0, 30.0, (5.0, 0.0)).air_length[0]
    head = trochoid_lengths(a, b, 180.0, 30.0, (-5.0, 0.0)).air_length[0]
    assert tail == pytest.approx(3000.0 * 30.0 / 35.0, rel=1e-4)
    assert head == pytest.approx(3000.0 * 30.0 / 25.0, rel=1e-4)


def test_crab_heading_holds_the_course_against_a_crosswind():
    psi = crab_heading(np.array([0.0]), np.array([30.0]), np.array([0.0, 6.0]))[0]
    ground = 30.0 * np.array([math.cos(psi), math.sin(psi)]) + (0.0, 6.0)
    assert math.atan2(ground[1], ground[0]) == pytest.approx(0.0, abs=1e-12)


def test_cost_matrix_shape_and_entries():
    c = wind_cost_matrix(A[:3], B[:3], np.full(3, 180.0), np.full(3, 30.0), (0.0, 5.0))
    assert c.shape == (3, 3)
    assert c[1, 2] == pytest.approx(trochoid_lengths(A[1], B[2], 180.0, 30.0, (0.0, 5.0)).air_length[0])
