"""The variable layout of the conic program and its scaling.

The solver sees one vector z: scaled states, scaled controls, the formation's free location and,
depending on the form, the objective's epigraph variables (the L2 objective) and the slacks (the
soft form: virtual controls on the dynamics, avoidance and energy-rate slacks). Each block is an
index array shaped like what it holds, so `z[layout.iS]` is the (N, K+1, 6) scaled states.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from rendezvous.planner.kernel.nominal import Nominal
from rendezvous.planner.kernel.problem import ProblemData

# Scale of each state component (x, y, h, V, chi, gamma): the solver sees O(1) numbers.
STATE_SCALE = np.array([1000.0, 1000.0, 100.0, 10.0, 1.0, 0.1])
FORMATION_SCALE = 1000.0
AVOID_SLACK_SCALE = 10.0  # m per unit of obstacle / separation slack (soft form)
ENERGY_SLACK_SCALE = 0.1  # m/s^2 per unit of energy-rate slack (soft form)


@dataclass(frozen=True, eq=False)
class VariableLayout:
    """Index arrays of each block of z; None for a block the form does not have."""

    iS: np.ndarray  # (N, K+1, 6) states / STATE_SCALE
    iU: np.ndarray  # (N, K+1, 3) controls / du
    iF: np.ndarray  # (2,) formation location / FORMATION_SCALE
    iT: np.ndarray | None  # (N, K+1) epigraph of ||u|| (the "l2" objective)
    iVp: np.ndarray | None  # (N, K, 6) virtual control, positive part (soft form)
    iVm: np.ndarray | None  # (N, K, 6) virtual control, negative part (soft form)
    iEo: np.ndarray | None  # (N, K, O) obstacle slacks (soft form)
    iEp: np.ndarray | None  # (P, K) separation slacks (soft form)
    iEe: np.ndarray | None  # (N, K+1, 2) energy-rate slacks, upper and lower (soft form)
    nz: int  # length of z
    ds: np.ndarray  # (6,) state scale
    du: np.ndarray  # (3,) control scale

    def unpack(self, z: np.ndarray) -> Nominal:
        """The trajectory in SI units that a solution vector holds."""
        return Nominal(states=z[self.iS] * self.ds, controls=z[self.iU] * self.du,
                       formation=z[self.iF] * FORMATION_SCALE)

    def pack(self, nom: Nominal) -> np.ndarray:
        """A vector holding `nom` (epigraph variables and slacks at zero)."""
        z = np.zeros(self.nz)
        z[self.iS] = nom.states / self.ds
        z[self.iU] = nom.controls / self.du
        z[self.iF] = nom.formation / FORMATION_SCALE
        return z


def make_layout(problem: ProblemData, objective: str, soft: bool) -> VariableLayout:
    """States, controls, formation, then (l2) epigraph variables, then (soft) the slacks."""
    N, K, K1 = problem.N, problem.K, problem.K1
    n_obs, n_pairs = problem.n_obs, len(problem.pairs)
    n = 0

    def take(count: int, shape: tuple[int, ...]) -> np.ndarray:
        nonlocal n
        idx = n + np.arange(count).reshape(shape)
        n += count
        return idx

    iS = take(N * K1 * 6, (N, K1, 6))
    iU = take(N * K1 * 3, (N, K1, 3))
    iF = take(2, (2,))
    iT = take(N * K1, (N, K1)) if objective == "l2" else None
    iVp = take(N * K * 6, (N, K, 6)) if soft else None
    iVm = take(N * K * 6, (N, K, 6)) if soft else None
    iEo = take(N * K * n_obs, (N, K, n_obs)) if soft else None
    iEp = take(n_pairs * K, (n_pairs, K)) if soft else None
    iEe = take(N * K1 * 2, (N, K1, 2)) if soft and problem.energy is not None else None
    return VariableLayout(iS=iS, iU=iU, iF=iF, iT=iT, iVp=iVp, iVm=iVm, iEo=iEo, iEp=iEp, iEe=iEe,
                          nz=n, ds=STATE_SCALE, du=problem.du)
