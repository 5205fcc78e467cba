"""The trust-region rules: each decision of the "paper" and "ratio" rules, and the registry."""

from __future__ import annotations

import numpy as np
import pytest
from rendezvous.planner.kernel.trust import (
    TRUST_RULES,
    PaperRule,
    RatioRule,
    StepMeasure,
    make_trust_rule,
)

L0 = np.array([2000.0, 2000.0, 200.0, 20.0, 6.0, 3.0])


def step(trust=L0 / 4, rho=0.5, slack=0.0, reach=0.5, streak=0, old=100.0, model=90.0):  # noqa: ANN001, ANN201
    return StepMeasure(trust=trust, trust0=L0, merit_old=old, merit_model=model, rho=rho,
                       slack=slack, reach=reach, soft_streak=streak)


def test_registry_and_factory():
    assert set(TRUST_RULES) == {"paper", "ratio"}
    assert make_trust_rule("paper", 0.7) == PaperRule(shrink=0.7)
    assert make_trust_rule("ratio", 0.7) == RatioRule()  # the paper rule's factor is not its own
    assert all(TRUST_RULES[name].name == name for name in TRUST_RULES)
    with pytest.raises(ValueError, match="trust_rule must be one of"):
        make_trust_rule("dogleg")


def test_paper_rule_shrinks_when_the_linearized_constraints_hold_or_the_merit_got_worse():
    rule = PaperRule(shrink=0.6)
    m = step()
    d = rule.update(m)
    assert d.accept and np.allclose(d.trust, m.trust * 0.6)
    assert np.array_equal(m.trust, L0 / 4)  # the measure's array is not changed
    assert np.allclose(rule.update(step(slack=5.0, rho=-0.1)).trust, L0 / 4 * 0.6)
    kept = rule.update(step(slack=5.0, rho=0.3, streak=2))
    assert kept.accept and np.array_equal(kept.trust, L0 / 4)  # slack needed: keep L
    fast = rule.update(step(slack=5.0, rho=0.3, streak=3))
    assert np.allclose(fast.trust, L0 / 4 * 0.3)  # may be infeasible: end soon


def test_ratio_rule_rejects_shrinks_keeps_and_grows():
    rule = RatioRule()
    bad = rule.update(step(rho=-1.0, reach=0.4))
    assert not bad.accept and np.allclose(bad.trust, L0 / 4 * 0.5 * 0.4)
    poor = rule.update(step(rho=0.1, reach=0.4))
    assert poor.accept and np.allclose(poor.trust, L0 / 4 * 0.5 * 0.4)
    fair = rule.update(step(rho=0.5, reach=1.0))
    assert fair.accept and np.array_equal(fair.trust, L0 / 4)
    good = rule.update(step(rho=0.9, reach=1.0))
    assert np.allclose(good.trust, L0 / 2)
    capped = rule.update(step(trust=L0 * 0.8, rho=0.9, reach=1.0))
    assert np.array_equal(capped.trust, L0)  # never beyond L0
    inside = rule.update(step(rho=0.9, reach=0.5))
    assert np.array_equal(inside.trust, L0 / 4)  # the step did not reach the edge
    # no decrease predicted: nothing to reject
    assert rule.update(step(rho=-1.0, model=100.0)).accept
