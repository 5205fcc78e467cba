"""How well a timed polyline of waypoints follows a planned trajectory, and choosing fewer waypoints.

The continuous trajectory between nodes is the cubic Hermite curve through the node positions
with the node ground velocities (V cos(gamma) cos(chi) + wind north, V cos(gamma) sin(chi) + wind
east, V sin(gamma)), sampled finely. The timed polyline is what a mission encodes: straight legs
between waypoints, each flown at constant speed so that waypoint k is reached at its time t_k.

Two errors, measured at every fine sample (time t, position p) against the leg whose time span
holds t (the leg from waypoint a to b):
- cross-track: the distance from p to the segment a-b (metres, 3D);
- timing: |t - (t_a + s (t_b - t_a))| where s in [0, 1] is the fraction of the segment at the
  foot of p, i.e. how early or late the constant-speed reference passes that point (seconds).
`select_nodes` keeps node 0 and the last node and, going forward greedily, extends each leg to the
farthest node for which both errors stay within the bounds, so every sample meets both bounds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SAMPLES_PER_INTERVAL = 16


@dataclass(frozen=True)
class FineTrajectory:
    """A trajectory sampled between its nodes; `node_index[k]` is the sample of node k."""

    t: np.ndarray  # (M,)
    p: np.ndarray  # (M, 3) x, y, h
    node_index: np.ndarray  # (K + 1,) int


def node_velocities(states: np.ndarray, wind: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """(K+1, 3) ground velocity at the nodes from V, chi, gamma (and the planned wind)."""
    v, chi, gam = states[:, 3], states[:, 4], states[:, 5]
    return np.column_stack([v * np.cos(gam) * np.cos(chi) + wind[0],
                            v * np.cos(gam) * np.sin(chi) + wind[1], v * np.sin(gam)])


def hermite(t: np.ndarray, p: np.ndarray, v: np.ndarray, per_interval: int = SAMPLES_PER_INTERVAL
            ) -> FineTrajectory:
    """Cubic Hermite samples of node positions p (K+1, 3) with velocities v at times t."""
    t = np.asarray(t, dtype=float)
    k = len(t) - 1
    s = np.arange(per_interval) / per_interval  # [0, 1) in each interval
    h = np.diff(t)[:, None]  # (K, 1)
    h00 = 2 * s**3 - 3 * s**2 + 1
    h10 = s**3 - 2 * s**2 + s
    h01 = -2 * s**3 + 3 * s**2
    h11 = s**3 - s**2
    pa, pb, va, vb = p[:-1, None, :], p[1:, None, :], v[:-1, None, :], v[1:, None, :]
    hh = h[:, :, None]
    pts = (h00[None, :, None] * pa + h10[None, :, None] * hh * va + h01[None, :, None] * pb
           + h11[None, :, None] * hh * vb)  # (K, m, 3)
    ts = t[:-1, None] + h * s[None, :]
    fine_t = np.concatenate([ts.ravel(), t[-1:]])
    fine_p = np.concatenate([pts.reshape(-1, 3), p[-1:]])
    return FineTrajectory(fine_t, fine_p, np.arange(k + 1) * per_interval)


def segment_errors(pa: np.ndarray, pb: np.ndarray, ta: float, tb: float, t: np.ndarray,
                   p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cross-track (m) and timing (s) errors of samples (t, p) against the timed segment a-b."""
    d = pb - pa
    dd = float(d @ d)
    if dd <= 1e-12:
        s = np.zeros(len(t))
    else:
        s = np.clip((p - pa) @ d / dd, 0.0, 1.0)
    foot = pa + s[:, None] * d
    cross = np.linalg.norm(p - foot, axis=1)
    timing = np.abs(t - (ta + s * (tb - ta)))
    return cross, timing


def polyline_errors(t_wp: np.ndarray, p_wp: np.ndarray, fine: FineTrajectory
                    ) -> tuple[float, float]:
    """Largest cross-track (m) and timing (s) error of the timed polyline (t_wp, p_wp) against the
    finely sampled trajectory, over the time span of the polyline."""
    t_wp = np.asarray(t_wp, dtype=float)
    leg = np.clip(np.searchsorted(t_wp, fine.t, side="right") - 1, 0, len(t_wp) - 2)
    inside = (fine.t >= t_wp[0] - 1e-9) & (fine.t <= t_wp[-1] + 1e-9)
    worst_x, worst_t = 0.0, 0.0
    for j in np.unique(leg[inside]):
        m = inside & (leg == j)
        cross, timing = segment_errors(p_wp[j], p_wp[j + 1], t_wp[j], t_wp[j + 1], fine.t[m],
                                       fine.p[m])
        worst_x = max(worst_x, float(cross.max()))
        worst_t = max(worst_t, float(timing.max()))
    return worst_x, worst_t


def select_nodes(t: np.ndarray, p_nodes: np.ndarray, fine: FineTrajectory, max_error: float | None,
                 max_time_error: float) -> list[int]:
    """Node indices to keep as waypoints: all when `max_error` is None, else greedily as few as keep
    the cross-track error <= max_error (m) and the timing error <= max_time_error (s).

    `p_nodes` are the waypoint positions as they will be stored (rounded), so the bounds hold for
    the mission as uploaded. A leg between adjacent nodes is always accepted (nothing finer is
    possible); if it exceeds a bound, so will the result, which `polyline_errors` then reports.
    """
    k = len(t) - 1
    if max_error is None:
        return list(range(k + 1))
    keep = [0]
    i = 0
    while i < k:
        best = i + 1
        for j in range(i + 2, k + 1):
            a, b = fine.node_index[i], fine.node_index[j]
            cross, timing = segment_errors(p_nodes[i], p_nodes[j], t[i], t[j], fine.t[a:b + 1],
                                           fine.p[a:b + 1])
            if cross.max() > max_error or timing.max() > max_time_error:
                break
            best = j
        keep.append(best)
        i = best
    return keep
