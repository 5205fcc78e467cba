"""Trust-region rules: interchangeable strategies behind a registry (`TRUST_RULES`).

A rule sees what one SCP step measured (`StepMeasure`) and returns the next trust region and
whether the step's solution becomes the nominal (`TrustDecision`). Rules keep no state.
- "paper" (the default): every subproblem solution becomes the nominal, and L shrinks whenever
  that solution satisfies the linearized constraints (and when a step made the penalized merit
  worse, so an unsolvable case cannot cycle);
- "ratio": the ratio of actual to predicted decrease of the penalized merit decides: reject and
  shrink when the step made things worse, shrink when the model was poor, grow (up to L0) when it
  was good and the step reached the trust region's edge.
Add a rule: a class with `name`, `create(shrink)` and `update`, registered in `TRUST_RULES`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np


@dataclass(frozen=True, eq=False)
class StepMeasure:
    """What one step measured, in the terms the rules decide on."""

    trust: np.ndarray  # (6,) the trust region the step was taken in
    trust0: np.ndarray  # (6,) the initial trust region L0
    merit_old: float  # penalized merit at the nominal
    merit_model: float  # the subproblem's model of the merit at its solution
    rho: float  # actual over predicted decrease of the merit
    slack: float  # weighted slack of the solution (0 in the hard form)
    reach: float  # max |step| / trust over the components; 1: the edge of the trust region
    soft_streak: int  # consecutive steps that needed the soft form, this one included

    @property
    def predicted(self) -> float:
        return self.merit_old - self.merit_model


@dataclass(frozen=True, eq=False)
class TrustDecision:
    trust: np.ndarray  # the next trust region
    accept: bool  # the step's solution becomes the nominal


class TrustRule:
    """The interface: `update` maps a step's measure to the next trust region."""

    name: ClassVar[str] = "base"

    @classmethod
    def create(cls, shrink: float) -> TrustRule:  # pragma: no cover - interface
        raise NotImplementedError

    def update(self, m: StepMeasure) -> TrustDecision:  # pragma: no cover - interface
        raise NotImplementedError


@dataclass(frozen=True)
class PaperRule(TrustRule):
    """Every solution becomes the nominal; L shrinks when it meets the linearized constraints
    (always, in the hard form), and also when the step made the penalized merit worse."""

    name: ClassVar[str] = "paper"
    shrink: float = 0.6  # the paper: 0.5
    streak: int = 3  # soft steps in a row after which the case may be infeasible
    streak_shrink: float = 0.3  # then shrink fast so that the next assignment can be tried

    @classmethod
    def create(cls, shrink: float) -> PaperRule:
        return cls(shrink=shrink)

    def update(self, m: StepMeasure) -> TrustDecision:
        trust = m.trust
        if m.slack < 1e-6 * max(1.0, abs(m.merit_model)) or m.rho < 0.0:
            trust = trust * self.shrink
        elif m.soft_streak >= self.streak:
            trust = trust * self.streak_shrink
        return TrustDecision(trust=trust, accept=True)


@dataclass(frozen=True)
class RatioRule(TrustRule):
    """Reject and shrink when the step made the merit worse, shrink when the model was poor,
    grow (up to L0) when it was good and reached the edge. Shrinks relative to the step actually
    taken, so that a trust region much larger than the steps does not cost one rejected
    iteration per halving."""

    name: ClassVar[str] = "ratio"
    reject_below: float = 1e-4
    poor_below: float = 0.25
    good_above: float = 0.75
    shrink: float = 0.5
    grow: float = 2.0

    @classmethod
    def create(cls, shrink: float) -> RatioRule:
        """`shrink` is the paper rule's factor; this rule keeps its own."""
        return cls()

    def update(self, m: StepMeasure) -> TrustDecision:
        trust = m.trust
        predicted = m.predicted
        if predicted > 1e-9 * max(1.0, abs(m.merit_old)) and m.rho < self.reject_below:
            return TrustDecision(trust=trust * self.shrink * max(m.reach, 1e-3), accept=False)
        if m.rho < self.poor_below:
            trust = trust * self.shrink * max(m.reach, 1e-3)
        elif m.rho > self.good_above and m.reach > 0.99:
            trust = np.minimum(trust * self.grow, m.trust0)
        return TrustDecision(trust=trust, accept=True)


TRUST_RULES: dict[str, type[TrustRule]] = {"ratio": RatioRule, "paper": PaperRule}


def make_trust_rule(name: str, shrink: float = 0.6) -> TrustRule:
    """The rule registered as `name`; `shrink` is the "paper" rule's factor."""
    try:
        return TRUST_RULES[name].create(shrink)
    except KeyError:
        raise ValueError(f"trust_rule must be one of {tuple(TRUST_RULES)}") from None
