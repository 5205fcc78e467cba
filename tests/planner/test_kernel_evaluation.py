"""The nonlinear model: violations against the constraints computed here, the merit's weights,
and the subproblem's model of the merit."""

from __future__ import annotations

import numpy as np
import pytest
from rendezvous.planner.kernel import evaluation
from rendezvous.planner.kernel.layout import AVOID_SLACK_SCALE, ENERGY_SLACK_SCALE, STATE_SCALE
from rendezvous.planner.kernel.options import ALL_AVOIDANCE, NO_AVOIDANCE, Avoid


def test_violations_by_kind_against_the_margins(case):
    s, tr, nom = case("paper-v-j3cub", n=4)
    v = tr.violations(nom, ALL_AVOIDANCE)
    assert set(v) == {"defect", "state", "control", "obstacle", "separation", "energy"}
    assert set(tr.violations(nom, NO_AVOIDANCE)) == {"defect", "state", "control", "energy"}
    assert set(tr.violations(nom, Avoid(True, False))) == set(v) - {"separation"}
    S = nom.states
    dist = np.linalg.norm(S[:, 1:, None, :2] - tr.obs_center, axis=-1)
    np.testing.assert_allclose(v["obstacle"], np.maximum(0.0, tr.obs_radius - dist))
    # a margin of m asks m more of every node
    c = tr.no_clearance
    wide = c.with_repair(c.obstacle_repair + 50.0, c.pair_repair + 30.0, c.energy_repair)
    w = tr.violations(nom, ALL_AVOIDANCE, wide)
    np.testing.assert_allclose(w["obstacle"], np.maximum(0.0, tr.obs_radius + 50.0 - dist))
    i, j = tr.pairs[:, 0], tr.pairs[:, 1]
    pd = np.linalg.norm(S[i, 1:, :3] - S[j, 1:, :3], axis=-1)
    want = np.maximum(0.0, tr.pair_need[:, None] + 30.0 - pd)
    want[:, -1] = np.maximum(0.0, tr.pair_need - pd[:, -1])  # the rendezvous node: no margin
    np.testing.assert_allclose(w["separation"], want)
    np.testing.assert_allclose(v["defect"], np.abs(tr.defects(S, nom.controls)))


def test_summary_takes_the_largest_of_each_kind(case):
    s, tr, nom = case(n=3)
    v = tr.violations(nom, ALL_AVOIDANCE)
    out = evaluation.summarize(v)
    assert out["defect"] == pytest.approx(np.max(v["defect"] / STATE_SCALE))
    assert out["defect_position_m"] == pytest.approx(np.max(v["defect"][..., :3]))
    assert out["obstacle"] == pytest.approx(np.max(v["obstacle"]))
    assert "energy" not in out  # paper-v has no energy-rate band


def test_merit_weighs_violations_like_the_soft_form_weighs_slacks(case):
    s, tr, nom = case("paper-v-j3cub", n=3)
    v = tr.violations(nom, ALL_AVOIDANCE)
    o = tr.options
    expected = (np.sum(np.linalg.norm(nom.controls, axis=-1)) * tr.h
                + o.defect_weight * np.sum(v["defect"] / STATE_SCALE)
                + o.avoid_weight * (v["obstacle"].sum() + v["separation"].sum()) / AVOID_SLACK_SCALE
                + o.energy_weight * v["energy"].sum() / ENERGY_SLACK_SCALE)
    assert tr.merit(nom, ALL_AVOIDANCE) == pytest.approx(expected, rel=1e-12)
    assert tr.merit(nom, ALL_AVOIDANCE, v=v) == tr.merit(nom, ALL_AVOIDANCE)
    energy = case("paper-v-j3cub", n=3, objective="energy")[1]
    assert energy.control_cost(nom.controls) == pytest.approx(np.sum(nom.controls ** 2) * tr.h)


def test_linear_merit_is_the_cost_plus_the_weighted_slack(case):
    s, tr, nom = case("paper-v-j3cub", n=3)
    z = tr.layout.pack(nom)
    assert tr.slack_penalty(z) == 0.0
    assert tr.linear_merit(z) == pytest.approx(tr.control_cost(nom.controls))
    soft = tr.soft_twin()
    zs = soft.layout.pack(nom)
    zs[soft.layout.iVp[0, 0, 0]] = 2.0
    zs[soft.layout.iEo[0, 0, 0]] = 1.0
    zs[soft.layout.iEe[0, 0, 1]] = 3.0
    o = soft.options
    slack = 2.0 * o.defect_weight + o.avoid_weight + 3.0 * o.energy_weight
    assert soft.slack_penalty(zs) == pytest.approx(slack)
    assert soft.linear_merit(zs) == pytest.approx(tr.control_cost(nom.controls) + slack)
