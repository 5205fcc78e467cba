"""The nonlinear model at a trajectory: dynamics defects, constraint violations and the merit.

Every function takes the margins (`Clearance`) it judges against; nothing is remembered.
`merit` weighs defects and violations like the soft form weighs its slacks, so that it compares
with `linear_merit`, the subproblem's model of it at a solution vector.
"""

from __future__ import annotations

import numpy as np
from rendezvous.planner import dynamics
from rendezvous.planner.kernel.clearance import Clearance
from rendezvous.planner.kernel.layout import (
    AVOID_SLACK_SCALE,
    ENERGY_SLACK_SCALE,
    STATE_SCALE,
    VariableLayout,
)
from rendezvous.planner.kernel.nominal import Nominal
from rendezvous.planner.kernel.options import Avoid, TranscriptionOptions
from rendezvous.planner.kernel.problem import ProblemData
from rendezvous.planner.scenario import G


def defects(problem: ProblemData, options: TranscriptionOptions, S: np.ndarray, U: np.ndarray
            ) -> np.ndarray:
    """Nonlinear dynamics defects (N, K, 6) in SI units."""
    if options.discretization == "trapezoid":
        return dynamics.trapezoid_defect(S[:, :-1], S[:, 1:], U[:, :-1], U[:, 1:], problem.h,
                                         problem.wind)
    x1 = dynamics.foh_flow(S[:, :-1], U[:, :-1], U[:, 1:], problem.h, options.substeps,
                           problem.wind, sensitivities=False)[0]
    return S[:, 1:] - x1


def control_cost(problem: ProblemData, objective: str, U: np.ndarray) -> float:
    """The objective: sum ||u|| h ("l2") or sum ||u||^2 h ("energy")."""
    if objective == "l2":
        return float(np.sum(np.linalg.norm(U, axis=-1)) * problem.h)
    return float(np.sum(U * U) * problem.h)


def obstacle_violation(problem: ProblemData, S: np.ndarray, clearance: Clearance) -> np.ndarray:
    """How far each node (N, K, O) lies inside an obstacle's grown radius plus its margin."""
    p = problem
    if not p.n_obs:
        return np.zeros((p.N, p.K, 0))
    dist = np.linalg.norm(S[:, 1:, None, :2] - p.obs_center[None, None], axis=-1)
    need = p.obs_radius + clearance.obstacle[:, 1:]
    return np.maximum(0.0, need - dist)


def separation_violation(problem: ProblemData, S: np.ndarray, clearance: Clearance) -> np.ndarray:
    """How far each pair (P, K) is short of its planned separation plus its margin; at the
    rendezvous node, which has no separation rows (the formation fixes the distance), of the
    planned separation alone."""
    p = problem
    if not len(p.pairs):
        return np.zeros((0, p.K))
    i, j = p.pairs[:, 0], p.pairs[:, 1]
    dist = np.linalg.norm(S[i, 1:, :3] - S[j, 1:, :3], axis=-1)
    need = p.pair_need[:, None] + clearance.pair[:, 1:]
    need[:, -1] = p.pair_need
    return np.maximum(0.0, need - dist)


def energy_violation(problem: ProblemData, S: np.ndarray, U: np.ndarray, clearance: Clearance
                     ) -> np.ndarray:
    """How far the energy rate g sin(gamma) + u1 (N, K+1) is outside its band less the margin."""
    assert problem.energy is not None
    c = G * np.sin(S[..., 5]) + U[..., 0]
    emin, emax = problem.energy.bounds(S[..., 3], np.abs(U[..., 1]))
    m = clearance.energy
    return np.maximum(0.0, np.maximum(c - (emax - m), (emin + m) - c))


def violations(problem: ProblemData, options: TranscriptionOptions, nom: Nominal, avoid: Avoid,
               clearance: Clearance) -> dict[str, np.ndarray]:
    """Nonlinear constraint violations at the nodes (>= 0, SI units), by kind."""
    p = problem
    S, U = nom.states, nom.controls
    out: dict[str, np.ndarray] = {"defect": np.abs(defects(p, options, S, U))}
    out["state"] = np.maximum(0.0, np.maximum(S[:, 1:] - p.state_hi, p.state_lo - S[:, 1:]))
    lim = p.scenario.limits
    out["control"] = np.maximum(0.0, np.maximum(U - lim.u_max, lim.u_min - U))
    if avoid.obstacles:
        out["obstacle"] = obstacle_violation(p, S, clearance)
    if avoid.separation:
        out["separation"] = separation_violation(p, S, clearance)
    if p.energy is not None:
        out["energy"] = energy_violation(p, S, U, clearance)
    return out


def _max(a: np.ndarray) -> float:
    return float(np.max(a)) if a.size else 0.0


def summarize(v: dict[str, np.ndarray]) -> dict[str, float]:
    """The largest violation of each kind (defects also scaled, and in metres of position)."""
    out = {"defect": _max(v["defect"] / STATE_SCALE), "defect_position_m":
           _max(v["defect"][..., :3]), "state": _max(v["state"]), "control": _max(v["control"])}
    for key in ("obstacle", "separation", "energy"):
        if key in v:
            out[key] = _max(v[key])
    return out


def merit(problem: ProblemData, options: TranscriptionOptions, nom: Nominal,
          v: dict[str, np.ndarray]) -> float:
    """Nonlinear penalized cost of `nom` whose `violations` are `v`: the objective plus the
    defects and violations weighted like the soft form's slacks."""
    o = options
    total = control_cost(problem, o.objective, nom.controls)
    total += o.defect_weight * float(np.sum(v["defect"] / STATE_SCALE))
    for key in ("obstacle", "separation"):
        if key in v:
            total += o.avoid_weight * float(np.sum(v[key])) / AVOID_SLACK_SCALE
    if "energy" in v:
        total += o.energy_weight * float(np.sum(v["energy"])) / ENERGY_SLACK_SCALE
    return total


def slack_penalty(layout: VariableLayout, options: TranscriptionOptions, z: np.ndarray) -> float:
    """Weighted slack of a soft subproblem solution (0 in the hard form)."""
    if not options.soft:
        return 0.0
    o, L = options, layout
    total = o.defect_weight * float(np.sum(np.abs(z[L.iVp])) + np.sum(np.abs(z[L.iVm])))
    total += o.avoid_weight * float(np.sum(np.abs(z[L.iEo])) + np.sum(np.abs(z[L.iEp])))
    if L.iEe is not None:
        total += o.energy_weight * float(np.sum(np.abs(z[L.iEe])))
    return total


def linear_merit(problem: ProblemData, layout: VariableLayout, options: TranscriptionOptions,
                 z: np.ndarray) -> float:
    """The subproblem's model of `merit` at its solution z."""
    return (control_cost(problem, options.objective, layout.unpack(z).controls)
            + slack_penalty(layout, options, z))
