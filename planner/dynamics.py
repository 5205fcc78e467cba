"""3D point-mass dynamics of the paper's Eq. (6), their analytic Jacobians, and discretizations.

State s = (x north, y east, h up, V airspeed, chi course, gamma flight-path angle), control
u = (u1 tangential, u2 lateral, u3 normal acceleration). With x north, y east and chi clockwise
from north the equations are exactly as printed in the paper; a constant wind (north, east) adds
to the ground velocity (V stays airspeed).

Two discretizations of the interval [t_k, t_k + h], both linearized analytically for the SCP:
- "trapezoid": the paper's Eq. (17), s_{k+1} = s_k + h/2 (f_k + f_{k+1});
- "foh": exact discretization with first-order-hold controls (u linear between nodes), the flow
  s_{k+1} = Phi(s_k, u_k, u_{k+1}) integrated by RK4 with its sensitivities (variational
  equations driven by the analytic A and B), so that a plan re-integrated from its controls lands
  on its own nodes.
Everything is vectorized over leading axes (UAVs x intervals).
"""

from __future__ import annotations

import numpy as np

G = 9.80665
DISCRETIZATIONS = ("foh", "trapezoid")


def f(s: np.ndarray, u: np.ndarray, wind: np.ndarray | None = None,
      out: np.ndarray | None = None) -> np.ndarray:
    """ds/dt (..., 6) for states (..., 6) and controls (..., 3), into `out` when given."""
    V, chi, gam = s[..., 3], s[..., 4], s[..., 5]
    if out is None:
        out = np.empty(np.broadcast_shapes(s.shape[:-1], u.shape[:-1]) + (6,))
    vcg = V * np.cos(gam)
    np.multiply(vcg, np.cos(chi), out=out[..., 0])
    np.multiply(vcg, np.sin(chi), out=out[..., 1])
    if wind is not None:
        out[..., 0] += wind[0]
        out[..., 1] += wind[1]
    np.multiply(V, np.sin(gam), out=out[..., 2])
    out[..., 3] = u[..., 0]
    np.divide(u[..., 1], vcg, out=out[..., 4])
    np.divide(u[..., 2], V, out=out[..., 5])
    return out


def jacobians(s: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A = df/ds (..., 6, 6) and B = df/du (..., 6, 3), analytic (Eqs. 26-27)."""
    V, chi, gam = s[..., 3], s[..., 4], s[..., 5]
    u2, u3 = u[..., 1], u[..., 2]
    cg, sg, cc, sc = np.cos(gam), np.sin(gam), np.cos(chi), np.sin(chi)
    shape = np.broadcast_shapes(s.shape[:-1], u.shape[:-1])
    A = np.zeros(shape + (6, 6))
    B = np.zeros(shape + (6, 3))
    A[..., 0, 3] = cg * cc
    A[..., 0, 4] = -V * cg * sc
    A[..., 0, 5] = -V * sg * cc
    A[..., 1, 3] = cg * sc
    A[..., 1, 4] = V * cg * cc
    A[..., 1, 5] = -V * sg * sc
    A[..., 2, 3] = sg
    A[..., 2, 5] = V * cg
    A[..., 4, 3] = -u2 / (V * V * cg)
    A[..., 4, 5] = u2 * sg / (V * cg * cg)
    A[..., 5, 3] = -u3 / (V * V)
    B[..., 3, 0] = 1.0
    B[..., 4, 1] = 1.0 / (V * cg)
    B[..., 5, 2] = 1.0 / V
    return A, B


def trapezoid_defect(s0: np.ndarray, s1: np.ndarray, u0: np.ndarray, u1: np.ndarray, h: float,
                     wind: np.ndarray | None = None) -> np.ndarray:
    """Residual of Eq. (17): s1 - s0 - h/2 (f(s0, u0) + f(s1, u1))."""
    return s1 - s0 - 0.5 * h * (f(s0, u0, wind) + f(s1, u1, wind))


def trapezoid_linearization(s0: np.ndarray, s1: np.ndarray, u0: np.ndarray, u1: np.ndarray,
                            h: float, wind: np.ndarray | None = None
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Jacobians of the trapezoid defect d(s0, s1, u0, u1): (dd/ds0, dd/ds1, dd/du0, dd/du1, d)."""
    A0, B0 = jacobians(s0, u0)
    A1, B1 = jacobians(s1, u1)
    eye = np.eye(6)
    return (-eye - 0.5 * h * A0, eye - 0.5 * h * A1, -0.5 * h * B0, -0.5 * h * B1,
            trapezoid_defect(s0, s1, u0, u1, h, wind))


def foh_flow(s0: np.ndarray, u0: np.ndarray, u1: np.ndarray, h: float, substeps: int = 3,
             wind: np.ndarray | None = None, sensitivities: bool = True
             ) -> tuple[np.ndarray, ...]:
    """Flow over one interval with controls linear from u0 to u1, by RK4 on `substeps` steps.

    Returns (s1,) or, with sensitivities, (s1, dS1/ds0 (...,6,6), dS1/du0 (...,6,3),
    dS1/du1 (...,6,3)) from the variational equations with the analytic A and B.
    """
    dt = h / substeps
    x = np.array(s0, dtype=float)
    if not sensitivities:
        for n in range(substeps):
            lam0 = n / substeps
            lamh = (n + 0.5) / substeps
            lam1 = (n + 1) / substeps
            ua = u0 + lam0 * (u1 - u0)
            um = u0 + lamh * (u1 - u0)
            ub = u0 + lam1 * (u1 - u0)
            k1 = f(x, ua, wind)
            k2 = f(x + 0.5 * dt * k1, um, wind)
            k3 = f(x + 0.5 * dt * k2, um, wind)
            k4 = f(x + dt * k3, ub, wind)
            x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return (x,)
    # the sensitivities side by side, Z = [dS/ds0 | dS/du0 | dS/du1] (..., 6, 12), driven by
    # dZ/dt = A Z + [0 | B (1 - lam) | B lam] with A's and B's nonzeros written out (Eqs. 26-27)
    Z = np.zeros(x.shape[:-1] + (6, 12))
    Z[..., range(6), range(6)] = 1.0
    du = u1 - u0
    w = (0.0, 0.0) if wind is None else (wind[0], wind[1])

    def deriv(xs: np.ndarray, Zs: np.ndarray, lam: float) -> tuple[np.ndarray, np.ndarray]:
        us = u0 + lam * du
        V, chi, gam = xs[..., 3], xs[..., 4], xs[..., 5]
        u2, u3 = us[..., 1], us[..., 2]
        cg, sg, cc, sc = np.cos(gam), np.sin(gam), np.cos(chi), np.sin(chi)
        vcg, vsg = V * cg, V * sg
        inv_v, inv_vcg = 1.0 / V, 1.0 / vcg
        fx = np.empty(xs.shape)
        fx[..., 0] = vcg * cc + w[0]
        fx[..., 1] = vcg * sc + w[1]
        fx[..., 2] = vsg
        fx[..., 3] = us[..., 0]
        fx[..., 4] = u2 * inv_vcg
        fx[..., 5] = u3 * inv_v
        # A's nonzeros are all in its columns 3..5 (V, chi, gamma)
        a = np.zeros(xs.shape[:-1] + (6, 3))
        a[..., 0, 0] = cg * cc
        a[..., 0, 1] = -vcg * sc
        a[..., 0, 2] = -vsg * cc
        a[..., 1, 0] = cg * sc
        a[..., 1, 1] = vcg * cc
        a[..., 1, 2] = -vsg * sc
        a[..., 2, 0] = sg
        a[..., 2, 2] = vcg
        a[..., 4, 0] = -u2 * inv_v * inv_vcg
        a[..., 4, 2] = u2 * sg * inv_vcg / cg
        a[..., 5, 0] = -u3 * inv_v * inv_v
        dZ = a @ Zs[..., 3:, :]
        dZ[..., 3, 6] += 1.0 - lam
        dZ[..., 3, 9] += lam
        dZ[..., 4, 7] += inv_vcg * (1.0 - lam)
        dZ[..., 4, 10] += inv_vcg * lam
        dZ[..., 5, 8] += inv_v * (1.0 - lam)
        dZ[..., 5, 11] += inv_v * lam
        return fx, dZ

    for n in range(substeps):
        lams = (n / substeps, (n + 0.5) / substeps, (n + 1) / substeps)
        k1 = deriv(x, Z, lams[0])
        k2 = deriv(x + 0.5 * dt * k1[0], Z + 0.5 * dt * k1[1], lams[1])
        k3 = deriv(x + 0.5 * dt * k2[0], Z + 0.5 * dt * k2[1], lams[1])
        k4 = deriv(x + dt * k3[0], Z + dt * k3[1], lams[2])
        x = x + dt / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        Z = Z + dt / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    return x, Z[..., :6], Z[..., 6:9], Z[..., 9:]


RK4_STEP = 0.5  # s, the longest RK4 step of `integrate_foh` (its grid is interpolated between)


def integrate_foh(s0: np.ndarray, controls: np.ndarray, t: np.ndarray, dt: float,
                  wind: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Fine integration of one or many trajectories from their node controls.

    s0 (..., 6), controls (..., K+1, 3) at node times t (K+1,), held linear between nodes. Returns
    (times (M,), states (..., M, 6)) on a grid of step <= dt that contains every node time. The
    flow is RK4 on steps of a whole number of grid steps, at most max(dt, RK4_STEP), that end on
    the nodes; the grid points between are the cubic Hermite interpolant of the steps' ends (the
    RK4 dense output, exact for the quadratic speed profile). A dt below RK4_STEP refines the
    grid, not the flow.
    """
    t = np.asarray(t, dtype=float)
    h = np.diff(t)
    n_sub = np.maximum(1, np.ceil(h / dt - 1e-9).astype(int))  # grid steps per interval
    per = max(1, int(np.floor(max(dt, RK4_STEP) / dt + 1e-9)))  # grid steps per RK4 step
    total = int(n_sub.sum()) + 1
    x0 = np.array(s0, dtype=float)
    lead = x0.shape[:-1]
    x = x0.reshape(-1, 6).copy()
    u_all = np.asarray(controls, dtype=float).reshape(-1, len(t), 3)
    n = x.shape[0]
    w = None if wind is None else np.asarray(wind, dtype=float)
    states = np.empty((n, total, 6))
    times = np.empty(total)
    states[:, 0] = x
    times[0] = t[0]
    k1, k2, k3, k4 = (np.empty((n, 6)) for _ in range(4))
    basis: dict[int, tuple[np.ndarray, ...]] = {}  # Hermite weights by grid steps per RK4 step
    f(x, u_all[:, 0], w, k1)
    m = 0  # grid index of x
    for k in range(len(h)):
        sub = h[k] / n_sub[k]
        u0, u1 = u_all[:, k], u_all[:, k + 1]
        j = 0
        while j < n_sub[k]:
            steps = min(per, int(n_sub[k]) - j)
            H = sub * steps
            lam_a, lam_b = j / n_sub[k], (j + steps) / n_sub[k]
            ua = u0 + lam_a * (u1 - u0)
            ub = u0 + lam_b * (u1 - u0)
            um = 0.5 * (ua + ub)
            f(x + 0.5 * H * k1, um, w, k2)
            f(x + 0.5 * H * k2, um, w, k3)
            f(x + H * k3, ub, w, k4)
            x_new = x + H / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            f_new = f(x_new, ub, w, np.empty((n, 6)))
            if steps > 1:  # cubic Hermite between (x, k1) and (x_new, f_new)
                h00, h10, h01, h11 = basis.get(steps) or basis.setdefault(steps, _hermite(steps))
                states[:, m + 1:m + steps] = (h00 * x[:, None] + h10 * H * k1[:, None]
                                              + h01 * x_new[:, None] + h11 * H * f_new[:, None])
            states[:, m + steps] = x_new
            times[m + 1:m + steps + 1] = t[k] + sub * np.arange(j + 1, j + steps + 1)
            x, k1 = x_new, f_new
            m += steps
            j += steps
    return times, states.reshape(lead + (total, 6))


def _hermite(steps: int) -> tuple[np.ndarray, ...]:
    """Cubic Hermite weights (h00, h10, h01, h11), each (1, steps - 1, 1), at the grid points
    strictly inside one RK4 step of `steps` grid steps."""
    s = (np.arange(1, steps) / steps)[None, :, None]
    return 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
