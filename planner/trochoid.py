"""Wind-aware path lengths for the assignment: the shortest trochoidal paths in a steady wind.

A fixed-wing UAV at constant airspeed V with turning radius r (in the air) in a wind w flies a
Dubins path *in the air mass*; over the ground that is a trochoidal path. Reaching a fixed ground
pose in time T is the same as reaching, in the air mass, the pose moved by -w T, with the heading
the aircraft needs there (the ground course less the crab angle). So the shortest time is the
smallest fixed point of T = L_dubins(start, goal - w T; r) / V (there may be several: plain
fixed-point iteration can land on a later one), found for every pair at once by a vectorized scan
for the first sign change followed by bisection. Where the Dubins length jumps down as the moved
goal crosses a switching configuration, the earliest arrival is at the jump (a path may always be
made longer than the shortest one), so the length there can be below OMPL's. Lengths are
returned as air path length V T (metres), comparable with the still-air Dubins lengths.

OMPL's `TrochoidStateSpace(r, windRatio, windDirection)` (ompl 2.0 wheel) computes the same
quantity (its yaw is the air heading at both ends; with goal_course=False this module matches it
to centimetres) but costs about 6-8 ms per pair from Python, and with windRatio = 0 it returned
lengths up to 14 % above the exact Dubins length in three of six random cases (docs/replanning.md);
this module takes about 75 us per pair (49 pairs in under 4 ms).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from rendezvous.planner.dubins import shortest

ITERATIONS = 40  # bisection steps at most
SCAN = 48  # grid points of the scan for the first root
TOLERANCE = 1e-3  # s


@dataclass(frozen=True)
class TrochoidLengths:
    air_length: np.ndarray  # (M,) m flown through the air (V T)
    time: np.ndarray  # (M,) s
    word: np.ndarray  # (M,) index into rendezvous.planner.dubins.WORDS (in the air mass)
    iterations: int


def crab_heading(course: np.ndarray, airspeed: np.ndarray, wind: np.ndarray) -> np.ndarray:
    """Air heading that makes the ground course `course` in wind (north, east); the course itself
    where the wind is too strong to hold it."""
    course = np.asarray(course, dtype=float)
    w = np.asarray(wind, dtype=float)
    cross = -w[0] * np.sin(course) + w[1] * np.cos(course)  # wind component to the right
    ratio = np.clip(cross / np.maximum(airspeed, 1e-6), -1.0, 1.0)
    return course - np.arcsin(ratio)


def trochoid_lengths(start: np.ndarray, goal: np.ndarray, radius: np.ndarray | float,
                     airspeed: np.ndarray | float, wind: tuple[float, float] | np.ndarray,
                     goal_course: bool = True) -> TrochoidLengths:
    """Shortest wind-aware paths from poses `start` (M, 3) to ground poses `goal` (M, 3) (x north,
    y east, angle), `radius` and `airspeed` per pair, in a steady `wind` (north, east m/s). The
    start angle is the air heading; the goal angle is the ground course to arrive on
    (`goal_course`, the rendezvous' final course) or, with goal_course=False, the air heading
    there (OMPL's convention)."""
    q0 = np.atleast_2d(np.asarray(start, dtype=float))
    q1 = np.atleast_2d(np.asarray(goal, dtype=float))
    m = max(len(q0), len(q1))
    q0, q1 = np.broadcast_to(q0, (m, 3)), np.broadcast_to(q1, (m, 3))
    r = np.broadcast_to(np.asarray(radius, dtype=float), (m,))
    v = np.broadcast_to(np.asarray(airspeed, dtype=float), (m,))
    w = np.asarray(wind, dtype=float).reshape(2)
    heading = crab_heading(q1[:, 2], v, w) if goal_course else q1[:, 2]

    def excess(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        moved = np.column_stack([q1[:, 0] - w[0] * t, q1[:, 1] - w[1] * t, heading])
        length, word, _ = shortest(q0, moved, r)
        return length / v - t, word

    g0, word = excess(np.zeros(m))
    if not np.any(w != 0.0):
        return TrochoidLengths(air_length=g0 * v, time=g0, word=word, iterations=0)
    # the earliest arrival is the smallest root of L(goal - w T) / V - T: scan for the first sign
    # change (the map can have several fixed points), then bisect
    ws = float(np.hypot(w[0], w[1]))
    t_hi = (g0 + 2.0 * np.pi * r / v) * v / np.maximum(v - ws, 0.2 * v) * 1.5 + 1.0
    grid = np.linspace(0.0, 1.0, SCAN + 1)[1:]
    lo, hi = np.zeros(m), t_hi.copy()
    found = np.zeros(m, dtype=bool)
    prev = np.zeros(m)
    for f in grid:
        t = f * t_hi
        g, _ = excess(t)
        hit = (~found) & (g <= 0.0)
        lo[hit], hi[hit] = prev[hit], t[hit]
        found |= hit
        prev = t
        if found.all():
            break
    k = 0
    for k in range(1, ITERATIONS + 1):  # noqa: B007 (k is reported)
        mid = 0.5 * (lo + hi)
        g, _ = excess(mid)
        neg = g <= 0.0
        hi, lo = np.where(neg, mid, hi), np.where(neg, lo, mid)
        if np.max(hi - lo) < TOLERANCE:
            break
    gt, word = excess(hi)
    t = hi + np.maximum(gt, 0.0)
    return TrochoidLengths(air_length=v * t, time=t, word=word, iterations=k)


def wind_cost_matrix(starts: np.ndarray, goals: np.ndarray, radii: np.ndarray, airspeeds: np.ndarray,
                     wind: tuple[float, float]) -> np.ndarray:
    """(N, N) air path lengths from every start pose to every goal pose in `wind`: the
    assignment's cost l_ij with the wind in it."""
    n, g = len(starts), len(goals)
    ii, jj = np.meshgrid(np.arange(n), np.arange(g), indexing="ij")
    res = trochoid_lengths(starts[ii.ravel()], goals[jj.ravel()], radii[ii.ravel()],
                           airspeeds[ii.ravel()], wind)
    return res.air_length.reshape(n, g)
