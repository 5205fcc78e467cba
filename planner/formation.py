"""Formation shapes: offsets of the rendezvous points from point 1, and whether they fit a zone.

Offsets are in the local frame (x north, y east, metres), exactly as the paper's Table 1 lists
them; an optional third column is an altitude offset. Point 1 is the reference point (0, 0).
"""

from __future__ import annotations

import numpy as np

SHAPES = ("V", "line", "column", "custom")


def named_offsets(shape: str, count: int, spacing: float | tuple[float, float]) -> np.ndarray:
    """Offsets (count, 3) of a named shape.

    "V" with spacing (dx, dy): point 1 at (0, 0), points 2k and 2k+1 at (-k dx, -k dy) and
    (+k dx, -k dy). "line" with spacing s: (-k s, 0) and (+k s, 0). "column": (0, -k s), (0, +k s).
    """
    out = np.zeros((count, 3))
    for p in range(2, count + 1):
        k = p // 2
        sign = -1.0 if p % 2 == 0 else 1.0
        if shape == "V":
            dx, dy = spacing  # type: ignore[misc]
            out[p - 1, :2] = (sign * k * dx, -k * dy)
        elif shape == "line":
            out[p - 1, :2] = (sign * k * float(spacing), 0.0)  # type: ignore[arg-type]
        elif shape == "column":
            out[p - 1, :2] = (0.0, sign * k * float(spacing))  # type: ignore[arg-type]
        else:
            raise ValueError(f"unknown formation shape {shape!r}")
    return out


def enclosing_circle(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Smallest circle enclosing 2D points (Welzl's algorithm, iterative move-to-front form)."""
    pts = np.asarray(points, dtype=float)[:, :2]
    order = np.random.default_rng(0).permutation(len(pts))
    pts = pts[order]

    def circle2(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, float]:
        c = 0.5 * (a + b)
        return c, float(np.linalg.norm(a - c))

    def circle3(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, float]:
        bx, by = b - a
        cx, cy = c - a
        d = 2.0 * (bx * cy - by * cx)
        if abs(d) < 1e-12:  # collinear: the widest pair
            pairs = [circle2(a, b), circle2(a, c), circle2(b, c)]
            return max(pairs, key=lambda t: t[1])
        ux = (cy * (bx * bx + by * by) - by * (cx * cx + cy * cy)) / d
        uy = (bx * (cx * cx + cy * cy) - cx * (bx * bx + by * by)) / d
        center = a + np.array([ux, uy])
        return center, float(np.hypot(ux, uy))

    def inside(circle: tuple[np.ndarray, float], p: np.ndarray) -> bool:
        return float(np.linalg.norm(p - circle[0])) <= circle[1] * (1 + 1e-12) + 1e-9

    if len(pts) == 0:
        return np.zeros(2), 0.0
    circ = (pts[0].copy(), 0.0)
    for i in range(1, len(pts)):
        if inside(circ, pts[i]):
            continue
        circ = (pts[i].copy(), 0.0)
        for j in range(i):
            if inside(circ, pts[j]):
                continue
            circ = circle2(pts[i], pts[j])
            for k in range(j):
                if not inside(circ, pts[k]):
                    circ = circle3(pts[i], pts[j], pts[k])
    return circ[0], circ[1]
