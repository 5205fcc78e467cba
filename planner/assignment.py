"""Assignment of rendezvous points to UAVs by total Dubins length (the paper's high level, P4).

The cost l_ij is the Dubins length from UAV i's initial pose to rendezvous point j placed at the
zone centre plus offset j, with the final course, turning radius r_i = V0_i^2 / u2_max. Two
solvers: `enumerate` (the paper's exhaustive search over all N! assignments, N <= 10) and
`hungarian` (scipy's linear_sum_assignment, the default). The solvers minimize the length plus a
penalty on every pair whose Dubins path cannot be flown in the rendezvous time even at the top
planning speed with the wind behind (UNREACHABLE_COST plus 10 per metre too long), so a point
that cannot be reached in time is assigned only when no assignment avoids it; the reported
totals stay pure Dubins lengths. `k_best` ranks further assignments
(Murty's partitioning) for the hierarchical loop when the low level fails for the best one.
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass

import numpy as np
from rendezvous.planner.dubins import WORDS, DubinsPath, shortest
from rendezvous.planner.scenario import Scenario
from scipy.optimize import linear_sum_assignment

from rendezvous.infra.errors import InputError

SOLVERS = ("hungarian", "enumerate")
ENUMERATE_MAX_N = 10
UNREACHABLE_COST = 1e6  # m added to a pair whose path is too long for the time
UNREACHABLE_SLOPE = 10.0  # and this per metre of path too many


@dataclass(frozen=True)
class CostMatrix:
    """Dubins lengths l_ij (N x N), words and segments of every pair, and the radii used."""

    lengths: np.ndarray  # (N, N) m
    words: np.ndarray  # (N, N) word index into rendezvous.planner.dubins.WORDS
    segments: np.ndarray  # (N, N, 3) m
    radii: np.ndarray  # (N,) m
    starts: np.ndarray  # (N, 3) x, y, chi
    goals: np.ndarray  # (N, 3) x, y, chi of the points placed at the zone centre
    penalty: np.ndarray | None = None  # (N, N) m added for pairs not reachable in time

    @property
    def costs(self) -> np.ndarray:
        """What the assignment minimizes: the lengths plus the time penalty."""
        return self.lengths if self.penalty is None else self.lengths + self.penalty

    def path(self, i: int, j: int) -> DubinsPath:
        return DubinsPath(start=tuple(self.starts[i]), goal=tuple(self.goals[j]),  # type: ignore
                          radius=float(self.radii[i]), word=WORDS[int(self.words[i, j])],
                          segments=tuple(float(v) for v in self.segments[i, j]))  # type: ignore


@dataclass(frozen=True)
class Assignment:
    """Point (0-based) assigned to each UAV (0-based scenario order), the total and the paths."""

    points: tuple[int, ...]  # points[i] = rendezvous point index of UAV i
    total_length: float
    costs: CostMatrix
    solver: str
    rank: int = 1  # 1 for the best assignment, 2 for the next best, ...

    @property
    def paths(self) -> list[DubinsPath]:
        return [self.costs.path(i, j) for i, j in enumerate(self.points)]

    def pairs(self, scenario: Scenario) -> list[dict[str, int]]:
        return [{"uav": u.id, "point": j + 1} for u, j in zip(scenario.uavs, self.points, strict=True)]


def turning_radii(scenario: Scenario) -> np.ndarray:
    """r_i = V0_i^2 / u2_max for each UAV."""
    u2max = min(abs(scenario.limits.accel_min[1]), abs(scenario.limits.accel_max[1]))
    return np.array([u.speed ** 2 / u2max for u in scenario.uavs])


def cost_matrix(scenario: Scenario) -> CostMatrix:
    n = scenario.n
    starts = np.array([[u.position[0], u.position[1], u.course] for u in scenario.uavs])
    cx, cy = scenario.zone.center
    offs = scenario.formation.offsets
    goals = np.column_stack([cx + offs[:, 0], cy + offs[:, 1],
                             np.full(n, scenario.final.course)])
    radii = turning_radii(scenario)
    ii, jj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    length, word, seg = shortest(starts[ii.ravel()], goals[jj.ravel()], radii[ii.ravel()])
    lengths = length.reshape(n, n)
    return CostMatrix(lengths=lengths, words=word.reshape(n, n),
                      segments=seg.reshape(n, n, 3), radii=radii, starts=starts, goals=goals,
                      penalty=time_penalty(scenario, lengths))


def time_penalty(scenario: Scenario, lengths: np.ndarray) -> np.ndarray:
    """(N, N) m: 0 where the path fits the time at the top speed, else a large cost."""
    reach = scenario.rendezvous_time * (scenario.limits.planning_speed[1] + math.hypot(*scenario.wind))
    excess = lengths - reach
    return np.where(excess > 0.0, UNREACHABLE_COST + UNREACHABLE_SLOPE * excess, 0.0)


def _all_permutations(m: int) -> np.ndarray:
    """All m! permutations of range(m) as an (m!, m) int array."""
    perms = np.zeros((1, 0), dtype=np.int16)
    for k in range(1, m + 1):
        # insert the new element k-1 at every position of every permutation of k-1 elements
        rows = []
        for pos in range(k):
            rows.append(np.insert(perms, pos, k - 1, axis=1))
        perms = np.concatenate(rows, axis=0)
    return perms


def solve_enumerate(lengths: np.ndarray) -> tuple[tuple[int, ...], float]:
    """Exhaustive search over all N! assignments (the paper's method)."""
    n = len(lengths)
    if n > ENUMERATE_MAX_N:
        raise InputError(None, "--solver", f"enumerate searches all N! assignments and is limited "
                                           f"to N <= {ENUMERATE_MAX_N} (N = {n} would be "
                                           f"{math.factorial(n):.3g} assignments); use hungarian")
    tail = min(n, 8)
    tail_perms = _all_permutations(tail)
    best_cost, best = math.inf, None
    for prefix in itertools.permutations(range(n), n - tail):
        rest = np.array([j for j in range(n) if j not in prefix], dtype=np.int64)
        cols = rest[tail_perms]  # (tail!, tail) point chosen by UAVs n-tail .. n-1
        head = float(sum(lengths[i, j] for i, j in enumerate(prefix)))
        costs = head + lengths[np.arange(n - tail, n)[None, :], cols].sum(axis=1)
        k = int(np.argmin(costs))
        if costs[k] < best_cost - 1e-9:
            best_cost = float(costs[k])
            best = tuple(prefix) + tuple(int(c) for c in cols[k])
    assert best is not None
    return best, best_cost


def solve_hungarian(lengths: np.ndarray) -> tuple[tuple[int, ...], float]:
    rows, cols = linear_sum_assignment(lengths)
    points = [0] * len(lengths)
    for i, j in zip(rows, cols, strict=True):
        points[int(i)] = int(j)
    return tuple(points), float(lengths[rows, cols].sum())


def assign(scenario: Scenario, solver: str = "hungarian",
           costs: CostMatrix | None = None) -> Assignment:
    """Solve P4 for the scenario: the assignment of least total Dubins length."""
    if solver not in SOLVERS:
        raise InputError(None, "--solver", f"expected one of {', '.join(SOLVERS)}, got {solver!r}")
    costs = costs if costs is not None else cost_matrix(scenario)
    fn = solve_hungarian if solver == "hungarian" else solve_enumerate
    points, _ = fn(costs.costs)
    total = float(sum(costs.lengths[i, j] for i, j in enumerate(points)))
    return Assignment(points=points, total_length=total, costs=costs, solver=solver)


def _constrained(lengths: np.ndarray, forced: dict[int, int], forbidden: set[tuple[int, int]]
                 ) -> tuple[tuple[int, ...], float] | None:
    big = max(1e12, 1e3 * float(np.sum(np.abs(lengths))))  # beyond any assignment's total
    c = lengths.copy()
    for i, j in forbidden:
        c[i, j] = big
    for i, j in forced.items():
        keep = c[i, j]
        c[i, :] = big
        c[:, j] = big
        c[i, j] = keep
    points, total = solve_hungarian(c)
    if total >= big / 2:
        return None
    return points, float(sum(lengths[i, j] for i, j in enumerate(points)))


def k_best(scenario: Scenario, k: int, costs: CostMatrix | None = None) -> list[Assignment]:
    """The k assignments of least total length, best first (Murty's algorithm)."""
    costs = costs if costs is not None else cost_matrix(scenario)
    lengths = costs.costs
    n = len(lengths)
    first = _constrained(lengths, {}, set())
    assert first is not None
    heap: list[tuple[float, int, tuple[int, ...], dict[int, int], frozenset]] = []
    counter = itertools.count()
    heapq.heappush(heap, (first[1], next(counter), first[0], {}, frozenset()))
    out: list[Assignment] = []
    while heap and len(out) < k:
        total, _, points, forced, forbidden = heapq.heappop(heap)
        pure = float(sum(costs.lengths[i, j] for i, j in enumerate(points)))
        out.append(Assignment(points=points, total_length=pure, costs=costs, solver="hungarian",
                              rank=len(out) + 1))
        # partition the remaining solution space of this node around its solution
        forced_now = dict(forced)
        for i in range(n):
            if i in forced:
                continue
            ban = set(forbidden) | {(i, points[i])}
            sol = _constrained(lengths, forced_now, ban)
            if sol is not None:
                heapq.heappush(heap, (sol[1], next(counter), sol[0], dict(forced_now),
                                      frozenset(ban)))
            forced_now[i] = points[i]
    return out
