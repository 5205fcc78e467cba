"""The clearance asked of each node beyond the obstacle radius, the pair's separation, the
energy-rate band and the state bounds: chord margins (how the path may dip between nodes, from the
nominal) plus what the fine-grid repair added.

`Clearance` is immutable: `refresh_margins` and the fine check's repair return a new one, which
the caller passes on to the next step.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from rendezvous.planner.kernel.nominal import Nominal
from rendezvous.planner.kernel.problem import ProblemData
from rendezvous.planner.scenario import G

ENERGY_KINK_MARGIN = 0.01  # m/s^2 kept inside the energy-rate band at every node


@dataclass(frozen=True, eq=False)
class Clearance:
    """Margins per node; shared by the hard and soft forms of one transcription."""

    obstacle_repair: np.ndarray  # (N, K+1, O)
    pair_repair: np.ndarray  # (P, K+1)
    obstacle_chord: np.ndarray
    pair_chord: np.ndarray
    energy_repair: np.ndarray  # (N, K+1) m/s^2 taken off both ends of the energy-rate band
    energy_chord: np.ndarray  # (N, K+1) the same, for how g sin(gamma) bends between nodes
    chord_set: bool = False
    # (N, K+1, 6, 2) taken off each state's (lower, upper) bound at each node, where the fine grid
    # found the state beyond its bound between the nodes (altitude, flight-path angle); None: none
    bound_repair: np.ndarray | None = None

    @classmethod
    def zeros(cls, n: int, k1: int, n_obs: int, n_pairs: int) -> Clearance:
        return cls(np.zeros((n, k1, n_obs)), np.zeros((n_pairs, k1)), np.zeros((n, k1, n_obs)),
                   np.zeros((n_pairs, k1)), np.zeros((n, k1)), np.zeros((n, k1)))

    @classmethod
    def none(cls, problem: ProblemData) -> Clearance:
        """No margin anywhere: the constraints as the scenario states them."""
        return cls.zeros(problem.N, problem.K1, problem.n_obs, len(problem.pairs))

    @property
    def energy(self) -> np.ndarray:
        return self.energy_repair + self.energy_chord

    @property
    def obstacle(self) -> np.ndarray:
        return self.obstacle_repair + self.obstacle_chord

    @property
    def pair(self) -> np.ndarray:
        return self.pair_repair + self.pair_chord

    def with_chord(self, obstacle: np.ndarray, pair: np.ndarray, energy: np.ndarray) -> Clearance:
        return replace(self, obstacle_chord=obstacle, pair_chord=pair, energy_chord=energy,
                       chord_set=True)

    def with_repair(self, obstacle: np.ndarray, pair: np.ndarray, energy: np.ndarray,
                    bound: np.ndarray | None = None) -> Clearance:
        """New repair margins (`bound`: the state-bound margins; None keeps the current ones)."""
        return replace(self, obstacle_repair=obstacle, pair_repair=pair, energy_repair=energy,
                       bound_repair=self.bound_repair if bound is None else bound)


def _ground_velocity(S: np.ndarray, wind: np.ndarray | None) -> np.ndarray:
    V, chi, gam = S[..., 3], S[..., 4], S[..., 5]
    v = np.stack([V * np.cos(gam) * np.cos(chi), V * np.cos(gam) * np.sin(chi), V * np.sin(gam)],
                 axis=-1)
    if wind is not None:
        v[..., 0] += wind[0]
        v[..., 1] += wind[1]
    return v


def chord_margins(problem: ProblemData, nom: Nominal) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Extra clearance (N, K+1, O), (P, K+1) and (N, K+1) for how the path may dip between nodes.

    Two nodes at distance r from a centre are joined by a path that, if straight, dips
    c^2 / (8 r) closer (c the distance flown in one interval; for a pair, the relative
    displacement), and an acceleration a bends it by up to a h^2 / 8 more. Computed from the
    nominal's speeds and controls at both ends of each interval, ahead of the fine check.
    The energy rate g sin(gamma) + u1 bends between nodes as gamma does:
    g (|du3| / (h V) + |u1 u3| / V^2) h^2 / 8.
    """
    p = problem
    S, U = nom.states, nom.controls
    vel = _ground_velocity(S, p.wind)  # (N, K+1, 3)

    def both_sides(a: np.ndarray) -> np.ndarray:  # the larger of the two adjacent intervals
        nxt = np.concatenate([a[..., 1:], a[..., -1:]], axis=-1)
        prv = np.concatenate([a[..., :1], a[..., :-1]], axis=-1)
        return np.maximum(a, np.maximum(nxt, prv))

    bend = both_sides(np.linalg.norm(U, axis=-1)) * p.h ** 2 / 8.0  # (N, K+1)
    obs = np.zeros((p.N, p.K1, p.n_obs))
    if p.n_obs:
        chord = both_sides(np.linalg.norm(vel[..., :2], axis=-1) * p.h)
        obs = chord[..., None] ** 2 / (8.0 * p.obs_radius) + bend[..., None]
    pairs = np.zeros((len(p.pairs), p.K1))
    if len(p.pairs):
        i, j = p.pairs[:, 0], p.pairs[:, 1]
        rel = both_sides(np.linalg.norm(vel[i] - vel[j], axis=-1) * p.h)
        pairs = rel ** 2 / (8.0 * p.pair_need[:, None]) + bend[i] + bend[j]
        pairs[:, -1] = 0.0  # at the rendezvous the formation itself sets the distance
    energy = np.zeros((p.N, p.K1))
    if p.energy is not None:
        V = S[..., 3]
        du3 = np.abs(np.diff(U[..., 2], axis=-1))
        curv = du3 / (p.h * V[:, :-1]) + np.abs(U[:, :-1, 0] * U[:, :-1, 2]) / V[:, :-1] ** 2
        # plus 0.01 m/s^2 for the table's own kinks in speed and turn rate between nodes
        dev = G * curv * p.h ** 2 / 8.0 + ENERGY_KINK_MARGIN  # (N, K) per interval
        energy[:, :-1] = dev
        energy[:, 1:] = np.maximum(energy[:, 1:], dev)
    return obs, pairs, energy


def refresh_margins(problem: ProblemData, clearance: Clearance, nom: Nominal, trust: np.ndarray,
                    freeze_trust: float) -> Clearance:
    """The clearance for the step from `nom`: chord margins follow the nominal while steps are
    large (position trust >= `freeze_trust`), then stay fixed, so that the last iterations do not
    chase a target that moves with them."""
    if trust[0] >= freeze_trust or not clearance.chord_set:
        return clearance.with_chord(*chord_margins(problem, nom))
    return clearance
