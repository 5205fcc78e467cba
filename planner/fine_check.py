"""Between the nodes: a plan re-integrated from its controls on a fine time grid, and its checks.

The SCP constrains the nodes only (2 s apart in the paper's cases). `fine_check` integrates the
continuous dynamics from each initial state with the planned controls held linear between the
nodes (RK4, 0.05 s by default), and measures what matters: how far the integrated trajectory is
from the planned nodes, the formation error at the rendezvous time (after the best common
translation), the separation and obstacle clearance everywhere, the state bounds and the energy-
rate bounds on the grid. `repair_margins` turns what it finds into extra node clearance for the
next SCP round, only where it matters, and returns the new margins.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from rendezvous.planner.dynamics import integrate_foh
from rendezvous.planner.plan_info import FineCheckSummary
from rendezvous.planner.scenario import G, Scenario
from rendezvous.planner.separation import required_separation
from rendezvous.planner.transcription import Clearance, Transcription

FINE_DT = 0.05  # s
# How far a state may overshoot its bound between two nodes that both respect it (a quadratic
# speed profile between linear controls overshoots by at most h |du1| / 8).
BOUND_TOLERANCE = {"altitude": 1.0, "speed": 0.5, "flight_path_angle": 0.02}
ENERGY_TOLERANCE = 0.005  # m/s^2 over the energy-rate bounds between the nodes
# the state bounds a repair round tightens at the nodes around a crossing between them (state
# index, limit name), and by how much beyond the crossing's depth (the airspeed has its midpoint
# rows instead: `TranscriptionOptions.midpoint_speed`)
BOUND_REPAIRS = ((2, "altitude"), (5, "flight_path_angle"))
BOUND_EXTRA = {"altitude": 0.5, "flight_path_angle": 0.005}


@dataclass
class FineCheck:
    t: np.ndarray  # (M,)
    states: np.ndarray  # (N, M, 6)
    node_error: float  # max distance between integrated and planned node positions (m)
    formation_error: float  # max terminal position error against the formation (m)
    formation_reference: tuple[float, float]  # best common translation of point 1 (m)
    zone_excess: float  # how far the fitted formation's points lie outside the zone (m, <= 0 ok)
    min_separation: float
    separation_at: tuple[int, int, float]  # (uav index i, uav index j, t)
    min_clearance: float  # min distance - radius over obstacles (m); inf without obstacles
    clearance_at: tuple[int, int, float]  # (uav index, obstacle index, t)
    bound_excess: dict[str, float] = field(default_factory=dict)  # state bounds on the grid
    energy_excess: float = 0.0  # max violation of the energy-rate bounds on the grid (m/s^2)
    energy_over: np.ndarray | None = None  # (N, M) how far outside the band (m/s^2, <= 0 inside)
    pair_min: np.ndarray | None = None  # (P, M) distances, for repairs and plots
    pair_need: np.ndarray | None = None  # (P,) planned separation of each pair
    separation_short: float = 0.0  # worst shortfall against the planned separation (m)

    def passes(self, scenario: Scenario, formation_tol: float = 3.0, tol: float = 0.05) -> bool:
        return not self.failures(scenario, formation_tol, tol)

    def failures(self, scenario: Scenario, formation_tol: float = 3.0, tol: float = 0.05
                 ) -> list[str]:
        out = []
        if self.formation_error > formation_tol:
            out.append(f"formation error {self.formation_error:.2f} m > {formation_tol:g} m")
        if self.zone_excess > tol:
            out.append(f"formation {self.zone_excess:.2f} m outside the zone")
        if self.separation_short > tol:
            i, j, t = self.separation_at
            out.append(f"separation {self.separation_short:.2f} m short of the planned one (min "
                       f"{self.min_separation:.2f} m; UAVs {scenario.uavs[i].id} and "
                       f"{scenario.uavs[j].id} closest at t = {t:.2f} s)")
        margin = scenario.limits.obstacle_margin
        if self.min_clearance < margin - tol:
            i, o, t = self.clearance_at
            where = "inside" if self.min_clearance < 0 else "closer than the planned margin to"
            out.append(f"UAV {scenario.uavs[i].id} {self.min_clearance:.2f} m from obstacle "
                       f"{o + 1} ({where} it, margin {margin:g} m) at t = {t:.2f} s")
        for key, excess in self.bound_excess.items():
            if excess > BOUND_TOLERANCE[key]:
                out.append(f"{key} limit exceeded by {excess:.3g} between the nodes")
        if self.energy_excess > ENERGY_TOLERANCE:
            out.append(f"energy rate exceeded by {self.energy_excess:.3g} m/s^2 on the fine grid")
        return out

    def summary(self) -> FineCheckSummary:
        """What plan.json keeps of the check ("fine_check")."""
        return FineCheckSummary(
            dt=float(self.t[1] - self.t[0]) if len(self.t) > 1 else 0.0,
            node_error_m=self.node_error, formation_error_m=self.formation_error,
            zone_excess_m=self.zone_excess, min_separation_m=self.min_separation,
            separation_at=tuple(self.separation_at), separation_shortfall_m=self.separation_short,
            min_clearance_m=self.min_clearance, clearance_at=tuple(self.clearance_at),
            bound_excess=self.bound_excess, energy_excess=self.energy_excess)


def fine_check(scenario: Scenario, points: tuple[int, ...], states: np.ndarray,
               controls: np.ndarray, dt: float = FINE_DT) -> FineCheck:
    """Re-integrate (N, K+1, 6) / (N, K+1, 3) node plans and check them between the nodes."""
    s = scenario
    n, k1 = states.shape[0], states.shape[1]
    t_nodes = np.linspace(0.0, s.rendezvous_time, k1)
    wind = np.array(s.wind, dtype=float) if any(s.wind) else None
    t, x = integrate_foh(states[:, 0], controls, t_nodes, dt, wind)
    node_idx = np.searchsorted(t, t_nodes - 1e-9)
    node_error = float(np.max(np.linalg.norm(x[:, node_idx, :3] - states[..., :3], axis=-1)))
    # formation at the rendezvous time: best common translation of the desired offsets
    offs = s.formation.offsets[list(points)]
    end = x[:, -1, :3]
    ref = np.mean(end[:, :2] - offs[:, :2], axis=0)
    err = end - np.column_stack([ref + offs[:, :2], s.final.altitude + offs[:, 2]])
    formation_error = float(np.max(np.linalg.norm(err, axis=-1)))
    allpts = ref + s.formation.offsets[:, :2]
    zone_excess = float(np.max(np.linalg.norm(allpts - np.array(s.zone.center), axis=-1))
                        - s.zone.radius)
    # separation everywhere
    min_sep, sep_at, pair_d, need, short = np.inf, (0, 0, 0.0), None, None, 0.0
    if n >= 2:
        ii, jj = np.triu_indices(n, 1)
        pair_d = np.linalg.norm(x[ii, :, :3] - x[jj, :, :3], axis=-1)
        p, m = np.unravel_index(np.argmin(pair_d), pair_d.shape)
        min_sep, sep_at = float(pair_d[p, m]), (int(ii[p]), int(jj[p]), float(t[m]))
        need = required_separation(s, points)[ii, jj]
        short = float(max(0.0, np.max(need[:, None] - pair_d)))
    # obstacles everywhere
    min_clr, clr_at = np.inf, (0, 0, 0.0)
    if s.obstacles:
        c = np.array([o.center for o in s.obstacles])
        r = np.array([o.radius for o in s.obstacles])
        clr = np.linalg.norm(x[:, :, None, :2] - c[None, None], axis=-1) - r
        i, m, o = np.unravel_index(np.argmin(clr), clr.shape)
        min_clr, clr_at = float(clr[i, m, o]), (int(i), int(o), float(t[m]))
    lim = s.limits
    vlo, vhi = lim.planning_speed_band(x[:, 0, 3], t)  # each UAV's band from its start speed
    bound_excess = {
        "altitude": float(max(0.0, np.max(lim.altitude[0] - x[..., 2]),
                              np.max(x[..., 2] - lim.altitude[1]))),
        "speed": float(max(0.0, np.max(vlo - x[..., 3]), np.max(x[..., 3] - vhi))),
        "flight_path_angle": float(max(0.0, np.max(lim.flight_path_angle[0] - x[..., 5]),
                                       np.max(x[..., 5] - lim.flight_path_angle[1]))),
    }
    energy_excess, energy_over = 0.0, None
    if lim.energy_rate is not None:
        u = _controls_on_grid(controls, t_nodes, t)
        e = G * np.sin(x[..., 5]) + u[..., 0]
        emin, emax = lim.energy_rate.bounds(x[..., 3], np.abs(u[..., 1]))
        energy_over = np.maximum(e - emax, emin - e)
        energy_excess = float(max(0.0, np.max(energy_over)))
    return FineCheck(t=t, states=x, node_error=node_error, formation_error=formation_error,
                     formation_reference=(float(ref[0]), float(ref[1])), zone_excess=zone_excess,
                     min_separation=min_sep, separation_at=sep_at, min_clearance=min_clr,
                     clearance_at=clr_at, bound_excess=bound_excess, energy_excess=energy_excess,
                     pair_min=pair_d, pair_need=need, separation_short=short,
                     energy_over=energy_over)


def _controls_on_grid(controls: np.ndarray, t_nodes: np.ndarray, t: np.ndarray) -> np.ndarray:
    out = np.empty(controls.shape[:1] + (len(t), 3))
    for c in range(3):
        for i in range(controls.shape[0]):
            out[i, :, c] = np.interp(t, t_nodes, controls[i, :, c])
    return out


def _interval_dips(deficit: np.ndarray, k_of: np.ndarray, intervals: int) -> np.ndarray:
    """Largest positive deficit (..., M) within each interval: (..., K)."""
    out = np.zeros(deficit.shape[:-1] + (intervals,))
    moved = np.moveaxis(out, -1, 0)
    np.maximum.at(moved, k_of, np.moveaxis(np.maximum(deficit, 0.0), -1, 0))
    return out


def repair_margins(tr: Transcription, check: FineCheck, clearance: Clearance, extra: float = 0.5,
                   tol: float = 0.05) -> tuple[Clearance, bool]:
    """Raise node margins where the fine grid dips below a constraint: the new margins, and
    whether anything changed (`clearance` itself is left as it was).

    A dip of depth d inside interval [t_k, t_k+1] raises the clearance asked of nodes k and k+1
    by d + `extra`, so the next SCP round pushes exactly there and nowhere else.
    """
    s = tr.scenario
    k_of = np.clip(np.searchsorted(tr.t, check.t, side="right") - 1, 0, tr.K - 1)
    changed = False
    obstacle = clearance.obstacle_repair.copy()
    pair = clearance.pair_repair.copy()
    energy = clearance.energy_repair.copy()

    def raise_nodes(margin: np.ndarray, dips: np.ndarray, tol: float = tol, extra: float = extra,
                    last: bool = True) -> bool:
        # dips (..., K) -> per node (..., K+1): the larger dip of its two intervals; `last`: the
        # rendezvous node takes a margin too (False where the terminal constraints fix it)
        bump = np.zeros_like(margin)
        bump[..., :-1] = dips
        bump[..., 1:] = np.maximum(bump[..., 1:], dips)
        bump = np.where(bump > tol, bump + extra, 0.0)
        bump[..., 0] = 0.0  # the initial state is fixed
        if not last:
            bump[..., -1] = 0.0
        margin += bump
        return bool(np.any(bump > 0.0))

    if s.obstacles:
        clr = (np.linalg.norm(check.states[:, :, None, :2] - tr.obs_center[None, None], axis=-1)
               - tr.obs_radius)  # (N, M, O), against the radius grown by the margin
        dips = _interval_dips(np.moveaxis(-clr, 1, -1), k_of, tr.K)  # (N, O, K)
        changed |= raise_nodes(np.moveaxis(obstacle, 1, -1), dips)  # a view (N, O, K+1)
    if check.pair_min is not None:
        dips = _interval_dips(tr.pair_need[:, None] - check.pair_min, k_of, tr.K)  # (P, K)
        changed |= raise_nodes(pair, dips, last=False)  # the formation sets it at the rendezvous
    if check.energy_over is not None and check.energy_excess > ENERGY_TOLERANCE:
        dips = _interval_dips(check.energy_over, k_of, tr.K)  # (N, K) m/s^2
        changed |= raise_nodes(energy, dips, ENERGY_TOLERANCE, 0.01)
    bound = None
    for c, key in BOUND_REPAIRS:
        if check.bound_excess.get(key, 0.0) <= BOUND_TOLERANCE[key]:
            continue
        if bound is None:
            bound = (np.zeros((tr.N, tr.K + 1, 6, 2)) if clearance.bound_repair is None
                     else clearance.bound_repair.copy())
        lo, hi = getattr(s.limits, key)
        x = check.states[..., c]  # (N, M)
        for side, over in ((0, lo - x), (1, x - hi)):
            dips = _interval_dips(over, k_of, tr.K)  # (N, K)
            # not at the rendezvous node, whose altitude and flight-path angle the terminal
            # conditions fix
            changed |= raise_nodes(bound[:, :, c, side], dips, BOUND_TOLERANCE[key],
                                   BOUND_EXTRA[key], last=False)
        # the two margins together never take more than half the band
        both = bound[:, :, c].sum(axis=-1)
        cap = 0.5 * (hi - lo)
        scale = np.where(both > cap, cap / np.maximum(both, 1e-12), 1.0)
        bound[:, :, c] *= scale[..., None]
    return clearance.with_repair(obstacle, pair, energy, bound), changed
