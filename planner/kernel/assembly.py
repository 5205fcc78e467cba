"""The sparse assembly of the conic program: the static rows once, the numbers per iteration.

`build_static` lays out every row that keeps its sparsity for the whole run: initial states (18),
the dynamics rows (29) with their pattern from Eq. (6), formation terminal equalities (23), state
bounds (20), control bounds (19), the speed bounds at the intervals' midpoints, the slacks' signs
(soft form), energy-rate rows, the rendezvous zone (24) and the L2 objective's epigraph cones.
`assemble` fills the numbers of one iteration (linearized dynamics, the trust region within the
state bounds (33), energy-rate rows) into copies of the static values and appends the avoidance
half-spaces of the active set (obstacles (30), separation (31)); only those change the pattern of
A. Below `TranscriptionOptions.prox_below` of position trust the objective also gets the proximal
term on the free states (P's diagonal and q), which the pattern records too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from rendezvous.planner import dynamics
from rendezvous.planner.kernel.active_set import ActiveSet
from rendezvous.planner.kernel.clearance import Clearance
from rendezvous.planner.kernel.conic import ConicProgram
from rendezvous.planner.kernel.layout import (
    AVOID_SLACK_SCALE,
    ENERGY_SLACK_SCALE,
    FORMATION_SCALE,
    VariableLayout,
)
from rendezvous.planner.kernel.nominal import Nominal
from rendezvous.planner.kernel.options import TranscriptionOptions
from rendezvous.planner.kernel.problem import ProblemData
from rendezvous.planner.scenario import G

# Where the Jacobians of the flow (or of the trapezoid defect) can be nonzero, by Eq. (6):
# x, y depend on (x | y), V, chi, gamma; h on h, V, gamma; V on V; chi on V, chi, gamma;
# gamma on V, gamma (through the controls' 1/V); and on the controls accordingly.
STATE_MASK = np.array([
    [1, 0, 0, 1, 1, 1],
    [0, 1, 0, 1, 1, 1],
    [0, 0, 1, 1, 0, 1],
    [0, 0, 0, 1, 0, 0],
    [0, 0, 0, 1, 1, 1],
    [0, 0, 0, 1, 0, 1],
], dtype=bool)
CONTROL_MASK = np.array([
    [1, 1, 1],
    [1, 1, 1],
    [1, 0, 1],
    [1, 0, 0],
    [1, 1, 1],
    [1, 0, 1],
], dtype=bool)


class _Coo:
    """Append-only COO assembly that remembers where each named block's values live."""

    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []
        self.cols: list[np.ndarray] = []
        self.vals: list[np.ndarray] = []
        self.slices: dict[str, slice] = {}
        self.n = 0

    def add(self, name: str, rows: np.ndarray, cols: np.ndarray, vals: float | np.ndarray) -> None:
        r, c, v = (np.ravel(a) for a in np.broadcast_arrays(np.asarray(rows), np.asarray(cols),
                                                            np.asarray(vals, dtype=float)))
        self.rows.append(r.astype(np.int64))
        self.cols.append(c.astype(np.int64))
        self.vals.append(v.astype(float))
        self.slices[name] = slice(self.n, self.n + len(r))
        self.n += len(r)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if not self.rows:
            empty = np.zeros(0, dtype=np.int64)
            return empty, empty, np.zeros(0)
        return np.concatenate(self.rows), np.concatenate(self.cols), np.concatenate(self.vals)


@dataclass(frozen=True, eq=False)
class StaticProgram:
    """The rows that keep their sparsity for the whole run, with the constant numbers in place.

    `values` and `b` are templates: `assemble` copies them and fills the per-iteration numbers.
    """

    rows: np.ndarray  # COO of the zero and nonnegative rows
    cols: np.ndarray
    values: np.ndarray
    slices: dict[str, slice]  # where each named block's values live in `values`
    b: np.ndarray  # right-hand sides of the zero and nonnegative rows
    b_slices: dict[str, slice]  # where each named block's rows live
    n_zero: int  # rows in the zero cone
    n_static_nonneg: int  # static rows in the nonnegative cone
    soc_rows: np.ndarray  # COO of the second-order cone rows, indexed from 0
    soc_cols: np.ndarray
    soc_values: np.ndarray
    soc_b: np.ndarray
    soc_dims: list[int]
    P: sp.csc_matrix
    q: np.ndarray
    nz: int

    @property
    def static_rows(self) -> int:
        """Rows before the avoidance half-spaces (zero cone and static nonnegative rows)."""
        return self.n_zero + self.n_static_nonneg


def build_static(problem: ProblemData, layout: VariableLayout, options: TranscriptionOptions
                 ) -> StaticProgram:
    """Every row whose sparsity stays fixed, and every constant number, for one form."""
    p, L, o = problem, layout, options
    N, K, K1, ds, du = p.N, p.K, p.K1, L.ds, L.du
    s = p.scenario
    soft = o.soft
    coo = _Coo()
    b_parts: list[np.ndarray] = []
    b_slices: dict[str, slice] = {}
    row = 0

    def rows_block(name: str, count: int) -> np.ndarray:
        nonlocal row
        r = row + np.arange(count)
        b_slices[name] = slice(row, row + count)
        b_parts.append(np.zeros(count))
        row += count
        return r

    # ---- zero cone
    r = rows_block("init", N * 6).reshape(N, 6)
    coo.add("init", r, L.iS[:, 0, :], 1.0)
    r = rows_block("dyn", N * K * 6).reshape(N, K, 6)
    # each dynamics row (i, k, c) touches s_k, s_{k+1}, u_k, u_{k+1} where the Jacobians can
    # be nonzero (the structure of Eq. 6), and the virtual control in the soft form
    rr = r[..., None]
    for name, cols, mask in (("dyn_s0", L.iS[:, :-1], STATE_MASK),
                             ("dyn_s1", L.iS[:, 1:], STATE_MASK),
                             ("dyn_u0", L.iU[:, :-1], CONTROL_MASK),
                             ("dyn_u1", L.iU[:, 1:], CONTROL_MASK)):
        ci, cj = np.nonzero(mask)
        coo.add(name, rr[:, :, ci, 0], cols[:, :, cj], 0.0)
    if soft:
        coo.add("dyn_vp", r, L.iVp, -1.0)
        coo.add("dyn_vm", r, L.iVm, 1.0)
    r = rows_block("term", N * 6).reshape(N, 6)
    coo.add("term_s", r, L.iS[:, K, :], 1.0)
    coo.add("term_f", r[:, :2], np.broadcast_to(L.iF, (N, 2)), -FORMATION_SCALE / ds[:2])
    n_zero = row
    # ---- nonnegative cone (A z <= b)
    r = rows_block("s_hi", N * K * 6).reshape(N, K, 6)
    coo.add("s_hi", r, L.iS[:, 1:, :], 1.0)
    r = rows_block("s_lo", N * K * 6).reshape(N, K, 6)
    coo.add("s_lo", r, L.iS[:, 1:, :], -1.0)
    r = rows_block("u_hi", N * K1 * 3).reshape(N, K1, 3)
    coo.add("u_hi", r, L.iU, 1.0)
    r = rows_block("u_lo", N * K1 * 3).reshape(N, K1, 3)
    coo.add("u_lo", r, L.iU, -1.0)
    # the speed bounds at each interval's midpoint: dV/dt = u1 exactly, so with u1 linear the
    # airspeed there is V_k + h (3 u1_k + u1_k+1) / 8, linear in the variables
    cu0, cu1 = 3.0 * p.h / 8.0 * du[0] / ds[3], p.h / 8.0 * du[0] / ds[3]
    for name, sign in (("v_mid_hi", 1.0), ("v_mid_lo", -1.0)) if o.midpoint_speed else ():
        r = rows_block(name, N * K).reshape(N, K)
        coo.add(f"{name}_v", r, L.iS[:, :-1, 3], sign)
        coo.add(f"{name}_u0", r, L.iU[:, :-1, 0], sign * cu0)
        coo.add(f"{name}_u1", r, L.iU[:, 1:, 0], sign * cu1)
    if soft:
        cols = [L.iVp.ravel(), L.iVm.ravel(), L.iEo.ravel(), L.iEp.ravel()]
        if L.iEe is not None:
            cols.append(L.iEe.ravel())
        allc = np.concatenate(cols)
        coo.add("slack_pos", rows_block("slack_pos", len(allc)), allc, -1.0)
    if p.energy is not None:
        for k, side in enumerate(("hi", "lo")):
            r = rows_block(f"en_{side}", N * K1).reshape(N, K1)
            coo.add(f"en_{side}_g", r, L.iS[:, :, 5], 0.0)
            coo.add(f"en_{side}_v", r, L.iS[:, :, 3], 0.0)
            coo.add(f"en_{side}_u1", r, L.iU[:, :, 0], 0.0)
            coo.add(f"en_{side}_u2", r, L.iU[:, :, 1], 0.0)
            if L.iEe is not None:
                coo.add(f"en_{side}_e", r, L.iEe[:, :, k], -ENERGY_SLACK_SCALE)
    if o.zone_polygon:
        # the zone as an inscribed regular polygon: a_m . (X + d_j - c) <= r cos(pi / M)
        m = int(o.zone_polygon)
        ang = 2.0 * np.pi * np.arange(m) / m
        a = np.column_stack([np.cos(ang), np.sin(ang)])
        cx, cy = s.zone.center
        offs = s.formation.offsets
        r = rows_block("zone_poly", N * m).reshape(N, m)
        coo.add("zone_poly", r[..., None], np.broadcast_to(L.iF, (N, m, 2)),
                np.broadcast_to(a * FORMATION_SCALE, (N, m, 2)))
        rhs = s.zone.radius * np.cos(np.pi / m) - (offs[:, None, 0] - cx) * a[None, :, 0] \
            - (offs[:, None, 1] - cy) * a[None, :, 1]
        b_parts[-1][:] = rhs.ravel()
    n_static_nonneg = row - n_zero
    # ---- second-order cones, indexed from 0; shifted past the avoidance rows at assembly
    soc_coo = _Coo()
    soc_b: list[np.ndarray] = []
    soc_dims: list[int] = []
    srow = 0
    cx, cy = s.zone.center
    offs = s.formation.offsets
    for j in range(N if not o.zone_polygon else 0):
        soc_coo.add(f"zone{j}", srow + np.arange(1, 3), L.iF, -1.0)
        soc_b.append(np.array([s.zone.radius, offs[j, 0] - cx, offs[j, 1] - cy])
                     / FORMATION_SCALE)
        soc_dims.append(3)
        srow += 3
    if L.iT is not None:
        r = srow + np.arange(N * K1 * 4).reshape(N, K1, 4)
        soc_coo.add("epi_t", r[..., 0], L.iT, -1.0)
        soc_coo.add("epi_u", r[..., 1:], L.iU, -du)
        soc_b.append(np.zeros(N * K1 * 4))
        soc_dims += [4] * (N * K1)
        srow += N * K1 * 4
    soc_rows, soc_cols, soc_values = soc_coo.arrays()
    rows, cols_, values = coo.arrays()
    b = np.concatenate(b_parts)
    # constant right-hand sides
    b[b_slices["init"]] = (p.s0 / ds).ravel()
    lim = s.limits
    b[b_slices["u_hi"]] = np.broadcast_to(np.asarray(lim.u_max) / du, (N, K1, 3)).ravel()
    b[b_slices["u_lo"]] = -np.broadcast_to(np.asarray(lim.u_min) / du, (N, K1, 3)).ravel()
    b[b_slices["term"]] = _terminal_rhs(p, ds).ravel()
    if o.midpoint_speed:
        # the first interval starts from the given state: never ask more of it than where it is
        hi = np.broadcast_to(p.state_hi[..., 3], (N, K)).copy()
        lo = np.broadcast_to(p.state_lo[..., 3], (N, K)).copy()
        hi[:, 0] = np.maximum(hi[:, 0], p.s0[:, 3])
        lo[:, 0] = np.minimum(lo[:, 0], p.s0[:, 3])
        b[b_slices["v_mid_hi"]] = (hi / ds[3]).ravel()
        b[b_slices["v_mid_lo"]] = (-lo / ds[3]).ravel()
    # objective
    q = np.zeros(L.nz)
    diag = np.zeros(L.nz)
    if L.iT is not None:
        q[L.iT.ravel()] = p.h
    else:
        diag[L.iU.ravel()] = np.broadcast_to(2.0 * p.h * du ** 2, (N, K1, 3)).ravel()
    if soft:
        q[L.iVp.ravel()] = o.defect_weight
        q[L.iVm.ravel()] = o.defect_weight
        q[L.iEo.ravel()] = o.avoid_weight
        q[L.iEp.ravel()] = o.avoid_weight
        if L.iEe is not None:
            q[L.iEe.ravel()] = o.energy_weight
    return StaticProgram(
        rows=rows, cols=cols_, values=values, slices=coo.slices, b=b, b_slices=b_slices,
        n_zero=n_zero, n_static_nonneg=n_static_nonneg, soc_rows=soc_rows, soc_cols=soc_cols,
        soc_values=soc_values, soc_b=np.concatenate(soc_b) if soc_b else np.zeros(0),
        soc_dims=soc_dims, P=sp.diags(diag, format="csc"), q=q, nz=L.nz)


def _terminal_rhs(p: ProblemData, ds: np.ndarray) -> np.ndarray:
    offs = p.scenario.formation.offsets
    rhs = np.zeros((p.N, 6))
    for i, j in enumerate(p.points):
        rhs[i, 0] = offs[j, 0] / ds[0]
        rhs[i, 1] = offs[j, 1] / ds[1]
    rhs[:, 2:] = p.terminal_targets / ds[2:]
    return rhs


def linearize_dynamics(problem: ProblemData, options: TranscriptionOptions, nom: Nominal
                       ) -> tuple[np.ndarray, ...]:
    """(M0, M1, N0, N1, d) per interval: defect ~ d + M0 ds_k + M1 ds_k1 + N0 du_k + N1 du_k1."""
    S, U = nom.states, nom.controls
    if options.discretization == "trapezoid":
        return dynamics.trapezoid_linearization(S[:, :-1], S[:, 1:], U[:, :-1], U[:, 1:],
                                                problem.h, problem.wind)
    x1, P, Qm, Qp = dynamics.foh_flow(S[:, :-1], U[:, :-1], U[:, 1:], problem.h,
                                      options.substeps, problem.wind)
    eye = np.broadcast_to(np.eye(6), P.shape)
    return -P, eye, -Qm, -Qp, S[:, 1:] - x1


def assemble(static: StaticProgram, problem: ProblemData, layout: VariableLayout,
             options: TranscriptionOptions, nom: Nominal, trust: np.ndarray, active: ActiveSet,
             clearance: Clearance, owner: int = 0, keep: ActiveSet | None = None
             ) -> ConicProgram:
    """The convex subproblem around `nom` with trust region `trust` (6,), the avoidance rows of
    `active` and the margins of `clearance`. `owner` tells programs of different transcriptions
    apart in the sparsity pattern. `keep` (a superset of `active`) lays out rows for more
    entries: those not in `active` get zero coefficients and a right-hand side of 1 (0 <= 1), so
    the program is the same while its sparsity stays that of `keep`. With the position trust
    radius below `options.prox_below`, the objective adds
    (prox_weight / 2) sum ((s - s_bar) / trust)^2 over the states of nodes 1..K."""
    p, L = problem, layout
    ds, du = L.ds, L.du
    vals = static.values.copy()
    b = static.b.copy()
    sl, bs = static.slices, static.b_slices
    S, U = nom.states, nom.controls
    M0, M1, N0, N1, d = linearize_dynamics(p, options, nom)
    # rows scaled by 1 / ds[c], columns by ds (states) and du (controls)
    si, sj = np.nonzero(STATE_MASK)
    ui, uj = np.nonzero(CONTROL_MASK)
    vals[sl["dyn_s0"]] = (M0[..., si, sj] * ds[sj] / ds[si]).ravel()
    vals[sl["dyn_s1"]] = (M1[..., si, sj] * ds[sj] / ds[si]).ravel()
    vals[sl["dyn_u0"]] = (N0[..., ui, uj] * du[uj] / ds[ui]).ravel()
    vals[sl["dyn_u1"]] = (N1[..., ui, uj] * du[uj] / ds[ui]).ravel()
    lin = (np.einsum("nkij,nkj->nki", M0, S[:, :-1]) + np.einsum("nkij,nkj->nki", M1, S[:, 1:])
           + np.einsum("nkij,nkj->nki", N0, U[:, :-1]) + np.einsum("nkij,nkj->nki", N1, U[:, 1:]))
    b[bs["dyn"]] = ((lin - d) / ds).ravel()
    # trust region within the state bounds (nodes 1..K)
    state_lo, state_hi = p.state_lo, p.state_hi
    if clearance.bound_repair is not None:  # margins the fine grid asked for between the nodes
        state_lo = state_lo + clearance.bound_repair[:, 1:, :, 0]
        state_hi = state_hi - clearance.bound_repair[:, 1:, :, 1]
    hi = np.minimum(state_hi, S[:, 1:] + trust)
    lo = np.maximum(state_lo, S[:, 1:] - trust)
    lo = np.minimum(lo, hi)  # a nominal outside the bounds: the bound wins
    b[bs["s_hi"]] = (hi / ds).ravel()
    b[bs["s_lo"]] = (-lo / ds).ravel()
    if p.energy is not None:
        _energy_rows(static, p, layout, S, U, clearance, vals, b)
    # avoidance rows (phase 2), appended to the nonnegative block
    arows, acols, avals, ab = [], [], [], []
    base = static.static_rows
    obs_act, pair_act = (active if keep is None else keep)
    obs_on = _member(obs_act, active.obstacles, (p.K1, max(p.n_obs, 1)))
    pair_on = _member(pair_act, active.pairs, (p.K1,))
    if len(obs_act):
        i, k, o = obs_act.T
        pos = S[i, k, :2]
        delta = pos - p.obs_center[o]
        dist = np.linalg.norm(delta, axis=-1)
        n = delta / np.maximum(dist, 1e-9)[:, None]
        need = p.obs_radius[o] + clearance.obstacle[i, k, o]
        # n . p >= need - |delta| + n . p_bar   ->   -n . p (- e) <= -(...)
        rhs = need - dist + np.einsum("mc,mc->m", n, pos)
        r = base + np.arange(len(obs_act))
        arows += [r, r]
        acols += [L.iS[i, k, 0], L.iS[i, k, 1]]
        avals += [-n[:, 0] * ds[0] * obs_on, -n[:, 1] * ds[1] * obs_on]
        if L.iEo is not None:
            arows.append(r)
            acols.append(L.iEo[i, k - 1, o])
            avals.append(-AVOID_SLACK_SCALE * obs_on)
        ab.append(np.where(obs_on > 0, -rhs, 1.0))
        base += len(obs_act)
    if len(pair_act):
        pi, k = pair_act.T
        i, j = p.pairs[pi, 0], p.pairs[pi, 1]
        rel = S[i, k, :3] - S[j, k, :3]
        dist = np.linalg.norm(rel, axis=-1)
        n = rel / np.maximum(dist, 1e-9)[:, None]
        need = p.pair_need[pi] + clearance.pair[pi, k]
        if options.end_direction_nodes > 0:
            # near the rendezvous, where the nominal's half-space would cut off flying there in
            # formation (the pair at its formation offset), along the formation's direction
            # instead: any unit vector gives a conservative half-space, and this one keeps the
            # formation's own relative position whenever the formation's distance covers what
            # the node asks (the planned separation plus its margins)
            end = p.pair_end_dir[pi]
            along = np.einsum("mc,mc->m", n, end)
            late = ((k > p.K - 1 - options.end_direction_nodes)
                    & (along > options.end_direction_cos)
                    & (along * p.pair_end_dist[pi] < need))
            n = np.where(late[:, None], end, n)
        r = base + np.arange(len(pair_act))
        for c in range(3):
            arows += [r, r]
            acols += [L.iS[i, k, c], L.iS[j, k, c]]
            avals += [-n[:, c] * ds[c] * pair_on, n[:, c] * ds[c] * pair_on]
        if L.iEp is not None:
            arows.append(r)
            acols.append(L.iEp[pi, k - 1])
            avals.append(-AVOID_SLACK_SCALE * pair_on)
        ab.append(np.where(pair_on > 0, -need, 1.0))
        base += len(pair_act)
    n_avoid = base - static.static_rows
    A = sp.csc_matrix((np.concatenate([vals, *avals, static.soc_values]),
                       (np.concatenate([static.rows, *arows, static.soc_rows + base]),
                        np.concatenate([static.cols, *acols, static.soc_cols]))),
                      shape=(base + len(static.soc_b), static.nz))
    bb = np.concatenate([b, *ab, static.soc_b])
    P, q = static.P, static.q
    prox = options.prox_weight > 0.0 and trust[0] < options.prox_below
    if prox:
        cols = L.iS[:, 1:, :].reshape(-1, 6)
        w = np.broadcast_to(options.prox_weight * (ds / np.maximum(trust, 1e-12)) ** 2,
                            cols.shape)
        diag = P.diagonal().copy()
        diag[cols.ravel()] += w.ravel()
        P = sp.diags(diag, format="csc")
        q = q.copy()
        q[cols.ravel()] -= w.ravel() * (S[:, 1:] / ds).reshape(-1, 6).ravel()
    return ConicProgram(P=P, q=q, A=A, b=bb, zero=static.n_zero,
                        nonneg=static.n_static_nonneg + n_avoid, soc=static.soc_dims,
                        pattern=(owner, prox, *(active if keep is None else keep).key()),
                        active_rows=active.counts)


def _member(rows: np.ndarray, of: np.ndarray, dims: tuple[int, ...]) -> np.ndarray:
    """1.0 where an entry of `rows` is one of `of`, else 0.0 (entries are small integer rows)."""
    if not len(rows):
        return np.zeros(0)
    weights = np.cumprod((1,) + dims[::-1])[::-1][-rows.shape[1]:]
    code = rows @ weights
    return np.isin(code, of @ weights if len(of) else np.zeros(0, dtype=np.int64)).astype(float)


def _energy_rows(static: StaticProgram, p: ProblemData, layout: VariableLayout, S: np.ndarray,
                 U: np.ndarray, clearance: Clearance, vals: np.ndarray, b: np.ndarray) -> None:
    ds, du = layout.ds, layout.du
    sl, bs = static.slices, static.b_slices
    gam, V, u2 = S[..., 5], S[..., 3], U[..., 1]
    a2 = np.abs(u2)
    sgn = np.where(u2 >= 0.0, 1.0, -1.0)
    gcos = G * np.cos(gam)
    c0 = G * np.sin(gam) - gcos * gam  # g sin(gamma) + u1 ~ gcos * gamma + u1 + c0
    assert p.energy is not None
    emin, emax = p.energy.bounds(V, a2)
    emin = emin + clearance.energy
    emax = emax - clearance.energy
    for side, bound, which in (("hi", emax, "max"), ("lo", emin, "min")):
        dv, da = p.energy.gradients(V, a2, which)
        e0 = bound - dv * V - da * a2  # bound ~ dv V + da sgn u2 + e0
        sign = 1.0 if side == "hi" else -1.0
        # hi:  gcos g + u1 - dv V - da sgn u2 (- e) <= e0 - c0
        # lo: -gcos g - u1 + dv V + da sgn u2 (- e) <= c0 - e0
        vals[sl[f"en_{side}_g"]] = (sign * gcos * ds[5]).ravel()
        vals[sl[f"en_{side}_u1"]] = np.full(gam.size, sign * du[0])
        vals[sl[f"en_{side}_v"]] = (-sign * dv * ds[3]).ravel()
        vals[sl[f"en_{side}_u2"]] = (-sign * da * sgn * du[1]).ravel()
        b[bs[f"en_{side}"]] = (sign * (e0 - c0)).ravel()
