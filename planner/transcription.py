"""The transcription of P5 and its convex subproblem P6, as a conic program.

`Transcription` owns the program: the variable layout (scaled states, controls, the formation's
free location, the objective's epigraph variables and, in the soft form, the slacks), the
constant rows (initial states (18), control bounds (19), formation terminal equalities (23),
rendezvous zone (24)) built once, and the rows whose numbers change each SCP iteration
(linearized dynamics (29), trust region (33) within the state bounds (20), obstacle half-spaces
(30), separation half-spaces (31), energy-rate bounds). Solvers are plugged in elsewhere
(`rendezvous.planner.solvers`); this module knows nothing about them.

Two forms of the same subproblem:
- hard (default): the linearized constraints hold exactly; a small, fast program.
- soft: the paper's penalized form: a virtual control (slack) on the linearized dynamics and
  slacks on the avoidance and energy rows, L1-penalized, so the subproblem is never infeasible.
  The SCP falls back to it when a hard subproblem is infeasible.
Avoidance rows are kept only where the trust region lets a constraint become active (a pair
closer than R + 2 x the position trust radius, a node closer to an obstacle than its radius plus
the trust radius), which keeps far-apart UAVs decoupled in the factorization. The static rows keep
one sparsity pattern for the whole run; only the avoidance rows change it.

Conic form (Clarabel's): minimize 1/2 z'Pz + q'z subject to A z + s = b, s in K, with K the
product of a zero cone, a nonnegative cone and second-order cones, in that order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from rendezvous.planner import dynamics
from rendezvous.planner.scenario import G, Scenario
from rendezvous.planner.separation import required_separation

OBJECTIVES = ("l2", "energy")
# Scale of each state component (x, y, h, V, chi, gamma): the solver sees O(1) numbers.
STATE_SCALE = np.array([1000.0, 1000.0, 100.0, 10.0, 1.0, 0.1])
FORMATION_SCALE = 1000.0
AVOID_SLACK_SCALE = 10.0  # m per unit of obstacle / separation slack (soft form)
ENERGY_SLACK_SCALE = 0.1  # m/s^2 per unit of energy-rate slack (soft form)
ENERGY_KINK_MARGIN = 0.01  # m/s^2 kept inside the energy-rate band at every node


@dataclass(frozen=True)
class TranscriptionOptions:
    objective: str = "l2"  # "l2": sum ||u|| h (SOCP), "energy": sum ||u||^2 h (QP)
    discretization: str = "foh"  # "foh" (exact, first-order hold) or "trapezoid" (the paper's)
    substeps: int = 4  # RK4 steps per interval for "foh"
    soft: bool = False  # the penalized form with slacks (never infeasible)
    defect_weight: float = 1e4  # penalty per scaled unit of virtual control
    avoid_weight: float = 1e3  # penalty per unit of avoidance slack (AVOID_SLACK_SCALE metres)
    energy_weight: float = 1e3  # penalty per unit of energy slack
    active_set: bool = True  # avoidance rows only where the trust region can make them active
    active_reach_cap: float = 300.0  # m: rows farther than this from binding wait for the next step
    margin_freeze_trust: float = 25.0  # m: below this position trust the chord margins stay fixed
    zone_polygon: int = 0  # 0: the zone as second-order cones; M > 2: an inscribed M-gon (for QPs)


@dataclass(frozen=True)
class Avoid:
    """Which avoidance constraints a subproblem includes."""

    obstacles: bool = True
    separation: bool = True


ALL_AVOIDANCE = Avoid(True, True)
NO_AVOIDANCE = Avoid(False, False)


@dataclass
class Clearance:
    """Clearance asked of each node beyond the obstacle radius / the pair's separation: the
    chord margins (the path's dip between nodes, from the nominal) plus what the fine-grid
    repair added. Shared by the hard and soft forms of one transcription."""

    obstacle_repair: np.ndarray  # (N, K+1, O)
    pair_repair: np.ndarray  # (P, K+1)
    obstacle_chord: np.ndarray
    pair_chord: np.ndarray
    energy_repair: np.ndarray  # (N, K+1) m/s^2 taken off both ends of the energy-rate band
    energy_chord: np.ndarray  # (N, K+1) the same, for how g sin(gamma) bends between nodes
    chord_set: bool = False

    @classmethod
    def zeros(cls, n: int, k1: int, n_obs: int, n_pairs: int) -> Clearance:
        return cls(np.zeros((n, k1, n_obs)), np.zeros((n_pairs, k1)), np.zeros((n, k1, n_obs)),
                   np.zeros((n_pairs, k1)), np.zeros((n, k1)), np.zeros((n, k1)))

    @property
    def energy(self) -> np.ndarray:
        return self.energy_repair + self.energy_chord

    @property
    def obstacle(self) -> np.ndarray:
        return self.obstacle_repair + self.obstacle_chord

    @property
    def pair(self) -> np.ndarray:
        return self.pair_repair + self.pair_chord


@dataclass
class Nominal:
    """A trajectory of every UAV: states (N, K+1, 6), controls (N, K+1, 3), formation (2,)."""

    states: np.ndarray
    controls: np.ndarray
    formation: np.ndarray

    def copy(self) -> Nominal:
        return Nominal(self.states.copy(), self.controls.copy(), self.formation.copy())


@dataclass
class ConicProgram:
    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    b: np.ndarray
    zero: int  # rows in the zero cone
    nonneg: int  # rows in the nonnegative cone
    soc: list[int]  # dimensions of the second-order cones, in order
    pattern: tuple  # equal patterns: equal sparsity of P and A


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


class Transcription:
    """P5/P6 for one scenario and one assignment (points[i] = 0-based point of UAV i)."""

    def __init__(self, scenario: Scenario, points: tuple[int, ...],
                 options: TranscriptionOptions | None = None,
                 course_turns: np.ndarray | None = None) -> None:
        self.scenario = scenario
        self.points = tuple(points)
        self.options = options or TranscriptionOptions()
        if self.options.objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {OBJECTIVES}")
        if self.options.discretization not in dynamics.DISCRETIZATIONS:
            raise ValueError(f"discretization must be one of {dynamics.DISCRETIZATIONS}")
        s = scenario
        self.N, self.K = s.n, s.intervals
        self.K1 = self.K + 1
        self.h = s.step
        self.t = np.linspace(0.0, s.rendezvous_time, self.K1)
        self.wind = np.array(s.wind, dtype=float) if any(s.wind) else None
        self.s0 = np.array([u.state for u in s.uavs])
        self.pairs = np.array([(i, j) for i in range(self.N) for j in range(i + 1, self.N)],
                              dtype=np.int64).reshape(-1, 2)
        sep = required_separation(s, self.points)
        self.pair_need = sep[self.pairs[:, 0], self.pairs[:, 1]]  # (P,) planned separation
        self.obs_center = np.array([o.center for o in s.obstacles], dtype=float).reshape(-1, 2)
        # every obstacle grows by the scenario's tracking margin
        self.obs_radius = np.array([o.radius for o in s.obstacles], dtype=float) \
            + s.limits.obstacle_margin
        self.n_obs = len(self.obs_radius)
        self.energy = s.limits.energy_rate
        self.du = np.maximum(np.abs(s.limits.u_min), np.abs(s.limits.u_max))
        self.ds = STATE_SCALE
        # extra clearance required at each node, raised by the fine-grid repair where needed
        self.clearance = Clearance.zeros(self.N, self.K1, self.n_obs, len(self.pairs))
        self.course_turns = (np.zeros(self.N) if course_turns is None
                             else np.asarray(course_turns, dtype=float))
        lim = s.limits
        lo_v, hi_v = lim.planning_speed
        self.state_lo = np.array([lim.x[0], lim.y[0], lim.altitude[0], lo_v, -np.inf,
                                  lim.flight_path_angle[0]])
        self.state_hi = np.array([lim.x[1], lim.y[1], lim.altitude[1], hi_v, np.inf,
                                  lim.flight_path_angle[1]])
        self._layout()
        self._build_static()

    # -- layout ---------------------------------------------------------------------------------
    def _layout(self) -> None:
        N, K, K1 = self.N, self.K, self.K1
        soft = self.options.soft
        n = 0

        def take(count: int, shape: tuple[int, ...]) -> np.ndarray:
            nonlocal n
            idx = n + np.arange(count).reshape(shape)
            n += count
            return idx

        self.iS = take(N * K1 * 6, (N, K1, 6))
        self.iU = take(N * K1 * 3, (N, K1, 3))
        self.iF = take(2, (2,))
        self.iT = take(N * K1, (N, K1)) if self.options.objective == "l2" else None
        self.iVp = take(N * K * 6, (N, K, 6)) if soft else None
        self.iVm = take(N * K * 6, (N, K, 6)) if soft else None
        self.iEo = take(N * K * self.n_obs, (N, K, self.n_obs)) if soft else None
        self.iEp = take(len(self.pairs) * K, (len(self.pairs), K)) if soft else None
        self.iEe = take(N * K1 * 2, (N, K1, 2)) if soft and self.energy is not None else None
        self.nz = n

    @property
    def terminal_targets(self) -> np.ndarray:
        """Terminal (h, V, chi, gamma) of each UAV (N, 4), chi at its multiple of 2 pi."""
        s = self.scenario
        out = np.zeros((self.N, 4))
        for i, j in enumerate(self.points):
            out[i] = (s.final.altitude + s.formation.offsets[j, 2], s.final.speed,
                      s.final.course + 2.0 * np.pi * self.course_turns[i], s.final.flight_path_angle)
        return out

    # -- constant structure ---------------------------------------------------------------------
    def _build_static(self) -> None:
        N, K, K1, ds, du = self.N, self.K, self.K1, self.ds, self.du
        s = self.scenario
        o = self.options
        soft = o.soft
        coo = _Coo()
        b_parts: list[np.ndarray] = []
        self.b_slices: dict[str, slice] = {}
        row = 0

        def rows_block(name: str, count: int) -> np.ndarray:
            nonlocal row
            r = row + np.arange(count)
            self.b_slices[name] = slice(row, row + count)
            b_parts.append(np.zeros(count))
            row += count
            return r

        # ---- zero cone
        r = rows_block("init", N * 6).reshape(N, 6)
        coo.add("init", r, self.iS[:, 0, :], 1.0)
        r = rows_block("dyn", N * K * 6).reshape(N, K, 6)
        # each dynamics row (i, k, c) touches s_k, s_{k+1}, u_k, u_{k+1} where the Jacobians can
        # be nonzero (the structure of Eq. 6), and the virtual control in the soft form
        rr = r[..., None]
        for name, cols, mask in (("dyn_s0", self.iS[:, :-1], _STATE_MASK),
                                 ("dyn_s1", self.iS[:, 1:], _STATE_MASK),
                                 ("dyn_u0", self.iU[:, :-1], _CONTROL_MASK),
                                 ("dyn_u1", self.iU[:, 1:], _CONTROL_MASK)):
            ci, cj = np.nonzero(mask)
            coo.add(name, rr[:, :, ci, 0], cols[:, :, cj], 0.0)
        self.dyn_masks = {name: np.nonzero(m) for name, m in
                          (("s", _STATE_MASK), ("u", _CONTROL_MASK))}
        if soft:
            coo.add("dyn_vp", r, self.iVp, -1.0)
            coo.add("dyn_vm", r, self.iVm, 1.0)
        r = rows_block("term", N * 6).reshape(N, 6)
        coo.add("term_s", r, self.iS[:, K, :], 1.0)
        coo.add("term_f", r[:, :2], np.broadcast_to(self.iF, (N, 2)), -FORMATION_SCALE / ds[:2])
        self.n_zero = row
        # ---- nonnegative cone (A z <= b)
        r = rows_block("s_hi", N * K * 6).reshape(N, K, 6)
        coo.add("s_hi", r, self.iS[:, 1:, :], 1.0)
        r = rows_block("s_lo", N * K * 6).reshape(N, K, 6)
        coo.add("s_lo", r, self.iS[:, 1:, :], -1.0)
        r = rows_block("u_hi", N * K1 * 3).reshape(N, K1, 3)
        coo.add("u_hi", r, self.iU, 1.0)
        r = rows_block("u_lo", N * K1 * 3).reshape(N, K1, 3)
        coo.add("u_lo", r, self.iU, -1.0)
        if soft:
            cols = [self.iVp.ravel(), self.iVm.ravel(), self.iEo.ravel(), self.iEp.ravel()]
            if self.iEe is not None:
                cols.append(self.iEe.ravel())
            allc = np.concatenate(cols)
            coo.add("slack_pos", rows_block("slack_pos", len(allc)), allc, -1.0)
        if self.energy is not None:
            for k, side in enumerate(("hi", "lo")):
                r = rows_block(f"en_{side}", N * K1).reshape(N, K1)
                coo.add(f"en_{side}_g", r, self.iS[:, :, 5], 0.0)
                coo.add(f"en_{side}_v", r, self.iS[:, :, 3], 0.0)
                coo.add(f"en_{side}_u1", r, self.iU[:, :, 0], 0.0)
                coo.add(f"en_{side}_u2", r, self.iU[:, :, 1], 0.0)
                if self.iEe is not None:
                    coo.add(f"en_{side}_e", r, self.iEe[:, :, k], -ENERGY_SLACK_SCALE)
        if o.zone_polygon:
            # the zone as an inscribed regular polygon: a_m . (X + d_j - c) <= r cos(pi / M)
            m = int(o.zone_polygon)
            ang = 2.0 * np.pi * np.arange(m) / m
            a = np.column_stack([np.cos(ang), np.sin(ang)])
            cx, cy = s.zone.center
            offs = s.formation.offsets
            r = rows_block("zone_poly", N * m).reshape(N, m)
            coo.add("zone_poly", r[..., None], np.broadcast_to(self.iF, (N, m, 2)),
                    np.broadcast_to(a * FORMATION_SCALE, (N, m, 2)))
            rhs = s.zone.radius * np.cos(np.pi / m) - (offs[:, None, 0] - cx) * a[None, :, 0] \
                - (offs[:, None, 1] - cy) * a[None, :, 1]
            b_parts[-1][:] = rhs.ravel()
        self.n_static_nonneg = row - self.n_zero
        self.static_rows = row
        self.coo = coo
        # ---- second-order cones, indexed from 0; shifted past the avoidance rows at assembly
        soc_coo = _Coo()
        soc_b: list[np.ndarray] = []
        soc_dims: list[int] = []
        srow = 0
        cx, cy = s.zone.center
        offs = s.formation.offsets
        for j in range(N if not o.zone_polygon else 0):
            soc_coo.add(f"zone{j}", srow + np.arange(1, 3), self.iF, -1.0)
            soc_b.append(np.array([s.zone.radius, offs[j, 0] - cx, offs[j, 1] - cy])
                         / FORMATION_SCALE)
            soc_dims.append(3)
            srow += 3
        if self.iT is not None:
            r = srow + np.arange(N * K1 * 4).reshape(N, K1, 4)
            soc_coo.add("epi_t", r[..., 0], self.iT, -1.0)
            soc_coo.add("epi_u", r[..., 1:], self.iU, -self.du)
            soc_b.append(np.zeros(N * K1 * 4))
            soc_dims += [4] * (N * K1)
            srow += N * K1 * 4
        self.soc_coo = soc_coo
        self.soc_b = np.concatenate(soc_b) if soc_b else np.zeros(0)
        self.soc_dims = soc_dims
        self.soc_arrays = soc_coo.arrays()
        self.static_arrays = list(coo.arrays())
        self.b = np.concatenate(b_parts)
        # constant right-hand sides
        bs = self.b_slices
        self.b[bs["init"]] = (self.s0 / ds).ravel()
        lim = s.limits
        self.b[bs["u_hi"]] = np.broadcast_to(np.asarray(lim.u_max) / du, (N, K1, 3)).ravel()
        self.b[bs["u_lo"]] = -np.broadcast_to(np.asarray(lim.u_min) / du, (N, K1, 3)).ravel()
        self._set_terminal_rhs()
        # objective
        self.q = np.zeros(self.nz)
        diag = np.zeros(self.nz)
        if self.iT is not None:
            self.q[self.iT.ravel()] = self.h
        else:
            diag[self.iU.ravel()] = np.broadcast_to(2.0 * self.h * self.du ** 2, (N, K1, 3)).ravel()
        if soft:
            self.q[self.iVp.ravel()] = o.defect_weight
            self.q[self.iVm.ravel()] = o.defect_weight
            self.q[self.iEo.ravel()] = o.avoid_weight
            self.q[self.iEp.ravel()] = o.avoid_weight
            if self.iEe is not None:
                self.q[self.iEe.ravel()] = o.energy_weight
        self.P = sp.diags(diag, format="csc")

    def _set_terminal_rhs(self) -> None:
        s, ds = self.scenario, self.ds
        rhs = np.zeros((self.N, 6))
        offs = s.formation.offsets
        for i, j in enumerate(self.points):
            rhs[i, 0] = offs[j, 0] / ds[0]
            rhs[i, 1] = offs[j, 1] / ds[1]
        rhs[:, 2:] = self.terminal_targets / ds[2:]
        self.b[self.b_slices["term"]] = rhs.ravel()

    # -- per-iteration numbers ------------------------------------------------------------------
    def linearize_dynamics(self, nom: Nominal) -> tuple[np.ndarray, ...]:
        """(M0, M1, N0, N1, d) per interval: defect ~ d + M0 ds_k + M1 ds_k1 + N0 du_k + N1 du_k1."""
        S, U = nom.states, nom.controls
        if self.options.discretization == "trapezoid":
            return dynamics.trapezoid_linearization(S[:, :-1], S[:, 1:], U[:, :-1], U[:, 1:],
                                                    self.h, self.wind)
        x1, P, Qm, Qp = dynamics.foh_flow(S[:, :-1], U[:, :-1], U[:, 1:], self.h,
                                          self.options.substeps, self.wind)
        eye = np.broadcast_to(np.eye(6), P.shape)
        return -P, eye, -Qm, -Qp, S[:, 1:] - x1

    def defects(self, S: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Nonlinear dynamics defects (N, K, 6) in SI units."""
        if self.options.discretization == "trapezoid":
            return dynamics.trapezoid_defect(S[:, :-1], S[:, 1:], U[:, :-1], U[:, 1:], self.h,
                                             self.wind)
        x1 = dynamics.foh_flow(S[:, :-1], U[:, :-1], U[:, 1:], self.h, self.options.substeps,
                               self.wind, sensitivities=False)[0]
        return S[:, 1:] - x1

    def chord_margins(self, nom: Nominal) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Extra clearance (N, K+1, O) and (P, K+1) for how the path may dip between nodes.

        Two nodes at distance r from a centre are joined by a path that, if straight, dips
        c^2 / (8 r) closer (c the distance flown in one interval; for a pair, the relative
        displacement), and an acceleration a bends it by up to a h^2 / 8 more. Computed from the
        nominal's speeds and controls at both ends of each interval, ahead of the fine check.
        The energy rate g sin(gamma) + u1 bends between nodes as gamma does:
        g (|du3| / (h V) + |u1 u3| / V^2) h^2 / 8.
        """
        S, U = nom.states, nom.controls
        vel = _ground_velocity(S, self.wind)  # (N, K+1, 3)

        def both_sides(a: np.ndarray) -> np.ndarray:  # the larger of the two adjacent intervals
            nxt = np.concatenate([a[..., 1:], a[..., -1:]], axis=-1)
            prv = np.concatenate([a[..., :1], a[..., :-1]], axis=-1)
            return np.maximum(a, np.maximum(nxt, prv))

        bend = both_sides(np.linalg.norm(U, axis=-1)) * self.h ** 2 / 8.0  # (N, K+1)
        obs = np.zeros((self.N, self.K1, self.n_obs))
        if self.n_obs:
            chord = both_sides(np.linalg.norm(vel[..., :2], axis=-1) * self.h)
            obs = chord[..., None] ** 2 / (8.0 * self.obs_radius) + bend[..., None]
        pairs = np.zeros((len(self.pairs), self.K1))
        if len(self.pairs):
            i, j = self.pairs[:, 0], self.pairs[:, 1]
            rel = both_sides(np.linalg.norm(vel[i] - vel[j], axis=-1) * self.h)
            pairs = rel ** 2 / (8.0 * self.pair_need[:, None]) + bend[i] + bend[j]
            pairs[:, -1] = 0.0  # at the rendezvous the formation itself sets the distance
        energy = np.zeros((self.N, self.K1))
        if self.energy is not None:
            V = S[..., 3]
            du3 = np.abs(np.diff(U[..., 2], axis=-1))
            curv = du3 / (self.h * V[:, :-1]) + np.abs(U[:, :-1, 0] * U[:, :-1, 2]) / V[:, :-1] ** 2
            # plus 0.01 m/s^2 for the table's own kinks in speed and turn rate between nodes
            dev = G * curv * self.h ** 2 / 8.0 + ENERGY_KINK_MARGIN  # (N, K) per interval
            energy[:, :-1] = dev
            energy[:, 1:] = np.maximum(energy[:, 1:], dev)
        return obs, pairs, energy

    def refresh_margins(self, nom: Nominal, trust: np.ndarray) -> None:
        """Chord margins from the nominal, before an iteration builds its subproblem and judges
        its step. They follow the nominal while steps are large, then stay fixed, so that the
        last iterations do not chase a target that moves with them."""
        c = self.clearance
        if trust[0] >= self.options.margin_freeze_trust or not c.chord_set:
            c.obstacle_chord, c.pair_chord, c.energy_chord = self.chord_margins(nom)
            c.chord_set = True

    def active_avoidance(self, nom: Nominal, trust: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Entries (i, k, o) and (pair, k) whose half-spaces the step can make active.

        A node moves at most the trust region's horizontal reach; a pair closes at most twice
        that. Both are capped at `active_reach_cap`: a far constraint that a large step does break
        shows in the nonlinear check of that step, and the next nominal then brings it in.
        """
        S = nom.states
        reach = float(np.hypot(trust[0], trust[1])) if self.options.active_set else np.inf
        obs_reach = min(reach, self.options.active_reach_cap) if self.options.active_set else np.inf
        pair_reach = (min(2.0 * reach, self.options.active_reach_cap) if self.options.active_set
                      else np.inf)
        obs = np.zeros((0, 3), dtype=np.int64)
        if self.n_obs:
            dist = np.linalg.norm(S[:, 1:, None, :2] - self.obs_center[None, None], axis=-1)
            need = self.obs_radius + self.clearance.obstacle[:, 1:]
            obs = np.argwhere(dist - need < obs_reach + 10.0)
            obs[:, 1] += 1  # node index
        pairs = np.zeros((0, 2), dtype=np.int64)
        if len(self.pairs):
            i, j = self.pairs[:, 0], self.pairs[:, 1]
            dist = np.linalg.norm(S[i, 1:, :3] - S[j, 1:, :3], axis=-1)
            need = self.pair_need[:, None] + self.clearance.pair[:, 1:]
            pairs = np.argwhere(dist - need < pair_reach + 10.0)
            pairs[:, 1] += 1
        return obs, pairs

    def program(self, nom: Nominal, trust: np.ndarray, avoid: Avoid) -> ConicProgram:
        """The convex subproblem around `nom` with trust region `trust` (6,) and the avoidance
        half-spaces that `avoid` switches on (with the margins of the last `refresh_margins`)."""
        ds, du = self.ds, self.du
        rows, cols, vals = self.static_arrays
        b = self.b
        sl, bs = self.coo.slices, self.b_slices
        S, U = nom.states, nom.controls
        M0, M1, N0, N1, d = self.linearize_dynamics(nom)
        # rows scaled by 1 / ds[c], columns by ds (states) and du (controls)
        si, sj = self.dyn_masks["s"]
        ui, uj = self.dyn_masks["u"]
        vals[sl["dyn_s0"]] = (M0[..., si, sj] * ds[sj] / ds[si]).ravel()
        vals[sl["dyn_s1"]] = (M1[..., si, sj] * ds[sj] / ds[si]).ravel()
        vals[sl["dyn_u0"]] = (N0[..., ui, uj] * du[uj] / ds[ui]).ravel()
        vals[sl["dyn_u1"]] = (N1[..., ui, uj] * du[uj] / ds[ui]).ravel()
        lin = (np.einsum("nkij,nkj->nki", M0, S[:, :-1]) + np.einsum("nkij,nkj->nki", M1, S[:, 1:])
               + np.einsum("nkij,nkj->nki", N0, U[:, :-1]) + np.einsum("nkij,nkj->nki", N1, U[:, 1:]))
        b[bs["dyn"]] = ((lin - d) / ds).ravel()
        # trust region within the state bounds (nodes 1..K)
        hi = np.minimum(self.state_hi, S[:, 1:] + trust)
        lo = np.maximum(self.state_lo, S[:, 1:] - trust)
        lo = np.minimum(lo, hi)  # a nominal outside the bounds: the bound wins
        b[bs["s_hi"]] = (hi / ds).ravel()
        b[bs["s_lo"]] = (-lo / ds).ravel()
        if self.energy is not None:
            self._energy_rows(S, U, vals, b)
        # avoidance rows (phase 2), appended to the nonnegative block
        arows, acols, avals, ab = [], [], [], []
        obs_act = pair_act = np.zeros((0, 3 if self.n_obs else 2), dtype=np.int64)
        base = self.static_rows
        if avoid.obstacles or avoid.separation:
            obs_act, pair_act = self.active_avoidance(nom, trust)
            if not avoid.obstacles:
                obs_act = obs_act[:0]
            if not avoid.separation:
                pair_act = pair_act[:0]
            if len(obs_act):
                i, k, o = obs_act.T
                p = S[i, k, :2]
                delta = p - self.obs_center[o]
                dist = np.linalg.norm(delta, axis=-1)
                n = delta / np.maximum(dist, 1e-9)[:, None]
                need = self.obs_radius[o] + self.clearance.obstacle[i, k, o]
                # n . p >= need - |delta| + n . p_bar   ->   -n . p (- e) <= -(...)
                rhs = need - dist + np.einsum("mc,mc->m", n, p)
                r = base + np.arange(len(obs_act))
                arows += [r, r]
                acols += [self.iS[i, k, 0], self.iS[i, k, 1]]
                avals += [-n[:, 0] * ds[0], -n[:, 1] * ds[1]]
                if self.iEo is not None:
                    arows.append(r)
                    acols.append(self.iEo[i, k - 1, o])
                    avals.append(np.full(len(r), -AVOID_SLACK_SCALE))
                ab.append(-rhs)
                base += len(obs_act)
            if len(pair_act):
                pi, k = pair_act.T
                i, j = self.pairs[pi, 0], self.pairs[pi, 1]
                rel = S[i, k, :3] - S[j, k, :3]
                dist = np.linalg.norm(rel, axis=-1)
                n = rel / np.maximum(dist, 1e-9)[:, None]
                need = self.pair_need[pi] + self.clearance.pair[pi, k]
                r = base + np.arange(len(pair_act))
                for c in range(3):
                    arows += [r, r]
                    acols += [self.iS[i, k, c], self.iS[j, k, c]]
                    avals += [-n[:, c] * ds[c], n[:, c] * ds[c]]
                if self.iEp is not None:
                    arows.append(r)
                    acols.append(self.iEp[pi, k - 1])
                    avals.append(np.full(len(r), -AVOID_SLACK_SCALE))
                ab.append(-need)
                base += len(pair_act)
        n_avoid = base - self.static_rows
        srows, scols, svals = self.soc_arrays
        A = sp.csc_matrix((np.concatenate([vals, *avals, svals]),
                           (np.concatenate([rows, *arows, srows + base]),
                            np.concatenate([cols, *acols, scols]))),
                          shape=(base + len(self.soc_b), self.nz))
        bb = np.concatenate([b, *ab, self.soc_b])
        pattern = (id(self), obs_act.tobytes(), pair_act.tobytes())
        self.last_active = (len(obs_act), len(pair_act))
        return ConicProgram(P=self.P, q=self.q, A=A, b=bb, zero=self.n_zero,
                            nonneg=self.n_static_nonneg + n_avoid, soc=self.soc_dims, pattern=pattern)

    def _energy_rows(self, S: np.ndarray, U: np.ndarray, vals: np.ndarray, b: np.ndarray) -> None:
        ds, du = self.ds, self.du
        sl, bs = self.coo.slices, self.b_slices
        gam, V, u2 = S[..., 5], S[..., 3], U[..., 1]
        a2 = np.abs(u2)
        sgn = np.where(u2 >= 0.0, 1.0, -1.0)
        gcos = G * np.cos(gam)
        c0 = G * np.sin(gam) - gcos * gam  # g sin(gamma) + u1 ~ gcos * gamma + u1 + c0
        assert self.energy is not None
        emin, emax = self.energy.bounds(V, a2)
        emin = emin + self.clearance.energy
        emax = emax - self.clearance.energy
        for side, bound, which in (("hi", emax, "max"), ("lo", emin, "min")):
            dv, da = self.energy.gradients(V, a2, which)
            e0 = bound - dv * V - da * a2  # bound ~ dv V + da sgn u2 + e0
            sign = 1.0 if side == "hi" else -1.0
            # hi:  gcos g + u1 - dv V - da sgn u2 (- e) <= e0 - c0
            # lo: -gcos g - u1 + dv V + da sgn u2 (- e) <= c0 - e0
            vals[sl[f"en_{side}_g"]] = (sign * gcos * ds[5]).ravel()
            vals[sl[f"en_{side}_u1"]] = np.full(gam.size, sign * du[0])
            vals[sl[f"en_{side}_v"]] = (-sign * dv * ds[3]).ravel()
            vals[sl[f"en_{side}_u2"]] = (-sign * da * sgn * du[1]).ravel()
            b[bs[f"en_{side}"]] = (sign * (e0 - c0)).ravel()

    def soft_twin(self) -> Transcription:
        """The soft form of this transcription, sharing its margins and terminal course turns."""
        if self.options.soft:
            return self
        from dataclasses import replace

        twin = Transcription(self.scenario, self.points, replace(self.options, soft=True),
                             self.course_turns)
        twin.clearance = self.clearance
        return twin

    # -- packing --------------------------------------------------------------------------------
    def unpack(self, z: np.ndarray) -> Nominal:
        return Nominal(states=z[self.iS] * self.ds, controls=z[self.iU] * self.du,
                       formation=z[self.iF] * FORMATION_SCALE)

    def slack_penalty(self, z: np.ndarray) -> float:
        """Weighted slack of a soft subproblem solution (0 in the hard form)."""
        if not self.options.soft:
            return 0.0
        o = self.options
        total = o.defect_weight * float(np.sum(np.abs(z[self.iVp])) + np.sum(np.abs(z[self.iVm])))
        total += o.avoid_weight * float(np.sum(np.abs(z[self.iEo])) + np.sum(np.abs(z[self.iEp])))
        if self.iEe is not None:
            total += o.energy_weight * float(np.sum(np.abs(z[self.iEe])))
        return total

    # -- nonlinear evaluation -------------------------------------------------------------------
    def control_cost(self, U: np.ndarray) -> float:
        if self.options.objective == "l2":
            return float(np.sum(np.linalg.norm(U, axis=-1)) * self.h)
        return float(np.sum(U * U) * self.h)

    def violations(self, nom: Nominal, avoid: Avoid) -> dict[str, np.ndarray]:
        """Nonlinear constraint violations at the nodes (>= 0, SI units)."""
        S, U = nom.states, nom.controls
        out: dict[str, np.ndarray] = {"defect": np.abs(self.defects(S, U))}
        out["state"] = np.maximum(0.0, np.maximum(S[:, 1:] - self.state_hi, self.state_lo - S[:, 1:]))
        lim = self.scenario.limits
        out["control"] = np.maximum(0.0, np.maximum(U - lim.u_max, lim.u_min - U))
        if avoid.obstacles:
            out["obstacle"] = self.obstacle_violation(S)
        if avoid.separation:
            out["separation"] = self.separation_violation(S)
        if self.energy is not None:
            out["energy"] = self.energy_violation(S, U)
        return out

    def obstacle_violation(self, S: np.ndarray) -> np.ndarray:
        if not self.n_obs:
            return np.zeros((self.N, self.K, 0))
        dist = np.linalg.norm(S[:, 1:, None, :2] - self.obs_center[None, None], axis=-1)
        need = self.obs_radius + self.clearance.obstacle[:, 1:]
        return np.maximum(0.0, need - dist)

    def separation_violation(self, S: np.ndarray) -> np.ndarray:
        if not len(self.pairs):
            return np.zeros((0, self.K))
        i, j = self.pairs[:, 0], self.pairs[:, 1]
        dist = np.linalg.norm(S[i, 1:, :3] - S[j, 1:, :3], axis=-1)
        need = self.pair_need[:, None] + self.clearance.pair[:, 1:]
        return np.maximum(0.0, need - dist)

    def energy_violation(self, S: np.ndarray, U: np.ndarray) -> np.ndarray:
        assert self.energy is not None
        c = G * np.sin(S[..., 5]) + U[..., 0]
        emin, emax = self.energy.bounds(S[..., 3], np.abs(U[..., 1]))
        m = self.clearance.energy
        return np.maximum(0.0, np.maximum(c - (emax - m), (emin + m) - c))

    def merit(self, nom: Nominal, avoid: Avoid, v: dict[str, np.ndarray] | None = None) -> float:
        """Nonlinear penalized cost: objective plus the defects and violations weighted like
        the soft form's slacks, so that it compares with `linear_merit`. `v`: the nominal's
        `violations`, when already at hand."""
        o = self.options
        v = self.violations(nom, avoid) if v is None else v
        total = self.control_cost(nom.controls)
        total += o.defect_weight * float(np.sum(v["defect"] / self.ds))
        for key in ("obstacle", "separation"):
            if key in v:
                total += o.avoid_weight * float(np.sum(v[key])) / AVOID_SLACK_SCALE
        if "energy" in v:
            total += o.energy_weight * float(np.sum(v["energy"])) / ENERGY_SLACK_SCALE
        return total

    def linear_merit(self, z: np.ndarray) -> float:
        """The subproblem's model of `merit` at its solution z."""
        return self.control_cost(self.unpack(z).controls) + self.slack_penalty(z)


def _ground_velocity(S: np.ndarray, wind: np.ndarray | None) -> np.ndarray:
    V, chi, gam = S[..., 3], S[..., 4], S[..., 5]
    v = np.stack([V * np.cos(gam) * np.cos(chi), V * np.cos(gam) * np.sin(chi), V * np.sin(gam)],
                 axis=-1)
    if wind is not None:
        v[..., 0] += wind[0]
        v[..., 1] += wind[1]
    return v


# Where the Jacobians of the flow (or of the trapezoid defect) can be nonzero, by Eq. (6):
# x, y depend on (x | y), V, chi, gamma; h on h, V, gamma; V on V; chi on V, chi, gamma;
# gamma on V, gamma (through the controls' 1/V); and on the controls accordingly.
_STATE_MASK = np.array([
    [1, 0, 0, 1, 1, 1],
    [0, 1, 0, 1, 1, 1],
    [0, 0, 1, 1, 0, 1],
    [0, 0, 0, 1, 0, 0],
    [0, 0, 0, 1, 1, 1],
    [0, 0, 0, 1, 0, 1],
], dtype=bool)
_CONTROL_MASK = np.array([
    [1, 1, 1],
    [1, 1, 1],
    [1, 0, 1],
    [1, 0, 0],
    [1, 1, 1],
    [1, 0, 1],
], dtype=bool)
