"""Dubins paths: the shortest planar path between two poses with a minimum turning radius.

Poses are (x north, y east, chi course clockwise from north). In (x, y) coordinates a course
increase is a rotation from the x axis towards the y axis, so the classic CCW formulas apply to
(x, y, chi) unchanged; only the letters swap: a course-increasing turn is a Right turn (clockwise
seen from above). Words here use the aviation letters.

The six words are evaluated vectorized over many pose pairs at once (the assignment cost matrix),
with the known pitfalls handled: a zero-length straight (goal on the start circle, coincident
poses) collapses to one turn instead of an extra full loop, turns of 2 pi are dropped, and
rounding at tangency does not discard a valid word. Tested against OMPL's DubinsStateSpace.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * np.pi
# Words in the classic CCW convention (L = course increasing) and their turn signs (+1 course
# increasing, -1 decreasing, 0 straight) for each of the three segments.
_MATH_WORDS = ("LSL", "RSR", "LSR", "RSL", "RLR", "LRL")
_SIGNS = np.array([[1, 0, 1], [-1, 0, -1], [1, 0, -1], [-1, 0, 1], [-1, 1, -1], [1, -1, 1]])
# Aviation letters: a course-increasing turn is a right turn.
WORDS = tuple(w.translate(str.maketrans("LR", "RL")) for w in _MATH_WORDS)
_EPS = 1e-10


def _mod2pi(a: np.ndarray) -> np.ndarray:
    out = np.mod(a, TWO_PI)
    # a turn of (almost) 2 pi is a full loop that a shortest path never contains
    return np.where(out > TWO_PI - 1e-9, 0.0, out)


def candidate_segments(start: np.ndarray, goal: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Segment lengths (6, M, 3) in metres of the six words for M pose pairs; inf if infeasible."""
    q0 = np.atleast_2d(np.asarray(start, dtype=float))
    q1 = np.atleast_2d(np.asarray(goal, dtype=float))
    r = np.broadcast_to(np.asarray(radius, dtype=float), (max(len(q0), len(q1)),))
    dx = q1[:, 0] - q0[:, 0]
    dy = q1[:, 1] - q0[:, 1]
    d = np.hypot(dx, dy) / r
    theta = np.where(d > _EPS, np.mod(np.arctan2(dy, dx), TWO_PI), 0.0)
    a = np.mod(q0[:, 2] - theta, TWO_PI)
    b = np.mod(q1[:, 2] - theta, TWO_PI)
    sa, sb, ca, cb = np.sin(a), np.sin(b), np.cos(a), np.cos(b)
    cab = np.cos(a - b)
    m = len(d)
    seg = np.full((6, m, 3), np.inf)

    def straight(p_sq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ok = p_sq >= -1e-9
        return ok, np.sqrt(np.maximum(p_sq, 0.0))

    with np.errstate(invalid="ignore", divide="ignore"):
        # LSL
        ok, p = straight(2.0 + d * d - 2.0 * cab + 2.0 * d * (sa - sb))
        t1 = np.arctan2(cb - ca, d + sa - sb)
        t, q = _mod2pi(t1 - a), _mod2pi(b - t1)
        zero = p < 1e-9  # the goal lies on the start circle: one turn, no straight
        t, q = np.where(zero, _mod2pi(b - a), t), np.where(zero, 0.0, q)
        seg[0] = np.where(ok[:, None], np.stack([t, np.where(zero, 0.0, p), q], -1), np.inf)
        # RSR
        ok, p = straight(2.0 + d * d - 2.0 * cab + 2.0 * d * (sb - sa))
        t1 = np.arctan2(ca - cb, d - sa + sb)
        t, q = _mod2pi(a - t1), _mod2pi(t1 - b)
        zero = p < 1e-9
        t, q = np.where(zero, _mod2pi(a - b), t), np.where(zero, 0.0, q)
        seg[1] = np.where(ok[:, None], np.stack([t, np.where(zero, 0.0, p), q], -1), np.inf)
        # LSR
        ok, p = straight(-2.0 + d * d + 2.0 * cab + 2.0 * d * (sa + sb))
        t0 = np.arctan2(-ca - cb, d + sa + sb) - np.arctan2(-2.0, p)
        seg[2] = np.where(ok[:, None], np.stack([_mod2pi(t0 - a), p, _mod2pi(t0 - b)], -1), np.inf)
        # RSL
        ok, p = straight(-2.0 + d * d + 2.0 * cab - 2.0 * d * (sa + sb))
        t0 = np.arctan2(ca + cb, d - sa - sb) - np.arctan2(2.0, p)
        seg[3] = np.where(ok[:, None], np.stack([_mod2pi(a - t0), p, _mod2pi(b - t0)], -1), np.inf)
        # RLR
        c = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sa - sb)) / 8.0
        ok = np.abs(c) <= 1.0 + 1e-9
        p = _mod2pi(TWO_PI - np.arccos(np.clip(c, -1.0, 1.0)))
        t = _mod2pi(a - np.arctan2(ca - cb, d - sa + sb) + 0.5 * p)
        q = _mod2pi(a - b - t + p)
        seg[4] = np.where(ok[:, None], np.stack([t, p, q], -1), np.inf)
        # LRL
        c = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sb - sa)) / 8.0
        ok = np.abs(c) <= 1.0 + 1e-9
        p = _mod2pi(TWO_PI - np.arccos(np.clip(c, -1.0, 1.0)))
        t = _mod2pi(-a - np.arctan2(ca - cb, d + sa - sb) + 0.5 * p)
        q = _mod2pi(b - a - t + p)
        seg[5] = np.where(ok[:, None], np.stack([t, p, q], -1), np.inf)
    return seg * r[None, :, None]


def shortest(start: np.ndarray, goal: np.ndarray, radius: np.ndarray | float
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorized shortest Dubins paths: (length (M,), word index (M,), segments (M, 3) in m)."""
    seg = candidate_segments(start, goal, radius)
    total = seg.sum(axis=2)
    word = np.argmin(total, axis=0)
    idx = np.arange(seg.shape[1])
    return total[word, idx], word, seg[word, idx]


def _propagate(pose: np.ndarray, sign: np.ndarray, length: np.ndarray, radius: np.ndarray
               ) -> np.ndarray:
    """Poses after flying `length` metres from `pose` (.., 3) with turn sign (+1, -1, 0)."""
    x, y, chi = pose[..., 0], pose[..., 1], pose[..., 2]
    turning = sign != 0
    dchi = np.where(turning, sign * length / radius, 0.0)
    chi1 = chi + dchi
    sx = np.where(turning, sign * radius * (np.sin(chi1) - np.sin(chi)), length * np.cos(chi))
    sy = np.where(turning, sign * radius * (np.cos(chi) - np.cos(chi1)), length * np.sin(chi))
    return np.stack([x + sx, y + sy, chi1], axis=-1)


@dataclass(frozen=True)
class DubinsPath:
    """One Dubins path: start and goal poses, turning radius, word and segment lengths (m)."""

    start: tuple[float, float, float]
    goal: tuple[float, float, float]
    radius: float
    word: str  # aviation letters, e.g. "RSL"
    segments: tuple[float, float, float]

    @property
    def length(self) -> float:
        return float(sum(self.segments))

    @property
    def signs(self) -> np.ndarray:
        return np.array([{"R": 1, "L": -1, "S": 0}[c] for c in self.word])

    def segment_starts(self) -> np.ndarray:
        """Poses (4, 3) at the start of each segment and at the end of the path."""
        poses = [np.array(self.start, dtype=float)]
        for sign, length in zip(self.signs, self.segments, strict=True):
            poses.append(_propagate(poses[-1], np.array(sign), np.array(length),
                                    np.array(self.radius)))
        return np.array(poses)

    def sample(self, s: np.ndarray | float) -> np.ndarray:
        """Poses (M, 3) at arc lengths s (clipped to [0, length]); chi is continuous (unwrapped).

        Each sample is computed from the exact start of its segment, so nothing accumulates; the
        end of the path is the goal to rounding.
        """
        s = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.length)
        starts = self.segment_starts()
        bounds = np.concatenate([[0.0], np.cumsum(self.segments)])
        k = np.clip(np.searchsorted(bounds, s, side="right") - 1, 0, 2)
        local = s - bounds[k]
        return _propagate(starts[k], self.signs[k], local, np.array(self.radius))

    def end_error(self) -> float:
        """Distance between the propagated end and the goal (m and rad combined); ~0."""
        end = self.segment_starts()[-1]
        dpos = float(np.hypot(end[0] - self.goal[0], end[1] - self.goal[1]))
        dang = float(abs(np.angle(np.exp(1j * (end[2] - self.goal[2])))))
        return dpos + dang * self.radius


def shortest_path(start: tuple[float, float, float] | np.ndarray,
                  goal: tuple[float, float, float] | np.ndarray, radius: float) -> DubinsPath:
    """The shortest Dubins path from pose `start` to pose `goal` (x, y, chi) with `radius`."""
    if not radius > 0.0:
        raise ValueError(f"turning radius must be positive, got {radius}")
    _, word, seg = shortest(np.asarray(start, dtype=float)[None], np.asarray(goal, dtype=float)[None],
                            radius)
    return DubinsPath(start=tuple(float(v) for v in start),  # type: ignore[arg-type]
                      goal=tuple(float(v) for v in goal),  # type: ignore[arg-type]
                      radius=float(radius), word=WORDS[int(word[0])],
                      segments=tuple(float(v) for v in seg[0]))  # type: ignore[arg-type]
