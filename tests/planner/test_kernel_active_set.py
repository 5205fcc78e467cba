"""The active set: every row without it, rows by kind, and margins that bring rows in."""

from __future__ import annotations

import numpy as np
import pytest
from rendezvous.planner.kernel.active_set import active_avoidance
from rendezvous.planner.kernel.options import ALL_AVOIDANCE, Avoid, TranscriptionOptions

TRUST = np.array([50.0, 50.0, 5.0, 1.0, 0.1, 0.05])


def test_without_the_active_set_every_row_is_kept(case):
    s, tr, nom = case(n=4, active_set=False)
    act = tr.active_avoidance(nom, TRUST)
    # the rendezvous node has no separation rows: the formation fixes every pair's distance there
    assert act.counts == (tr.N * tr.K * tr.n_obs, len(tr.pairs) * (tr.K - 1))
    assert set(act.obstacles[:, 1]) == set(range(1, tr.K1))  # node 0 is fixed: never a row
    assert set(act.pairs[:, 1]) == set(range(1, tr.K))


def test_a_small_trust_region_keeps_only_reachable_rows(case):
    s, tr, nom = case(n=4)
    act = tr.active_avoidance(nom, TRUST)
    reach = float(np.hypot(TRUST[0], TRUST[1]))
    i, k, o = act.obstacles.T
    dist = np.linalg.norm(nom.states[i, k, :2] - tr.obs_center[o], axis=-1) - tr.obs_radius[o]
    assert np.all(dist < reach + 10.0)
    pi, k = act.pairs.T
    a, b = tr.pairs[pi, 0], tr.pairs[pi, 1]
    d = np.linalg.norm(nom.states[a, k, :3] - nom.states[b, k, :3], axis=-1) - tr.pair_need[pi]
    assert np.all(d < 2 * reach + 10.0)
    full = case(n=4, active_set=False)[1].active_avoidance(nom, TRUST)
    assert act.counts[0] < full.counts[0] and act.counts[1] <= full.counts[1]


def test_larger_margins_bring_more_rows_in(case):
    s, tr, nom = case(n=4)
    none = tr.no_clearance
    wider = none.with_repair(none.obstacle_repair + 200.0, none.pair_repair + 200.0,
                             none.energy_repair)
    a = active_avoidance(tr.problem, TranscriptionOptions(), nom, TRUST, none)
    b = active_avoidance(tr.problem, TranscriptionOptions(), nom, TRUST, wider)
    assert {tuple(r) for r in a.obstacles} < {tuple(r) for r in b.obstacles}
    assert {tuple(r) for r in a.pairs} <= {tuple(r) for r in b.pairs}
    assert a.counts[1] < b.counts[1]


def test_restricted_keeps_the_kinds_a_phase_asks_for(case):
    s, tr, nom = case(n=4, active_set=False)
    act = tr.active_avoidance(nom, TRUST)
    obstacles_only = act.restricted(Avoid(obstacles=True, separation=False))
    assert obstacles_only.counts == (act.counts[0], 0)
    assert act.restricted(Avoid(obstacles=False, separation=True)).counts == (0, act.counts[1])
    assert act.restricted(ALL_AVOIDANCE).key() == act.key()
    obs, pairs = act  # unpacks as (obstacle entries, pair entries)
    assert obs is act.obstacles and pairs is act.pairs


def test_a_kept_superset_lays_out_more_rows_and_solves_the_same_program(case):
    from rendezvous.planner.kernel.assembly import _member
    from rendezvous.planner.solvers import ClarabelBackend

    s, tr, nom = case(n=4)
    tr = tr.soft_twin()  # the fixture's nominal is not a feasible start for the hard form
    small = tr.active_avoidance(nom, TRUST)
    wide = tr.active_avoidance(nom, TRUST * 20.0)
    keep = small.union(wide)
    assert {tuple(r) for r in keep.pairs} == ({tuple(r) for r in small.pairs}
                                             | {tuple(r) for r in wide.pairs})
    assert keep.counts[1] > small.counts[1] and keep.union(small).key() == keep.key()
    plain = tr.program(nom, TRUST, ALL_AVOIDANCE, active=small)
    kept = tr.program(nom, TRUST, ALL_AVOIDANCE, active=small, keep=keep)
    assert kept.A.shape[0] == plain.A.shape[0] + sum(keep.counts) - sum(small.counts)
    assert kept.pattern != plain.pattern and kept.active_rows == plain.active_rows
    # the kept rows that are not active are empty: no coefficient, right-hand side 1 (0 <= 1)
    off = _member(keep.pairs, small.pairs, (tr.K1,)) == 0
    assert off.any()
    first = kept.zero + kept.nonneg - keep.counts[1]  # the pair rows come last
    rows = np.arange(first, first + keep.counts[1])[off]
    assert np.all(kept.b[rows] == 1.0)
    assert kept.A.tocsr()[rows].count_nonzero() == 0
    z_plain = ClarabelBackend(tol=1e-8).solve(plain)
    z_kept = ClarabelBackend(tol=1e-8).solve(kept)
    assert z_plain.ok and z_kept.ok
    # the same optimum (to the solver's tolerance: the L2 objective has flat valleys)
    assert tr.linear_merit(z_kept.z) == pytest.approx(tr.linear_merit(z_plain.z), rel=3e-5)
    np.testing.assert_allclose(tr.unpack(z_kept.z).states, tr.unpack(z_plain.z).states,
                               atol=0.1)
    # the same layout for the next nominal: the solver's workspace is updated, not set up again
    backend = ClarabelBackend()
    backend.solve(kept)
    again = tr.program(nom, TRUST * 0.5, ALL_AVOIDANCE, active=small, keep=keep)
    assert again.pattern == kept.pattern and backend.solve(again).ok


def test_the_scp_sets_the_solver_up_again_only_when_the_kept_rows_change(case):
    from rendezvous.planner.scp import ScpOptions, solve_scp
    from rendezvous.planner.solvers import ClarabelBackend

    class Counting(ClarabelBackend):
        def __init__(self) -> None:
            super().__init__()
            self.setups = 0
            self.solves = 0

        def solve(self, program):  # noqa: ANN001, ANN202
            self.solves += 1
            if not self.reuses(program):
                self.setups += 1
            return super().solve(program)

    s, tr, nom = case(n=4)
    backend = Counting()
    res = solve_scp(tr, nom, ScpOptions(max_iterations=14), backend=backend)
    assert backend.solves == len(res.iterations)
    counts = [tuple(r["active_rows"]) for r in res.iterations if r["phase"] == 2]
    changes = sum(a != b for a, b in zip(counts, counts[1:], strict=False))
    assert changes >= 4
    # a set-up for phase 1 and one for phase 2; then one only when the kept rows change, which
    # is less often than the active rows do (a layout per active set would need 2 + changes)
    assert 2 <= backend.setups < 2 + changes
