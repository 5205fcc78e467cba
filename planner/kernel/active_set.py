"""Which avoidance half-spaces a step can make active.

Avoidance rows are kept only where the trust region lets a constraint become active (a pair
closer than R + 2 x the position trust radius, a node closer to an obstacle than its radius plus
the trust radius), which keeps far-apart UAVs decoupled in the factorization. Within a phase the
SCP lays out the union of the sets it has used (`ActiveSet.union`), the rows not in the current
set empty (0 <= 1): the program is the same, and a union that stops growing keeps the solver's
sparsity, so its workspace is updated in place instead of set up again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from rendezvous.planner.kernel.clearance import Clearance
from rendezvous.planner.kernel.nominal import Nominal
from rendezvous.planner.kernel.options import Avoid, TranscriptionOptions
from rendezvous.planner.kernel.problem import ProblemData


@dataclass(frozen=True, eq=False)
class ActiveSet:
    """Rows of one subproblem: obstacle entries (i, k, o) and pair entries (pair, k)."""

    obstacles: np.ndarray  # (m, 3) int
    pairs: np.ndarray  # (m, 2) int

    def __iter__(self):  # noqa: ANN204 - unpacks as (obstacles, pairs)
        return iter((self.obstacles, self.pairs))

    @property
    def counts(self) -> tuple[int, int]:
        """(obstacle rows, separation rows)."""
        return len(self.obstacles), len(self.pairs)

    def key(self) -> tuple[bytes, bytes]:
        """Equal keys: equal avoidance rows, so equal sparsity."""
        return self.obstacles.tobytes(), self.pairs.tobytes()

    def union(self, other: ActiveSet | None) -> ActiveSet:
        """The rows of both (sorted, each once): a set that only grows keeps its sparsity."""
        if other is None:
            return self
        return ActiveSet(_rows_union(self.obstacles, other.obstacles),
                         _rows_union(self.pairs, other.pairs))

    def restricted(self, avoid: Avoid) -> ActiveSet:
        """Only the kinds of rows that `avoid` switches on."""
        return ActiveSet(self.obstacles if avoid.obstacles else self.obstacles[:0],
                         self.pairs if avoid.separation else self.pairs[:0])


def _rows_union(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    if not len(b):
        return a
    if not len(a):
        return b
    return np.unique(np.concatenate([a, b]), axis=0)


def no_active_set(problem: ProblemData) -> ActiveSet:
    empty = np.zeros((0, 3 if problem.n_obs else 2), dtype=np.int64)
    return ActiveSet(empty, empty)


def active_avoidance(problem: ProblemData, options: TranscriptionOptions, nom: Nominal,
                     trust: np.ndarray, clearance: Clearance) -> ActiveSet:
    """Entries (i, k, o) and (pair, k) whose half-spaces the step can make active.

    A node moves at most the trust region's horizontal reach; a pair closes at most twice
    that. Both are capped at `active_reach_cap`: a far constraint that a large step does break
    shows in the nonlinear check of that step, and the next nominal then brings it in. Pairs have
    no rows at the rendezvous node, where the formation's equalities fix their distance (at least
    their planned separation, `rendezvous.planner.separation`).
    """
    p = problem
    S = nom.states
    reach = float(np.hypot(trust[0], trust[1])) if options.active_set else np.inf
    obs_reach = min(reach, options.active_reach_cap) if options.active_set else np.inf
    pair_reach = (min(2.0 * reach, options.active_reach_cap) if options.active_set
                  else np.inf)
    obs = np.zeros((0, 3), dtype=np.int64)
    if p.n_obs:
        dist = np.linalg.norm(S[:, 1:, None, :2] - p.obs_center[None, None], axis=-1)
        need = p.obs_radius + clearance.obstacle[:, 1:]
        obs = np.argwhere(dist - need < obs_reach + 10.0)
        obs[:, 1] += 1  # node index
    pairs = np.zeros((0, 2), dtype=np.int64)
    if len(p.pairs):
        i, j = p.pairs[:, 0], p.pairs[:, 1]
        dist = np.linalg.norm(S[i, 1:, :3] - S[j, 1:, :3], axis=-1)
        need = p.pair_need[:, None] + clearance.pair[:, 1:]
        near = dist - need < pair_reach + 10.0
        near[:, -1] = False  # the rendezvous node: the formation fixes each pair's distance
        pairs = np.argwhere(near)
        pairs[:, 1] += 1
    return ActiveSet(obs, pairs)
