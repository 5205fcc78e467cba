"""--max-error never costs a margin: a simplified mission whose straight legs would cut into an
obstacle's margin or another UAV's planned separation is not simplified, and says why."""

from __future__ import annotations

import pytest
from rendezvous.mav.missions.build import MissionOptions, build_missions, simplification_faults
from rendezvous.planner.hierarchy import plan
from rendezvous.planner.scenario import load_scenario

from rendezvous.infra.resources import config_path


@pytest.fixture(scope="module")
def v_plan():
    p = plan(load_scenario(config_path("paper-v-j3cub.toml")))
    assert p.converged
    return p


@pytest.mark.parametrize("max_error", [5.0, 30.0, 60.0])
def test_simplified_missions_keep_every_margin(v_plan, max_error):
    every = build_missions(v_plan)
    assert simplification_faults(v_plan, every) == {}
    loose = build_missions(v_plan, MissionOptions(max_error=max_error))
    assert simplification_faults(v_plan, loose) == {}
    kept = {u: m.unsimplified for u, m in loose.items() if m.unsimplified}
    for uav, why in kept.items():
        assert len(loose[uav].nodes) == len(every[uav].nodes)
        assert "obstacle" in why or "apart" in why
        assert loose[uav].metadata()["unsimplified"] == why
    simplified = [u for u, m in loose.items() if not m.unsimplified]
    assert all(len(loose[u].nodes) < len(every[u].nodes) for u in simplified)
    if max_error >= 30.0:
        assert kept, "at 30 m and more, a leg would cut an obstacle's margin without the check"


def test_the_check_sees_a_cut_corner(v_plan):
    """The check itself: straight legs over every other ten nodes cut the margins somewhere."""
    missions = build_missions(v_plan, MissionOptions(max_error=60.0, max_time_error=30.0))
    from dataclasses import replace

    from rendezvous.mav.missions.build import PlannedWaypoint

    crude = {}
    for u, m in missions.items():
        planned = [w for w in build_missions(v_plan)[u].planned if w.node is None or w.node % 10 == 0
                   or w.node == v_plan.scenario.intervals]
        crude[u] = replace(m, planned=[PlannedWaypoint(w.seq, w.t, w.node, w.kind) for w in planned],
                           options=replace(m.options, max_error=60.0))
    assert simplification_faults(v_plan, crude)
