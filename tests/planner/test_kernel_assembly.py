"""The assembly: static rows built once and never changed by an iteration, programs that depend
only on their arguments, the sparsity pattern following the active set."""

from __future__ import annotations

import numpy as np
import pytest
from rendezvous.planner.kernel.assembly import assemble
from rendezvous.planner.kernel.options import ALL_AVOIDANCE, NO_AVOIDANCE

TRUST = np.array([300.0, 300.0, 50.0, 5.0, 0.5, 0.2])


def same(a, b) -> bool:  # noqa: ANN001
    return (a.A.shape == b.A.shape and (a.A != b.A).nnz == 0 and np.array_equal(a.b, b.b)
            and np.array_equal(a.q, b.q) and a.P.shape == b.P.shape and (a.P != b.P).nnz == 0
            and a.zero == b.zero and a.nonneg == b.nonneg and a.soc == b.soc)


def test_an_iteration_leaves_the_static_program_as_it_was(case):
    s, tr, nom = case("paper-v-j3cub", n=3)
    values, b = tr.static.values.copy(), tr.static.b.copy()
    first = tr.program(nom, TRUST, ALL_AVOIDANCE)
    other = nom.copy()
    other.states[:, 1:, 0] += 40.0
    other.controls[..., 1] += 0.3
    second = tr.program(other, TRUST * 0.5, ALL_AVOIDANCE)
    np.testing.assert_array_equal(tr.static.values, values)
    np.testing.assert_array_equal(tr.static.b, b)
    assert not same(first, second)
    assert same(first, tr.program(nom, TRUST, ALL_AVOIDANCE))  # no state between the calls


def test_rows_in_each_cone_and_the_constant_right_hand_sides(case):
    s, tr, nom = case("paper-v-j3cub", n=3)
    prog = tr.program(nom, TRUST, ALL_AVOIDANCE)
    n_obs, n_pair = prog.active_rows
    st = tr.static
    assert prog.zero == st.n_zero == tr.N * 6 * (tr.K + 2)  # initial, dynamics, terminal
    assert prog.nonneg == st.n_static_nonneg + n_obs + n_pair
    assert prog.A.shape == (st.static_rows + n_obs + n_pair + len(st.soc_b), tr.nz)
    assert sum(prog.soc) == len(st.soc_b)
    np.testing.assert_allclose(prog.b[tr.b_slices["init"]], (tr.problem.s0 / tr.ds).ravel())
    lim = s.limits
    np.testing.assert_allclose(prog.b[tr.b_slices["u_hi"]].reshape(tr.N, tr.K1, 3) * tr.du,
                               np.broadcast_to(lim.u_max, (tr.N, tr.K1, 3)))
    # the trust region's rows bound each state to nominal +- trust within the state bounds
    hi = prog.b[tr.b_slices["s_hi"]].reshape(tr.N, tr.K, 6) * tr.ds
    np.testing.assert_allclose(hi, np.minimum(tr.state_hi, nom.states[:, 1:] + TRUST))


def test_the_pattern_follows_the_active_set_and_the_owner(case):
    s, tr, nom = case(n=3)
    act = tr.active_avoidance(nom, TRUST)
    a = tr.program(nom, TRUST, ALL_AVOIDANCE, active=act)
    moved = nom.copy()
    moved.states[:, 1:, 1] += 1.0  # a metre: the same rows, other numbers
    b = tr.program(moved, TRUST, ALL_AVOIDANCE, active=act)
    assert a.pattern == b.pattern and not same(a, b)
    assert a.active_rows == act.counts
    c = tr.program(nom, TRUST, NO_AVOIDANCE)
    assert c.active_rows == (0, 0) and c.pattern != a.pattern
    direct = assemble(tr.static, tr.problem, tr.layout, tr.options, nom, TRUST, act,
                      tr.no_clearance, owner=id(tr))
    assert same(direct, a) and direct.pattern == a.pattern


def test_the_soft_form_adds_slack_columns_to_the_same_rows(case):
    s, tr, nom = case(n=3)
    soft = tr.soft_twin()
    assert soft.options.soft and soft.soft_twin() is soft and not tr.options.soft
    h = tr.program(nom, TRUST, ALL_AVOIDANCE)
    p = soft.program(nom, TRUST, ALL_AVOIDANCE)
    assert p.zero == h.zero and p.active_rows == h.active_rows
    assert p.A.shape[1] > h.A.shape[1] and p.nonneg > h.nonneg  # slack columns, slacks >= 0


def test_the_midpoint_speed_rows_hold_the_airspeed_between_the_nodes(case):
    from rendezvous.planner import dynamics

    s, tr, nom = case("paper-v", n=3, midpoint_speed=True)
    prog = tr.program(nom, TRUST, NO_AVOIDANCE)
    plain = case("paper-v", n=3)[1].program(nom, TRUST, NO_AVOIDANCE)
    assert prog.nonneg == plain.nonneg + 2 * tr.N * tr.K  # a lower and an upper row each
    rows = tr.static.b_slices
    Az = prog.A @ tr.layout.pack(nom)
    # the row's value is the airspeed at the midpoint of the flow with linear controls
    mid = np.empty((tr.N, tr.K))
    for k in range(tr.K):
        half = dynamics.foh_flow(nom.states[:, k], nom.controls[:, k],
                                 0.5 * (nom.controls[:, k] + nom.controls[:, k + 1]),
                                 0.5 * tr.h, 8, sensitivities=False)[0]
        mid[:, k] = half[:, 3]
    ds3 = tr.layout.ds[3]
    np.testing.assert_allclose(Az[rows["v_mid_hi"]].reshape(tr.N, tr.K) * ds3, mid, atol=1e-9)
    np.testing.assert_allclose(-Az[rows["v_mid_lo"]].reshape(tr.N, tr.K) * ds3, mid, atol=1e-9)
    lo, hi = s.limits.planning_speed
    np.testing.assert_allclose(prog.b[rows["v_mid_hi"]] * ds3, hi)
    np.testing.assert_allclose(-prog.b[rows["v_mid_lo"]] * ds3, lo)


def _pair_row(tr, prog, act, pair: int, node: int) -> np.ndarray:  # noqa: ANN001
    """The (x, y, h) coefficients of UAV i's position in the separation row of (pair, node)."""
    at = np.flatnonzero((act.pairs[:, 0] == pair) & (act.pairs[:, 1] == node))[0]
    row = tr.static_rows + act.counts[0] + at
    i = tr.pairs[pair, 0]
    A = prog.A.tocsr()
    return -np.array([A[row, tr.iS[i, node, c]] / tr.ds[c] for c in range(3)])


def test_the_last_separation_rows_follow_the_formation_where_the_nominals_would_cut_it_off(case):
    s, tr, nom = case(n=3, active_set=False)
    end, end_dist = tr.problem.pair_end_dir, tr.problem.pair_end_dist
    offs = s.formation.offsets[list(tr.points)]
    np.testing.assert_allclose(end[0, :2] * end_dist[0], offs[0, :2] - offs[1, :2], atol=1e-9)
    K = tr.K

    def turned(angle: float, nodes: tuple[int, ...]):  # noqa: ANN202 - pair 0 turned off its end
        out = nom.copy()
        c, sn = np.cos(angle), np.sin(angle)
        for k in nodes:
            out.states[0, k, :2] = out.states[1, k, :2] + 150.0 * np.array(
                [[c, -sn], [sn, c]]) @ end[0, :2]
            out.states[0, k, 2] = out.states[1, k, 2]
        return out

    def rows(tr_, near):  # noqa: ANN001, ANN202
        act = tr_.active_avoidance(near, TRUST)
        return _pair_row(tr_, tr_.program(near, TRUST, ALL_AVOIDANCE, active=act), act, 0, K - 1)

    def direction(near) -> np.ndarray:  # noqa: ANN001
        rel = near.states[0, K - 1, :3] - near.states[1, K - 1, :3]
        return rel / np.linalg.norm(rel)

    # 26 degrees off: the nominal's half-space at the last node before the rendezvous would ask
    # more than the pair's formation distance (the formation's own point cut off): along the
    # formation instead, a conservative half-space the formation's point meets
    assert end_dist[0] * np.cos(0.45) < tr.pair_need[0]
    near = turned(0.45, (K - 2, K - 1))
    np.testing.assert_allclose(rows(tr, near), end[0], atol=1e-9)
    # 11 degrees off: the nominal's half-space keeps the formation's point: the nominal's
    assert end_dist[0] * np.cos(0.2) > tr.pair_need[0]
    near = turned(0.2, (K - 1,))
    np.testing.assert_allclose(rows(tr, near), direction(near), atol=1e-9)
    # more than 60 degrees off, or switched off: the nominal's
    near = turned(1.2, (K - 1,))
    np.testing.assert_allclose(rows(tr, near), direction(near), atol=1e-9)
    tr_off = case(n=3, active_set=False, end_direction_nodes=0)[1]
    near = turned(0.45, (K - 1,))
    np.testing.assert_allclose(rows(tr_off, near), direction(near), atol=1e-9)
    # earlier nodes: the nominal's
    near = turned(0.45, (K - 2, K - 1))
    act = tr.active_avoidance(near, TRUST)
    rel = near.states[0, K - 2, :3] - near.states[1, K - 2, :3]
    np.testing.assert_allclose(_pair_row(tr, tr.program(near, TRUST, ALL_AVOIDANCE, active=act),
                                         act, 0, K - 2), rel / np.linalg.norm(rel), atol=1e-9)


def test_bound_repairs_tighten_the_state_bounds_at_their_nodes(case):
    s, tr, nom = case(n=2)
    clr = tr.no_clearance
    bound = np.zeros((tr.N, tr.K1, 6, 2))
    bound[1, 5, 2, 1] = 7.0  # 7 m off UAV 2's altitude ceiling at node 5
    bound[0, 3, 5, 0] = 0.01  # 0.01 rad off UAV 1's lowest flight-path angle at node 3
    wide = np.array([1e4, 1e4, 1e4, 100.0, 10.0, 10.0])
    plain = tr.program(nom, wide, NO_AVOIDANCE, clearance=clr)
    tight = tr.program(nom, wide, NO_AVOIDANCE,
                       clearance=clr.with_repair(clr.obstacle_repair, clr.pair_repair,
                                                 clr.energy_repair, bound))
    hi0 = plain.b[tr.b_slices["s_hi"]].reshape(tr.N, tr.K, 6) * tr.ds
    hi1 = tight.b[tr.b_slices["s_hi"]].reshape(tr.N, tr.K, 6) * tr.ds
    lo0 = -plain.b[tr.b_slices["s_lo"]].reshape(tr.N, tr.K, 6) * tr.ds
    lo1 = -tight.b[tr.b_slices["s_lo"]].reshape(tr.N, tr.K, 6) * tr.ds
    dhi, dlo = hi0 - hi1, lo1 - lo0
    assert dhi[1, 4, 2] == pytest.approx(7.0) and dlo[0, 2, 5] == pytest.approx(0.01)
    dhi[1, 4, 2] = dlo[0, 2, 5] = 0.0
    assert np.allclose(dhi, 0.0) and np.allclose(dlo, 0.0)  # nowhere else


@pytest.mark.parametrize("objective", ["l2", "energy"])
def test_below_prox_below_the_free_states_are_pulled_toward_the_nominal(case, objective):
    s, tr, nom = case("paper-v-j3cub", n=3, objective=objective)
    assert TRUST[0] >= tr.options.prox_below  # no proximal term at this trust region
    far = tr.program(nom, TRUST, ALL_AVOIDANCE)
    assert far.P is tr.static.P and far.q is tr.static.q
    trust = TRUST * 0.2  # 60 m of position
    near = tr.program(nom, trust, ALL_AVOIDANCE)
    L = tr.layout
    free = L.iS[:, 1:, :].reshape(-1, 6)
    # (w / 2) sum ((s - s_bar) / trust)^2 in the scaled variables z = s / ds
    w = tr.options.prox_weight * (L.ds / trust) ** 2
    np.testing.assert_allclose(near.P.diagonal()[free], np.broadcast_to(w, free.shape))
    z_bar = L.pack(nom)
    np.testing.assert_allclose(near.q[free], tr.static.q[free] - w * z_bar[free])
    others = np.setdiff1d(np.arange(L.nz), free.ravel())  # the initial states, controls, ...
    np.testing.assert_array_equal(near.P.diagonal()[others], tr.static.P.diagonal()[others])
    np.testing.assert_array_equal(near.q[others], tr.static.q[others])
    if objective == "energy":  # the controls' own quadratic terms are kept
        assert np.all(near.P.diagonal()[L.iU.ravel()] > 0.0)
    assert near.pattern != far.pattern  # the term's P entries are a sparsity of their own
    assert same(near, tr.program(nom, trust, ALL_AVOIDANCE))


def test_the_proximal_step_is_shorter_and_no_better_on_the_model(case):
    from rendezvous.planner.solvers import ClarabelBackend

    # the soft form: the guess need not be consistent for the step to exist
    s, prox, nom = case("paper-v-j3cub", n=3, soft=True)
    _, plain, _ = case("paper-v-j3cub", n=3, soft=True, prox_weight=0.0)
    trust = TRUST * 0.2
    a = ClarabelBackend(tol=1e-8).solve(prox.program(nom, trust, NO_AVOIDANCE))
    b = ClarabelBackend(tol=1e-8).solve(plain.program(nom, trust, NO_AVOIDANCE))
    assert a.ok and b.ok

    def moved(z):  # noqa: ANN001, ANN202
        return float(np.sum(((plain.unpack(z).states[:, 1:] - nom.states[:, 1:]) / trust) ** 2))

    assert moved(a.z) < moved(b.z)
    # the plain step minimizes the model merit alone: the proximal one is no better on it
    assert plain.linear_merit(a.z) >= plain.linear_merit(b.z) * (1.0 - 1e-6)
