"""The solver backends: the registry, and a backend that updates its workspace in place giving
the answer a fresh one gives."""

from __future__ import annotations

import numpy as np
import pytest
from rendezvous.planner.kernel.options import ALL_AVOIDANCE
from rendezvous.planner.solvers import SOLVERS, ClarabelBackend, make_backend

TRUST = np.array([300.0, 300.0, 50.0, 5.0, 0.5, 0.2])


def test_registry():
    assert set(SOLVERS) == {"clarabel", "osqp", "cvxpy"}
    assert isinstance(make_backend("clarabel"), ClarabelBackend)
    with pytest.raises(ValueError, match="unknown solver 'gurobi'; expected one of clarabel"):
        make_backend("gurobi")


def test_an_updated_workspace_solves_like_a_fresh_one(case):
    s, tr, nom = case(n=3)
    act = tr.active_avoidance(nom, TRUST)
    first = tr.program(nom, TRUST, ALL_AVOIDANCE, active=act)
    moved = nom.copy()
    moved.states[:, 1:, 0] += 2.0
    second = tr.program(moved, TRUST * 0.8, ALL_AVOIDANCE, active=act)
    assert first.pattern == second.pattern  # so the backend updates numbers only
    reused = ClarabelBackend(tol=1e-8)
    assert reused.solve(first).ok
    a = reused.solve(second)
    b = ClarabelBackend(tol=1e-8).solve(second)
    assert a.ok and b.ok and a.status == "solved"
    np.testing.assert_allclose(a.z, b.z, atol=1e-5)
    infeasible = tr.program(nom, np.full(6, 1e-3), ALL_AVOIDANCE)
    r = ClarabelBackend().solve(infeasible)
    assert not r.ok and r.z is None and r.status == "infeasible"


def test_an_updated_workspace_takes_new_proximal_weights(case):
    # below prox_below the quadratic term changes with the trust region: P's numbers are updated
    s, tr, nom = case(n=3, soft=True)
    near = TRUST * 0.2
    act = tr.active_avoidance(nom, near)
    first = tr.program(nom, near, ALL_AVOIDANCE, active=act)
    second = tr.program(nom, near * 0.5, ALL_AVOIDANCE, active=act)
    assert first.P.nnz and (first.P != second.P).nnz  # the same pattern, other numbers
    assert ClarabelBackend._layout(first) == ClarabelBackend._layout(second)
    reused = ClarabelBackend(tol=1e-8)
    assert reused.solve(first).ok
    a = reused.solve(second)
    assert reused.reuses(second)
    b = ClarabelBackend(tol=1e-8).solve(second)
    assert a.ok and b.ok
    # within the solver's accuracy along the flat directions (the old weights kept: ~1 apart)
    np.testing.assert_allclose(a.z, b.z, atol=2e-3)
    # a program without the term (trust above prox_below) is a new layout, not an update
    assert not reused.reuses(tr.program(nom, TRUST, ALL_AVOIDANCE, active=act))


@pytest.mark.parametrize("name", ["clarabel", "osqp"])
def test_a_reused_workspace_takes_the_new_quadratic_term(name):
    # min p / 2 x^2 - x subject to x <= 10: x = 1 / p; p from 1 to 4 with the same pattern
    import scipy.sparse as sp
    from rendezvous.planner.kernel.conic import ConicProgram

    def program(p: float) -> ConicProgram:
        return ConicProgram(P=sp.csc_matrix([[p]]), q=np.array([-1.0]),
                            A=sp.csc_matrix([[1.0]]), b=np.array([10.0]), zero=0, nonneg=1,
                            soc=[], pattern=("toy",))

    backend = make_backend(name, 1e-6)
    assert backend.solve(program(1.0)).z[0] == pytest.approx(1.0, abs=1e-3)
    assert backend.solve(program(4.0)).z[0] == pytest.approx(0.25, abs=1e-3)


def test_a_tolerance_set_on_a_workspace_holds_for_the_next_solves(case):
    s, tr, nom = case(n=3)
    program = tr.program(nom, TRUST, ALL_AVOIDANCE)
    backend = make_backend("clarabel", 1e-8)
    assert backend.has_tolerance and backend.tol == 1e-8
    tight = backend.solve(program)
    backend.set_tolerance(1e-2)  # the same workspace, updated in place
    loose = backend.solve(program)
    assert backend.tol == 1e-2 and loose.ok and loose.iterations < tight.iterations
    backend.set_tolerance(1e-8)
    again = backend.solve(program)
    assert again.iterations == tight.iterations
    np.testing.assert_allclose(again.z, tight.z, atol=1e-6)
    assert make_backend("cvxpy").tol is None
