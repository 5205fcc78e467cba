"""Convex solver backends for the SCP subproblems: one small class per solver behind a registry.

Every backend takes a `rendezvous.planner.kernel.conic.ConicProgram` (Clarabel's conic form) and
returns a `SolveResult`. Backends keep their workspace between iterations and only update numbers when
the sparsity pattern is unchanged (Clarabel's and OSQP's `update`).
- "clarabel": interior point, handles both objectives (SOCP and QP); the default.
- "osqp": ADMM, for the quadratic "energy" objective only (no cones: the zone as a polygon);
  far slower than Clarabel on these subproblems (docs/planner.md), an alternative, not the
  default.
- "cvxpy": the same program handed to cvxpy (any of its installed solvers, CLARABEL by default);
  slower, an independent path used to cross-check the direct backends.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from rendezvous.planner.kernel.conic import ConicProgram


@dataclass
class SolveResult:
    z: np.ndarray | None
    status: str  # "solved", "solved_inaccurate", "infeasible", "max_iterations", "error: ..."
    solve_time: float  # s, wall time of the solve call (set-up included)
    iterations: int = 0

    @property
    def ok(self) -> bool:
        return self.z is not None and self.status in ("solved", "solved_inaccurate")


class Backend:
    name = "base"
    supports_cones = True
    has_tolerance = False  # its constructor takes `tol`
    tol: float | None = None  # its accuracy, where it has one

    def solve(self, program: ConicProgram) -> SolveResult:  # pragma: no cover - interface
        raise NotImplementedError

    def set_tolerance(self, tol: float) -> None:
        """Solve the next programs to the accuracy `tol` (ignored without `has_tolerance`)."""

    @staticmethod
    def _layout(program: ConicProgram) -> tuple:
        """What a kept workspace must match for its numbers alone to be updated."""
        return program.pattern, program.A.shape, program.A.nnz, program.P.nnz


class ClarabelBackend(Backend):
    name = "clarabel"
    has_tolerance = True

    def __init__(self, tol: float = 1e-5, max_iter: int = 100, refine: bool = False) -> None:
        import clarabel

        self._clarabel = clarabel
        self.tol = tol
        self.settings = clarabel.DefaultSettings()
        self.settings.verbose = False
        self.settings.presolve_enable = False  # keeps the data updatable in place
        self.settings.input_sparse_dropzeros = False
        self.settings.tol_gap_abs = tol
        self.settings.tol_gap_rel = tol
        self.settings.tol_feas = tol
        self.settings.max_iter = max_iter
        self.settings.max_threads = 1  # threads spin and lose on a busy 2-core machine
        self.settings.direct_solve_method = "qdldl"  # "auto" picks a slower supernodal solver here
        self.settings.iterative_refinement_enable = refine  # off: more, but much cheaper, steps
        self._solver = None
        self._pattern: tuple | None = None

    def set_tolerance(self, tol: float) -> None:
        """The gap and feasibility tolerances of the next solves; the workspace is kept."""
        if tol == self.tol:
            return
        self.tol = tol
        self.settings.tol_gap_abs = self.settings.tol_gap_rel = self.settings.tol_feas = tol
        if self._solver is not None:
            self._solver.update(settings=self.settings)

    def reuses(self, program: ConicProgram) -> bool:
        """The workspace is updated in place for `program` (no new set-up)."""
        return self._solver is not None and self._pattern == self._layout(program)

    def _cones(self, program: ConicProgram) -> list:
        c = self._clarabel
        cones = []
        if program.zero:
            cones.append(c.ZeroConeT(program.zero))
        if program.nonneg:
            cones.append(c.NonnegativeConeT(program.nonneg))
        cones += [c.SecondOrderConeT(d) for d in program.soc]
        return cones

    def solve(self, program: ConicProgram) -> SolveResult:
        t0 = time.perf_counter()
        pattern = self._layout(program)
        P = sp.triu(program.P, format="csc")
        if self._solver is not None and self._pattern == pattern:
            # an equal pattern lays the nonzeros out alike: their values are enough (P's too:
            # the proximal term changes them with the trust region)
            extra = {"P": P.data} if P.nnz else {}
            self._solver.update(q=program.q, A=program.A.data, b=program.b, **extra)
        else:
            self._solver = self._clarabel.DefaultSolver(P, program.q, program.A, program.b,
                                                        self._cones(program), self.settings)
            self._pattern = pattern
        sol = self._solver.solve()
        status = str(sol.status)
        name = {"Solved": "solved", "AlmostSolved": "solved_inaccurate",
                "PrimalInfeasible": "infeasible", "AlmostPrimalInfeasible": "infeasible",
                "DualInfeasible": "unbounded", "MaxIterations": "max_iterations",
                "MaxTime": "max_time", "InsufficientProgress": "solved_inaccurate",
                "NumericalError": "error: numerical"}.get(status, status.lower())
        z = np.asarray(sol.x) if name in ("solved", "solved_inaccurate", "max_iterations") else None
        if name == "max_iterations":
            name = "solved_inaccurate"
        return SolveResult(z=z, status=name, solve_time=time.perf_counter() - t0,
                           iterations=int(sol.iterations))


class OsqpBackend(Backend):
    name = "osqp"
    supports_cones = False
    has_tolerance = True

    def __init__(self, tol: float = 1e-5, max_iter: int = 100000) -> None:
        import osqp

        self._osqp = osqp
        self.tol = tol
        self.max_iter = max_iter
        self._solver = None
        self._pattern: tuple | None = None

    def set_tolerance(self, tol: float) -> None:
        """The absolute and relative tolerances of the next solves; the workspace is kept."""
        if tol == self.tol:
            return
        self.tol = tol
        if self._solver is not None:
            self._solver.update_settings(eps_abs=tol, eps_rel=tol)

    def solve(self, program: ConicProgram) -> SolveResult:
        if program.soc:
            raise ValueError("OSQP solves quadratic programs only: use --objective energy with "
                             "the zone as a polygon (TranscriptionOptions.zone_polygon), or "
                             "--solver clarabel")
        t0 = time.perf_counter()
        lo = np.concatenate([program.b[:program.zero], np.full(program.nonneg, -np.inf)])
        hi = program.b[: program.zero + program.nonneg]
        A = program.A
        P = sp.triu(program.P, format="csc")
        pattern = self._layout(program)
        if self._solver is not None and self._pattern == pattern:
            # P's numbers too: the proximal term changes them with the trust region
            self._solver.update(q=program.q, l=lo, u=hi, Ax=A.data, Px=P.data)
        else:
            self._solver = self._osqp.OSQP()
            self._solver.setup(P=P, q=program.q, A=A, l=lo, u=hi, verbose=False, eps_abs=self.tol,
                               eps_rel=self.tol, max_iter=self.max_iter, polishing=True,
                               warm_starting=True, adaptive_rho=True)
            self._pattern = pattern
        res = self._solver.solve()
        status = str(res.info.status).lower()
        ok = status.startswith("solved")
        name = "solved" if status == "solved" else ("solved_inaccurate" if ok else status)
        return SolveResult(z=np.asarray(res.x) if ok else None, status=name,
                           solve_time=time.perf_counter() - t0, iterations=int(res.info.iter))


class CvxpyBackend(Backend):
    name = "cvxpy"

    def __init__(self, solver: str = "CLARABEL") -> None:
        self.solver = solver

    def solve(self, program: ConicProgram) -> SolveResult:
        import cvxpy as cp

        t0 = time.perf_counter()
        n = program.A.shape[1]
        z = cp.Variable(n)
        A = program.A.tocsr()
        b = program.b
        nz, nn = program.zero, program.nonneg
        cons = [A[:nz] @ z == b[:nz], A[nz:nz + nn] @ z <= b[nz:nz + nn]]
        row = nz + nn
        for d in program.soc:
            s = b[row:row + d] - A[row:row + d] @ z
            cons.append(cp.SOC(s[0], s[1:]))
            row += d
        obj = program.q @ z
        if program.P.nnz:
            obj = obj + 0.5 * cp.quad_form(z, cp.psd_wrap(program.P))
        prob = cp.Problem(cp.Minimize(obj), cons)
        try:
            prob.solve(solver=self.solver)
        except cp.error.SolverError as exc:
            return SolveResult(None, f"error: {exc}", time.perf_counter() - t0)
        status = {"optimal": "solved", "optimal_inaccurate": "solved_inaccurate"}.get(
            prob.status, prob.status)
        value = None if z.value is None else np.asarray(z.value)
        return SolveResult(value, status, time.perf_counter() - t0)


SOLVERS: dict[str, type[Backend]] = {"clarabel": ClarabelBackend, "osqp": OsqpBackend,
                                     "cvxpy": CvxpyBackend}


def make_backend(name: str, tol: float | None = None) -> Backend:
    """The backend registered as `name`; `tol` its accuracy where it has one (`has_tolerance`)."""
    try:
        cls = SOLVERS[name]
    except KeyError:
        raise ValueError(f"unknown solver {name!r}; expected one of {', '.join(SOLVERS)}") from None
    return cls(tol=tol) if tol is not None and cls.has_tolerance else cls()
