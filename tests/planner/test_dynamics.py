"""Dynamics: analytic Jacobians against finite differences; the discretizations against an
independent integrator (scipy's adaptive RK45 on the same linear-in-time controls)."""

from __future__ import annotations

import numpy as np
import pytest
from rendezvous.planner import dynamics
from rendezvous.planner.kernel.assembly import CONTROL_MASK, STATE_MASK
from scipy.integrate import solve_ivp


def random_states(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    s = np.column_stack([rng.normal(0, 500, (n, 3)), rng.uniform(18, 42, n), rng.uniform(-7, 7, n),
                         rng.uniform(-0.5, 0.5, n)])
    return s, rng.normal(0, 3, (n, 3)), rng.normal(0, 3, (n, 3))


def test_jacobians_match_finite_differences():
    s, u, _ = random_states(50)
    A, B = dynamics.jacobians(s, u)
    eps = 1e-6
    for j in range(6):
        e = np.zeros(6)
        e[j] = eps
        fd = (dynamics.f(s + e, u) - dynamics.f(s - e, u)) / (2 * eps)
        np.testing.assert_allclose(A[..., j], fd, rtol=1e-6, atol=1e-7)
    for j in range(3):
        e = np.zeros(3)
        e[j] = eps
        fd = (dynamics.f(s, u + e) - dynamics.f(s, u - e)) / (2 * eps)
        np.testing.assert_allclose(B[..., j], fd, rtol=1e-6, atol=1e-7)


def test_the_equations_are_the_papers_with_x_north_and_course_clockwise():
    # flying east (course 90 deg) climbing at 0.1 rad: x stays, y grows, h grows
    s = np.array([0.0, 0.0, 500.0, 30.0, np.pi / 2, 0.1])
    d = dynamics.f(s, np.array([1.0, 3.0, 0.6]))
    assert d[0] == pytest.approx(0.0, abs=1e-12)
    assert d[1] == pytest.approx(30 * np.cos(0.1))
    assert d[2] == pytest.approx(30 * np.sin(0.1))
    assert d[3] == 1.0 and d[4] == pytest.approx(3.0 / (30 * np.cos(0.1))) and d[5] == 0.02
    # a positive lateral acceleration increases the course: a right turn, clockwise from north
    assert d[4] > 0
    wind = dynamics.f(s, np.zeros(3), np.array([2.0, -1.0]))
    assert wind[0] == pytest.approx(2.0) and wind[1] == pytest.approx(30 * np.cos(0.1) - 1.0)


def _reference_flow(s0, u0, u1, h, wind=None):  # noqa: ANN001
    def rhs(t, x):  # noqa: ANN001
        u = u0 + (u1 - u0) * t / h
        return dynamics.f(x, u, wind)

    return solve_ivp(rhs, (0.0, h), s0, rtol=1e-11, atol=1e-9).y[:, -1]


def test_foh_flow_matches_an_independent_integration():
    s, u0, u1 = random_states(20, seed=1)
    wind = np.array([3.0, -2.0])
    x = dynamics.foh_flow(s, u0, u1, 2.0, substeps=4, wind=wind, sensitivities=False)[0]
    for k in range(len(s)):
        ref = _reference_flow(s[k], u0[k], u1[k], 2.0, wind)
        np.testing.assert_allclose(x[k, :3], ref[:3], atol=5e-3)  # m
        np.testing.assert_allclose(x[k, 3:], ref[3:], atol=1e-5)


def test_foh_sensitivities_match_finite_differences_and_the_sparsity_pattern():
    s, u0, u1 = random_states(10, seed=2)
    x, P, Qm, Qp = dynamics.foh_flow(s, u0, u1, 2.0, 4)
    eps = 1e-6
    for j in range(6):
        e = np.zeros(6)
        e[j] = eps
        fd = (dynamics.foh_flow(s + e, u0, u1, 2.0, 4, sensitivities=False)[0]
              - dynamics.foh_flow(s - e, u0, u1, 2.0, 4, sensitivities=False)[0]) / (2 * eps)
        np.testing.assert_allclose(P[..., j], fd, rtol=1e-5, atol=1e-6)
    for j in range(3):
        e = np.zeros(3)
        e[j] = eps
        fdm = (dynamics.foh_flow(s, u0 + e, u1, 2.0, 4, sensitivities=False)[0]
               - dynamics.foh_flow(s, u0 - e, u1, 2.0, 4, sensitivities=False)[0]) / (2 * eps)
        fdp = (dynamics.foh_flow(s, u0, u1 + e, 2.0, 4, sensitivities=False)[0]
               - dynamics.foh_flow(s, u0, u1 - e, 2.0, 4, sensitivities=False)[0]) / (2 * eps)
        np.testing.assert_allclose(Qm[..., j], fdm, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(Qp[..., j], fdp, rtol=1e-5, atol=1e-6)
    assert np.all(P[:, ~STATE_MASK] == 0.0)
    assert np.all(Qm[:, ~CONTROL_MASK] == 0.0) and np.all(Qp[:, ~CONTROL_MASK] == 0.0)


def test_trapezoid_linearization_matches_finite_differences():
    s0, u0, u1 = random_states(10, seed=3)
    s1 = s0 + np.random.default_rng(4).normal(0, 1, s0.shape)
    M0, M1, N0, N1, d = dynamics.trapezoid_linearization(s0, s1, u0, u1, 2.0)
    eps = 1e-6

    def defect(a, b, c, e):  # noqa: ANN001
        return dynamics.trapezoid_defect(a, b, c, e, 2.0)

    for j in range(6):
        e = np.zeros(6)
        e[j] = eps
        np.testing.assert_allclose(M0[..., j], (defect(s0 + e, s1, u0, u1) - defect(s0 - e, s1, u0, u1))
                                   / (2 * eps), rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(M1[..., j], (defect(s0, s1 + e, u0, u1) - defect(s0, s1 - e, u0, u1))
                                   / (2 * eps), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(d, defect(s0, s1, u0, u1))
    assert np.all(M0[:, ~STATE_MASK] == 0.0) and np.all(N1[:, ~CONTROL_MASK] == 0.0)


def test_integrate_foh_lands_on_the_foh_flow_nodes():
    s, u0, _ = random_states(3, seed=5)
    controls = np.random.default_rng(6).normal(0, 1, (3, 11, 3))
    t = np.linspace(0.0, 20.0, 11)
    times, x = dynamics.integrate_foh(s, controls, t, 0.05)
    nodes = np.searchsorted(times, t - 1e-9)
    assert np.allclose(times[nodes], t)
    state = s.copy()
    for k in range(10):
        state = dynamics.foh_flow(state, controls[:, k], controls[:, k + 1], 2.0, 200,
                                  sensitivities=False)[0]
        # RK4 steps of RK4_STEP against 200 substeps: within a millimetre (the fine check's
        # tolerances are centimetres)
        np.testing.assert_allclose(x[:, nodes[k + 1]], state, rtol=1e-6, atol=1e-3)


def test_integrate_foh_grid_between_the_steps_is_the_flow():
    # the grid points between the RK4 steps (interpolated) against a flow stopped on each of them
    s, _, _ = random_states(2, seed=8)
    controls = np.random.default_rng(9).normal(0, 0.5, (2, 3, 3))
    t = np.array([0.0, 2.0, 4.0])
    times, x = dynamics.integrate_foh(s, controls, t, 0.05)
    assert np.allclose(np.diff(times), 0.05)
    fine = np.linspace(0.0, 4.0, 801)
    _, ref = dynamics.integrate_foh(s, _linear_controls(controls, t, fine), fine, 0.005)
    np.testing.assert_allclose(x, ref[:, ::10], rtol=1e-6, atol=1e-4)


def _linear_controls(controls: np.ndarray, t: np.ndarray, fine: np.ndarray) -> np.ndarray:
    out = np.empty(controls.shape[:-2] + (len(fine), 3))
    for i in range(controls.shape[0]):
        for c in range(3):
            out[i, :, c] = np.interp(fine, t, controls[i, :, c])
    return out


@pytest.mark.parametrize("dt", [0.05, 0.15, 0.3, 0.7, 3.0])
def test_integrate_foh_keeps_the_nodes_on_its_grid_for_any_step(dt):
    # node spacing 2.1 s: not a multiple of most steps, and steps above the RK4 step too
    s, _, _ = random_states(2, seed=11)
    controls = np.random.default_rng(12).normal(0, 0.3, (2, 6, 3))
    t = np.linspace(0.0, 10.5, 6)
    times, x = dynamics.integrate_foh(s, controls, t, dt)
    assert np.max(np.diff(times)) <= dt + 1e-9
    nodes = np.searchsorted(times, t - 1e-9)
    np.testing.assert_allclose(times[nodes], t)
    state = s.copy()
    for k in range(5):
        state = dynamics.foh_flow(state, controls[:, k], controls[:, k + 1], 2.1, 400,
                                  sensitivities=False)[0]
        np.testing.assert_allclose(x[:, nodes[k + 1]], state, rtol=1e-6, atol=0.05)
