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


def f(s: np.ndarray, u: np.ndarray, wind: np.ndarray | None = None) -> np.ndarray:
    """ds/dt (..., 6) for states (..., 6) and controls (..., 3)."""
    V, chi, gam = s[..., 3], s[..., 4], s[..., 5]
    vcg = V * np.cos(gam)
    dx = vcg * np.cos(chi)
    dy = vcg * np.sin(chi)
    if wind is not None:
        dx = dx + wind[0]
        dy = dy + wind[1]
    dV = np.broadcast_to(u[..., 0], V.shape)
    return np.stack((dx, dy, V * np.sin(gam), dV, u[..., 1] / vcg, u[..., 2] / V), axis=-1)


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
    lead = x.shape[:-1]
    P = np.broadcast_to(np.eye(6), lead + (6, 6)).copy()
    Qm = np.zeros(lead + (6, 3))
    Qp = np.zeros(lead + (6, 3))

    def deriv(xs: np.ndarray, Ps: np.ndarray, Qms: np.ndarray, Qps: np.ndarray, lam: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        us = u0 + lam * (u1 - u0)
        A, B = jacobians(xs, us)
        return (f(xs, us, wind), A @ Ps, A @ Qms + B * (1.0 - lam), A @ Qps + B * lam)

    for n in range(substeps):
        lams = (n / substeps, (n + 0.5) / substeps, (n + 1) / substeps)
        k1 = deriv(x, P, Qm, Qp, lams[0])
        k2 = deriv(x + 0.5 * dt * k1[0], P + 0.5 * dt * k1[1], Qm + 0.5 * dt * k1[2],
                   Qp + 0.5 * dt * k1[3], lams[1])
        k3 = deriv(x + 0.5 * dt * k2[0], P + 0.5 * dt * k2[1], Qm + 0.5 * dt * k2[2],
                   Qp + 0.5 * dt * k2[3], lams[1])
        k4 = deriv(x + dt * k3[0], P + dt * k3[1], Qm + dt * k3[2], Qp + dt * k3[3], lams[2])
        x = x + dt / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        P = P + dt / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        Qm = Qm + dt / 6.0 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        Qp = Qp + dt / 6.0 * (k1[3] + 2 * k2[3] + 2 * k3[3] + k4[3])
    return x, P, Qm, Qp


def integrate_foh(s0: np.ndarray, controls: np.ndarray, t: np.ndarray, dt: float,
                  wind: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Fine RK4 integration of one or many trajectories from their node controls.

    s0 (..., 6), controls (..., K+1, 3) at node times t (K+1,), held linear between nodes. Returns
    (times (M,), states (..., M, 6)) on a grid of step <= dt that contains every node time.
    """
    h = np.diff(t)
    n_sub = np.maximum(1, np.ceil(h / dt - 1e-9).astype(int))
    total = int(n_sub.sum()) + 1
    x = np.array(s0, dtype=float)
    states = np.empty(x.shape[:-1] + (total, 6))
    times = np.empty(total)
    states[..., 0, :] = x
    times[0] = t[0]
    m = 1
    for k in range(len(h)):
        n = int(n_sub[k])
        sub = h[k] / n
        u0 = controls[..., k, :]
        du = (controls[..., k + 1, :] - u0) / n
        for j in range(n):
            ua, ub = u0 + j * du, u0 + (j + 1) * du
            um = 0.5 * (ua + ub)
            k1 = f(x, ua, wind)
            k2 = f(x + 0.5 * sub * k1, um, wind)
            k3 = f(x + 0.5 * sub * k2, um, wind)
            k4 = f(x + sub * k3, ub, wind)
            x = x + sub / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            states[..., m, :] = x
            times[m] = t[k] + sub * (j + 1)
            m += 1
    return times, states
