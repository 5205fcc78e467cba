"""Assignment: exhaustive enumeration equals the Hungarian method; k-best order; the paper cases."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from rendezvous.planner.assignment import (
    assign,
    cost_matrix,
    k_best,
    solve_enumerate,
    solve_hungarian,
    turning_radii,
)
from rendezvous.planner.dubins import shortest_path
from rendezvous.planner.scenario import load_scenario

from rendezvous.infra.errors import InputError
from rendezvous.testing.generate import ring_scenario


def test_hungarian_equals_enumerate_on_random_instances():
    rng = np.random.default_rng(3)
    for trial in range(120):
        n = int(rng.integers(1, 9))
        if trial % 2:
            lengths = rng.uniform(100.0, 5000.0, (n, n))
        else:  # real Dubins cost matrices from random scenarios
            lengths = cost_matrix(ring_scenario(n, seed=trial)).lengths
        pe, ce = solve_enumerate(lengths)
        ph, ch = solve_hungarian(lengths)
        assert ce == pytest.approx(ch, rel=1e-12, abs=1e-9)
        assert sorted(pe) == list(range(n)) and sorted(ph) == list(range(n))
        assert sum(lengths[i, j] for i, j in enumerate(pe)) == pytest.approx(ce)


def test_enumerate_refuses_more_than_ten_with_a_clear_message():
    with pytest.raises(InputError) as err:
        solve_enumerate(np.ones((11, 11)))
    assert "N <= 10" in str(err.value) and "hungarian" in str(err.value)


def test_cost_matrix_entries_are_dubins_lengths_to_zone_points(configs):
    s = load_scenario(configs / "paper-v.toml")
    c = cost_matrix(s)
    assert np.allclose(turning_radii(s), 180.0)  # 30^2 / 5
    for i, j in [(0, 0), (2, 5), (6, 3)]:
        u = s.uavs[i]
        goal = (4000.0 + s.formation.offsets[j, 0], 2500.0 + s.formation.offsets[j, 1], 0.0)
        p = shortest_path((u.position[0], u.position[1], u.course), goal, 180.0)
        assert c.lengths[i, j] == pytest.approx(p.length)
        assert c.path(i, j).word == p.word


def test_k_best_lists_assignments_in_order_without_repeats():
    rng = np.random.default_rng(5)
    for n in (3, 4, 5):
        s = ring_scenario(n, seed=n)
        lengths = cost_matrix(s).lengths + rng.uniform(0, 1e-3, (n, n))
        ranked = k_best(s, 10)
        totals = [a.total_length for a in ranked]
        assert totals == sorted(totals)
        assert len({a.points for a in ranked}) == len(ranked)
        brute = sorted(sum(cost_matrix(s).lengths[i, p[i]] for i in range(n))
                       for p in itertools.permutations(range(n)))
        assert np.allclose(totals, brute[: len(totals)])
        del lengths


@pytest.mark.parametrize("name, expected", [
    ("paper-v", [4, 2, 3, 1, 7, 6, 5]),
    ("paper-line", [1, 6, 3, 4, 5, 2, 7]),
    ("paper-column", [6, 2, 5, 7, 1, 4, 3]),
])
def test_paper_cases(configs, name, expected):
    s = load_scenario(configs / f"{name}.toml")
    a = assign(s)
    b = assign(s, "enumerate")
    assert [p + 1 for p in a.points] == expected == [p + 1 for p in b.points]


def test_cli_assign_writes_json_and_png(configs, tmp_path, run_cli):
    import json

    code, out, err = run_cli("assign", configs / "paper-v.toml", "--out", tmp_path)
    assert code == 0, err
    data = json.loads((tmp_path / "assignment.json").read_text())
    assert data["assignment"][0] == {"uav": 1, "point": 4}
    assert len(data["cost_matrix"]) == 7 and len(data["cost_matrix"][0]) == 7
    assert data["total_length"] == pytest.approx(sum(
        data["cost_matrix"][k][a["point"] - 1] for k, a in enumerate(data["assignment"])))
    assert (tmp_path / "assignment.png").stat().st_size > 10_000
    assert "RSL" in out and "total Dubins length" in out


def test_cli_refuses_enumerate_above_ten_uavs(tmp_path, run_cli):
    from rendezvous.testing.generate import ring_scenario_dict
    from tests.planner.test_scenario import _dump

    path = tmp_path / "ring11.toml"
    path.write_text(_dump(ring_scenario_dict(11, seed=2)))
    code, _, err = run_cli("assign", path, "--out", tmp_path / "out", "--solver", "enumerate")
    assert code == 2 and "N <= 10" in err and "Traceback" not in err
    assert not (tmp_path / "out" / "assignment.json").exists()
    code, out, _ = run_cli("assign", path, "--out", tmp_path / "out")
    assert code == 0 and "total Dubins length" in out


def test_a_point_that_cannot_be_reached_in_time_is_avoided(configs):
    from dataclasses import replace

    from rendezvous.planner.assignment import UNREACHABLE_COST, time_penalty

    s = load_scenario(configs / "paper-v.toml")
    c = cost_matrix(s)
    assert not np.any(c.penalty)  # 80 s at 40 m/s reaches every point
    reach = s.rendezvous_time * s.limits.planning_speed[1]
    # a synthetic pair: the shortest total sends UAV 2 to a point 50 m too far to reach in time
    lengths = np.array([[100.0, reach - 100.0], [reach - 900.0, reach + 50.0]])
    small = replace(c, lengths=lengths, penalty=time_penalty(s, lengths))
    assert small.penalty[1, 1] == pytest.approx(UNREACHABLE_COST + 500.0)
    two = s.first(2)
    assert solve_hungarian(lengths)[0] == (0, 1)  # by length alone
    a = assign(two, "hungarian", small)
    assert a.points == (1, 0) and a.total_length == pytest.approx(2 * reach - 1000.0)
    assert assign(two, "enumerate", small).points == (1, 0)
    assert k_best(two, 2, small)[0].points == (1, 0)
