"""The transcription of P5 and its convex subproblem P6: one object that owns its program.

`Transcription` composes the kernel's pieces (`rendezvous.planner.kernel`): the problem data of
one scenario and assignment, the variable layout and scaling, the static rows of the conic
program (built once), and the per-iteration assembly and the nonlinear evaluation around a
nominal. Solvers are plugged in elsewhere (`rendezvous.planner.solvers`).

Two forms of the same subproblem:
- hard (default): the linearized constraints hold exactly; a small, fast program.
- soft: the paper's penalized form: a virtual control (slack) on the linearized dynamics and
  slacks on the avoidance and energy rows, L1-penalized, so the subproblem is never infeasible.
  The SCP falls back to it when a hard subproblem is infeasible.

A transcription keeps no state between calls: the margins (`Clearance`) and the active set are
arguments, and `program` returns the rows it included (`ConicProgram.active_rows`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from rendezvous.planner import dynamics
from rendezvous.planner.kernel import evaluation
from rendezvous.planner.kernel.active_set import ActiveSet, active_avoidance, no_active_set
from rendezvous.planner.kernel.assembly import (
    CONTROL_MASK,
    STATE_MASK,
    assemble,
    build_static,
    linearize_dynamics,
)
from rendezvous.planner.kernel.clearance import (
    ENERGY_KINK_MARGIN,
    Clearance,
    chord_margins,
    refresh_margins,
)
from rendezvous.planner.kernel.conic import ConicProgram
from rendezvous.planner.kernel.layout import (
    AVOID_SLACK_SCALE,
    ENERGY_SLACK_SCALE,
    FORMATION_SCALE,
    STATE_SCALE,
    make_layout,
)
from rendezvous.planner.kernel.nominal import Nominal
from rendezvous.planner.kernel.options import (
    ALL_AVOIDANCE,
    NO_AVOIDANCE,
    OBJECTIVES,
    Avoid,
    TranscriptionOptions,
)
from rendezvous.planner.kernel.problem import problem_data
from rendezvous.planner.scenario import Scenario

__all__ = ["ALL_AVOIDANCE", "AVOID_SLACK_SCALE", "CONTROL_MASK", "ENERGY_KINK_MARGIN",
           "ENERGY_SLACK_SCALE", "FORMATION_SCALE", "NO_AVOIDANCE", "OBJECTIVES", "STATE_MASK",
           "STATE_SCALE", "ActiveSet", "Avoid", "Clearance", "ConicProgram", "Nominal",
           "Transcription", "TranscriptionOptions"]


class Transcription:
    """P5/P6 for one scenario and one assignment (points[i] = 0-based point of UAV i)."""

    def __init__(self, scenario: Scenario, points: tuple[int, ...],
                 options: TranscriptionOptions | None = None,
                 course_turns: np.ndarray | None = None) -> None:
        self.options = options or TranscriptionOptions()
        if self.options.objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {OBJECTIVES}")
        if self.options.discretization not in dynamics.DISCRETIZATIONS:
            raise ValueError(f"discretization must be one of {dynamics.DISCRETIZATIONS}")
        if not (self.options.prox_weight >= 0.0 and self.options.prox_below > 0.0):
            raise ValueError("prox_weight must be >= 0 and prox_below > 0")
        self.problem = problem_data(scenario, points, course_turns)
        self.layout = make_layout(self.problem, self.options.objective, self.options.soft)
        self.static = build_static(self.problem, self.layout, self.options)
        p, L = self.problem, self.layout
        # read-only views of the pieces, under the names the planner uses
        self.scenario, self.points = p.scenario, p.points
        self.N, self.K, self.K1, self.h, self.t = p.N, p.K, p.K1, p.h, p.t
        self.pairs, self.pair_need, self.n_obs = p.pairs, p.pair_need, p.n_obs
        self.obs_center, self.obs_radius, self.energy = p.obs_center, p.obs_radius, p.energy
        self.course_turns, self.state_lo, self.state_hi = p.course_turns, p.state_lo, p.state_hi
        self.ds, self.du, self.nz = L.ds, L.du, L.nz
        self.iS, self.iU, self.iF, self.iT = L.iS, L.iU, L.iF, L.iT
        self.b_slices, self.static_rows = self.static.b_slices, self.static.static_rows

    @property
    def terminal_targets(self) -> np.ndarray:
        """Terminal (h, V, chi, gamma) of each UAV (N, 4), chi at its multiple of 2 pi."""
        return self.problem.terminal_targets

    @property
    def no_clearance(self) -> Clearance:
        """Margins of zero: the constraints as the scenario states them (a new object)."""
        return Clearance.none(self.problem)

    # -- margins and the active set -------------------------------------------------------------
    def chord_margins(self, nom: Nominal) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return chord_margins(self.problem, nom)

    def refresh_margins(self, clearance: Clearance, nom: Nominal, trust: np.ndarray) -> Clearance:
        """The margins for the step from `nom` (see `kernel.clearance.refresh_margins`)."""
        return refresh_margins(self.problem, clearance, nom, trust, self.options.margin_freeze_trust)

    def active_avoidance(self, nom: Nominal, trust: np.ndarray,
                         clearance: Clearance | None = None) -> ActiveSet:
        """The avoidance rows the step from `nom` within `trust` can make active."""
        clearance = self.no_clearance if clearance is None else clearance
        return active_avoidance(self.problem, self.options, nom, trust, clearance)

    # -- the program ----------------------------------------------------------------------------
    def linearize_dynamics(self, nom: Nominal) -> tuple[np.ndarray, ...]:
        return linearize_dynamics(self.problem, self.options, nom)

    def program(self, nom: Nominal, trust: np.ndarray, avoid: Avoid,
                clearance: Clearance | None = None, active: ActiveSet | None = None,
                keep: ActiveSet | None = None) -> ConicProgram:
        """The convex subproblem around `nom` with trust region `trust` (6,), the avoidance
        half-spaces that `avoid` switches on and the margins `clearance` (none by default).
        `active`: the rows to include, when already chosen (else `active_avoidance`); `keep`: a
        superset of them (`ActiveSet.union`) whose other rows are laid out empty, to keep the
        solver's sparsity."""
        clearance = self.no_clearance if clearance is None else clearance
        if not (avoid.obstacles or avoid.separation):
            active, keep = no_active_set(self.problem), None
        elif active is None:
            active = self.active_avoidance(nom, trust, clearance)
        return assemble(self.static, self.problem, self.layout, self.options, nom, trust,
                        active.restricted(avoid), clearance, owner=id(self),
                        keep=None if keep is None else keep.restricted(avoid))

    def soft_twin(self) -> Transcription:
        """The soft form of this transcription, with its terminal course turns."""
        if self.options.soft:
            return self
        return Transcription(self.scenario, self.points, replace(self.options, soft=True),
                             self.course_turns)

    # -- packing --------------------------------------------------------------------------------
    def unpack(self, z: np.ndarray) -> Nominal:
        return self.layout.unpack(z)

    def slack_penalty(self, z: np.ndarray) -> float:
        """Weighted slack of a soft subproblem solution (0 in the hard form)."""
        return evaluation.slack_penalty(self.layout, self.options, z)

    # -- nonlinear evaluation -------------------------------------------------------------------
    def defects(self, S: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Nonlinear dynamics defects (N, K, 6) in SI units."""
        return evaluation.defects(self.problem, self.options, S, U)

    def control_cost(self, U: np.ndarray) -> float:
        return evaluation.control_cost(self.problem, self.options.objective, U)

    def violations(self, nom: Nominal, avoid: Avoid, clearance: Clearance | None = None
                   ) -> dict[str, np.ndarray]:
        """Nonlinear constraint violations at the nodes (>= 0, SI units)."""
        clearance = self.no_clearance if clearance is None else clearance
        return evaluation.violations(self.problem, self.options, nom, avoid, clearance)

    def merit(self, nom: Nominal, avoid: Avoid, clearance: Clearance | None = None,
              v: dict[str, np.ndarray] | None = None) -> float:
        """Nonlinear penalized cost; `v`: the nominal's `violations`, when already at hand."""
        v = self.violations(nom, avoid, clearance) if v is None else v
        return evaluation.merit(self.problem, self.options, nom, v)

    def linear_merit(self, z: np.ndarray) -> float:
        """The subproblem's model of `merit` at its solution z."""
        return evaluation.linear_merit(self.problem, self.layout, self.options, z)

