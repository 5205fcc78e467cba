"""Statuses of the planning stages, as enums whose values are exactly the strings in plan.json.

`ScpStatus` is what `rendezvous.planner.scp.solve_scp` returns:
- "converged": (34) held and every constraint of P5 is satisfied at the nodes;
- "max_iterations": the iteration limit came first (or (34) held with a constraint still broken);
- "trust_region_collapsed": the trust region shrank below 1e-6 L0 without convergence;
- "solver_failed": the convex solver failed four times in a row.
`PlanStatus` is a plan's (`Plan.status`, plan.json "status", and each attempt's "status"): the
SCP's statuses, and
- "fine_check_failed": the SCP converged but the re-integrated plan breaks a constraint between
  the nodes after every repair round;
- "initial-guess": the initial guess packaged as a plan (`guess_plan`), not a rendezvous plan;
- "synthetic": a generated test plan, not a rendezvous plan;
- "flyable": an in-flight replan (`rendezvous.planner.replan`) that meets every constraint within
  the replanning tolerances without passing the planner's convergence test.
Both compare equal to their strings (`enum.StrEnum`), and their repr is the string's, so that
messages quoting a status read as before.
"""

from __future__ import annotations

from enum import StrEnum


class _JsonStatus(StrEnum):
    def __repr__(self) -> str:
        return repr(self.value)


class ScpStatus(_JsonStatus):
    CONVERGED = "converged"
    MAX_ITERATIONS = "max_iterations"
    TRUST_REGION_COLLAPSED = "trust_region_collapsed"
    SOLVER_FAILED = "solver_failed"


class PlanStatus(_JsonStatus):
    CONVERGED = "converged"
    MAX_ITERATIONS = "max_iterations"
    TRUST_REGION_COLLAPSED = "trust_region_collapsed"
    SOLVER_FAILED = "solver_failed"
    FINE_CHECK_FAILED = "fine_check_failed"
    INITIAL_GUESS = "initial-guess"
    SYNTHETIC = "synthetic"
    FLYABLE = "flyable"

    @classmethod
    def of(cls, status: ScpStatus) -> PlanStatus:
        """The plan status that an SCP status carries over to."""
        return cls(status.value)
