"""The convex subproblem: half-spaces against the exact constraints, the rows of the program
against the nonlinear model, and the solver backends against each other."""

from __future__ import annotations

import numpy as np
import pytest
from rendezvous.planner.solvers import ClarabelBackend, CvxpyBackend, OsqpBackend
from rendezvous.planner.transcription import ALL_AVOIDANCE, NO_AVOIDANCE


def avoidance_rows(tr, prog):  # noqa: ANN001
    """(A, b) of the obstacle rows and of the separation rows appended after the static rows."""
    n_obs, n_pair = prog.active_rows
    A = prog.A.tocsr()
    lo = tr.static_rows
    return (A[lo:lo + n_obs], prog.b[lo:lo + n_obs], A[lo + n_obs:lo + n_obs + n_pair],
            prog.b[lo + n_obs:lo + n_obs + n_pair])


@pytest.mark.parametrize("end_nodes", [0, 1])
def test_half_spaces_are_tangent_at_the_nominal_and_inside_the_exact_safe_set(case, end_nodes):
    # every row present; end_nodes 1: the last node's rows along the formation where the nominal's
    # would cut the formation's point off (then tangent to the circle there, not at the nominal)
    s, tr, nom = case(active_set=False, end_direction_nodes=end_nodes)
    # UAV 1 at the last node before the rendezvous 26 degrees around UAV 2 from their formation
    # direction: the nominal's half-space would cut off their formation distance (108 m; 100 m
    # planned)
    end0 = tr.problem.pair_end_dir[0, :2]
    c, sn = np.cos(0.45), np.sin(0.45)
    nom.states[0, -2, :2] = nom.states[1, -2, :2] + 150.0 * np.array([[c, -sn], [sn, c]]) @ end0
    nom.states[0, -2, 2] = nom.states[1, -2, 2]
    trust = np.array([5000.0, 5000.0, 500, 50, 7, 3])
    prog = tr.program(nom, trust, ALL_AVOIDANCE)
    Ao, bo, Ap, bp = avoidance_rows(tr, prog)
    # no pair rows at the rendezvous node: the formation fixes each pair's distance there
    assert Ao.shape[0] == tr.N * tr.K * tr.n_obs and Ap.shape[0] == len(tr.pairs) * (tr.K - 1)
    z0 = np.zeros(tr.nz)
    z0[tr.iS] = nom.states / tr.ds
    # at the nominal the linearized rows equal the exact constraints (obstacles: |d| - r - m)
    lhs = Ao @ z0 - bo  # <= 0 when satisfied
    dist = np.linalg.norm(nom.states[:, 1:, None, :2] - tr.obs_center, axis=-1)
    np.testing.assert_allclose(-lhs, (dist - tr.obs_radius - tr.no_clearance.obstacle[:, 1:]).ravel(),
                               atol=1e-9)
    i, j = tr.pairs[:, 0], tr.pairs[:, 1]
    rel = nom.states[i, 1:-1, :3] - nom.states[j, 1:-1, :3]
    pd = np.linalg.norm(rel, axis=-1)
    need = tr.pair_need[:, None] + tr.no_clearance.pair[:, 1:-1]
    end = tr.problem.pair_end_dir
    along = np.einsum("pc,pc->p", rel[:, -1] / pd[:, -1:], end)
    late = (along > 0.5) & (along * tr.problem.pair_end_dist < need[:, -1]) & (end_nodes > 0)
    assert late.any() == (end_nodes > 0)
    expected = pd - need
    expected[late, -1] = np.einsum("pc,pc->p", rel[late, -1], end[late]) - need[late, -1]
    np.testing.assert_allclose(-(Ap @ z0 - bp), expected.ravel(), atol=1e-9)
    # any point that satisfies a half-space satisfies the exact (non-convex) constraint
    rng = np.random.default_rng(0)
    for _ in range(200):
        z = z0.copy()
        z[tr.iS[..., :3]] += rng.normal(0, 0.3, tr.iS[..., :3].shape)  # hundreds of metres
        S = z[tr.iS] * tr.ds
        ok_o = (Ao @ z - bo) <= 1e-9
        d = np.linalg.norm(S[:, 1:, None, :2] - tr.obs_center, axis=-1) - tr.obs_radius
        assert np.all(d.ravel()[ok_o] >= tr.no_clearance.obstacle[:, 1:].ravel()[ok_o] - 1e-6)
        ok_p = (Ap @ z - bp) <= 1e-9
        d = np.linalg.norm(S[i, 1:-1, :3] - S[j, 1:-1, :3], axis=-1)
        need = (tr.pair_need[:, None] + tr.no_clearance.pair[:, 1:-1]).ravel()
        assert np.all(d.ravel()[ok_p] >= need[ok_p] - 1e-6)


def test_active_set_keeps_every_row_the_trust_region_can_reach(case):
    s, tr, nom = case()
    for scale in (1.0, 0.1, 0.01):
        trust = np.array([2000.0, 2000, 200, 20, 6, 3]) * scale
        obs, pairs = tr.active_avoidance(nom, trust)
        reach = min(np.hypot(trust[0], trust[1]), tr.options.active_reach_cap)
        dist = np.linalg.norm(nom.states[:, 1:, None, :2] - tr.obs_center, axis=-1) - tr.obs_radius
        i, k, o = np.nonzero(dist < reach)
        kept = {tuple(r) for r in obs.tolist()}
        assert all((a, b + 1, c) in kept for a, b, c in zip(i, k, o, strict=True))


def test_linearized_dynamics_rows_predict_the_nonlinear_defect(case):
    s, tr, nom = case(n=2)
    prog = tr.program(nom, np.array([100.0, 100, 10, 2, 0.3, 0.1]), NO_AVOIDANCE)
    A = prog.A.tocsr()
    rows = slice(tr.b_slices["dyn"].start, tr.b_slices["dyn"].stop)
    rng = np.random.default_rng(1)
    dS = rng.normal(0, 1, nom.states.shape) * np.array([1, 1, 0.2, 0.02, 1e-3, 1e-3])
    dU = rng.normal(0, 0.01, nom.controls.shape)
    z = np.zeros(tr.nz)
    z[tr.iS] = (nom.states + dS) / tr.ds
    z[tr.iU] = (nom.controls + dU) / tr.du
    predicted = (A[rows] @ z - prog.b[rows]).reshape(tr.N, tr.K, 6) * tr.ds
    actual = tr.defects(nom.states + dS, nom.controls + dU)
    base = tr.defects(nom.states, nom.controls)
    # first order: the model error is far smaller than the change it predicts
    change = np.abs(actual - base).max()
    assert np.abs(predicted - actual).max() < 0.01 * change


@pytest.mark.parametrize("objective", ["l2", "energy"])
def test_backends_agree_on_a_subproblem(case, objective):
    s, tr, nom = case(n=3, objective=objective)
    prog = tr.program(nom, np.array([300.0, 300, 50, 5, 0.5, 0.2]), ALL_AVOIDANCE)
    a = ClarabelBackend(tol=1e-8).solve(prog)
    b = CvxpyBackend("CLARABEL").solve(prog)
    assert a.ok and b.ok
    va = prog.q @ a.z + 0.5 * a.z @ (prog.P @ a.z)
    vb = prog.q @ b.z + 0.5 * b.z @ (prog.P @ b.z)
    assert va == pytest.approx(vb, rel=1e-5, abs=1e-6)
    if objective == "energy":
        s, tr, nom = case(n=3, objective=objective, zone_polygon=64)
        prog = tr.program(nom, np.array([300.0, 300, 50, 5, 0.5, 0.2]), ALL_AVOIDANCE)
        assert not prog.soc
        a = ClarabelBackend(tol=1e-8).solve(prog)
        c = OsqpBackend(tol=1e-7).solve(prog)
        assert a.ok and c.ok
        va = prog.q @ a.z + 0.5 * a.z @ (prog.P @ a.z)
        vc = prog.q @ c.z + 0.5 * c.z @ (prog.P @ c.z)
        assert vc == pytest.approx(va, rel=1e-3)
    else:
        with pytest.raises(ValueError, match="quadratic programs only"):
            OsqpBackend().solve(prog)


def test_soft_form_is_feasible_where_the_hard_form_is_not(case):
    s, tr, nom = case(n=3)
    tiny = np.array([1.0, 1.0, 0.1, 0.01, 1e-3, 1e-3])  # the guess cannot be mended within 1 m
    hard = ClarabelBackend().solve(tr.program(nom, tiny, ALL_AVOIDANCE))
    soft_tr = tr.soft_twin()
    soft = ClarabelBackend().solve(soft_tr.program(nom, tiny, ALL_AVOIDANCE))
    assert not hard.ok and soft.ok
    assert soft_tr.slack_penalty(soft.z) > 0.0


@pytest.mark.parametrize("options", [{"prox_weight": -0.01}, {"prox_below": 0.0},
                                     {"prox_weight": float("nan")}])
def test_a_proximal_term_that_is_not_one_is_refused(case, options):
    with pytest.raises(ValueError, match="prox_weight must be >= 0 and prox_below > 0"):
        case(n=2, **options)
