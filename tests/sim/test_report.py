"""The verification report's measurements on flight logs whose answers are known: the plan's own
continuous trajectories taken as the flown tracks, then moved in time and space on purpose."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest
from rendezvous.planner.scenario import VerifyConfig, load_scenario
from rendezvous.sim.flightlog import FIELDS, FlightLog
from rendezvous.sim.report import (
    REPORT_FORMAT,
    check_lines,
    closest_approach,
    failure_lines,
    flight_report,
    formation_residuals,
    planned_track,
)

from rendezvous.infra.output import write_json

CONTRACT_KEYS = {"format", "pass", "checks", "arrival_time_s", "arrival_spread_s", "formation_error_m",
                 "min_separation_m", "min_obstacle_clearance_m", "tracking_error_m", "wall_time_s"}


@pytest.fixture(scope="module")
def plan(configs_dir):
    """The planner's converged plan of the paper V J3Cub case (about 1.5 s)."""
    from rendezvous.planner.hierarchy import PlanOptions

    from rendezvous.workflows.plan import run_plan

    sc = load_scenario(configs_dir / "paper-v-j3cub.toml")
    p = run_plan(sc, PlanOptions(), quiet=True)
    assert p.converged
    return p


@pytest.fixture(scope="module")
def configs_dir():
    from pathlib import Path

    return Path(__file__).resolve().parents[2] / "configs"


@pytest.fixture(scope="module")
def track(plan):
    return planned_track(plan, 0.02)


def log_from(t, positions, uavs, reached=None):
    """A FlightLog of full-rate positions (M, N, 3); samples left empty (the report uses positions)."""
    return FlightLog(uavs=tuple(uavs), rate=50.0, sample_rate=10.0,
                     samples=np.zeros((0, len(FIELDS))), t=np.asarray(t, dtype=float),
                     positions=np.asarray(positions, dtype=float), reached=reached or {})


def flown_as_planned(plan, track, extra=12.0):
    """The planned tracks to t_f, then straight on at the final velocity for `extra` seconds."""
    t_plan, s = track
    dt = t_plan[1] - t_plan[0]
    t_more = t_plan[-1] + dt * np.arange(1, int(round(extra / dt)) + 1)
    p = [s[:, :, :3]]
    v = np.stack([s[:, -1, 3] * np.cos(s[:, -1, 4]), s[:, -1, 3] * np.sin(s[:, -1, 4]),
                  np.zeros(len(s))], axis=-1)
    p.append(s[:, -1:, :3] + v[:, None, :] * (t_more - t_plan[-1])[None, :, None])
    pos = np.concatenate(p, axis=1).transpose(1, 0, 2)  # (M, N, 3)
    return np.concatenate([t_plan, t_more]), pos


def test_plan_flown_exactly_passes_with_exact_figures(plan, track):
    t, p = flown_as_planned(plan, track)
    ids = [tr.id for tr in plan.trajectories]
    r = flight_report(plan, log_from(t, p, ids), planned=track)
    assert CONTRACT_KEYS <= set(r)
    assert r["format"] == REPORT_FORMAT
    tf = plan.scenario.rendezvous_time
    goal_err = max(np.linalg.norm(track[1][i, -1, :3] - tr.states[-1, :3])
                   for i, tr in enumerate(plan.trajectories))
    for u in ids:  # the flown track passes (within the re-integration error) its rendezvous point at t_f
        assert abs(r["arrival_time_s"][str(u)] - tf) < 0.05 + goal_err / 25.0
        assert r["tracking_error_m"][str(u)]["max"] < 1e-9
    assert set(r["checks"]) == {"arrival_spread", "formation_error", "separation", "obstacle_clearance"}
    # formation residuals are those of the re-integrated ends
    offs = plan.scenario.formation.offsets[[tr.point - 1 for tr in plan.trajectories]]
    want = formation_residuals(track[1][:, -1, :3], offs)
    assert r["formation_error_m"]["max"] == pytest.approx(want.max(), abs=1e-9)
    assert r["formation_error_m"]["rms"] == pytest.approx(math.sqrt(np.mean(want**2)), abs=1e-9)
    # separation: brute force over every pair and sample
    d = np.linalg.norm(p[:, :, None] - p[:, None, :], axis=-1)
    d[:, np.arange(len(ids)), np.arange(len(ids))] = np.inf
    assert r["min_separation_m"]["value"] == pytest.approx(d.min())
    m = np.unravel_index(np.argmin(d), d.shape)
    assert r["min_separation_m"]["t_s"] == pytest.approx(t[m[0]])
    assert sorted(r["min_separation_m"]["uavs"]) == sorted([ids[m[1]], ids[m[2]]])
    for name, c in r["checks"].items():
        assert c["pass"] == (c["value"] >= c["limit"] if name in ("separation", "obstacle_clearance")
                             else c["value"] <= c["limit"]), name
    assert r["pass"] == all(c["pass"] for c in r["checks"].values())


def test_late_uav_fails_the_arrival_spread_and_is_named(plan, track):
    t, p = flown_as_planned(plan, track)
    ids = [tr.id for tr in plan.trajectories]
    late = 3
    k = 35  # 0.7 s at 50 Hz: UAV index 3 flies its path 0.7 s late
    p2 = p.copy()
    p2[k:, late] = p[:-k, late]
    p2[:k, late] = p[0, late]
    base = flight_report(plan, log_from(t, p, ids), planned=track)
    r = flight_report(plan, log_from(t, p2, ids), VerifyConfig(arrival_spread=0.5), planned=track)
    u = str(ids[late])
    assert r["arrival_time_s"][u] - base["arrival_time_s"][u] == pytest.approx(0.7, abs=0.01)
    assert not r["checks"]["arrival_spread"]["pass"] and not r["pass"]
    assert "arrival_spread" in r["failed"]
    text = " ".join(failure_lines(r))
    assert "arrival spread" in text and f"UAV {u}" in text


def test_formation_error_ignores_a_common_translation_and_sees_a_swap(plan, track):
    t, p = flown_as_planned(plan, track)
    ids = [tr.id for tr in plan.trajectories]
    base = flight_report(plan, log_from(t, p, ids), planned=track)
    moved = flight_report(plan, log_from(t, p + np.array([37.0, -21.0, 4.0]), ids), planned=track)
    assert moved["formation_error_m"]["max"] == pytest.approx(base["formation_error_m"]["max"], abs=1e-6)
    # two UAVs at each other's place in the formation: the flown positions are unchanged, the
    # assignment says otherwise
    swapped = copy.deepcopy(plan)
    a, b = swapped.trajectories[0], swapped.trajectories[1]
    a.point, b.point = b.point, a.point
    r = flight_report(swapped, log_from(t, p, ids), planned=track)
    gap = np.linalg.norm(plan.scenario.formation.offsets[a.point - 1]
                         - plan.scenario.formation.offsets[b.point - 1])
    assert r["formation_error_m"]["max"] > 0.4 * gap
    assert not r["checks"]["formation_error"]["pass"]
    assert any(line.startswith("formation error") for line in failure_lines(r))


def test_separation_and_obstacle_checks_catch_a_uav_pushed_into_trouble(plan, track):
    t, p = flown_as_planned(plan, track)
    ids = [tr.id for tr in plan.trajectories]
    sc = plan.scenario
    # push UAV index 1 to within 40 m of UAV index 0 at t = 30 s, for one sample
    k = int(np.searchsorted(t, 30.0))
    p2 = p.copy()
    p2[k, 1] = p[k, 0] + np.array([40.0, 0.0, 0.0])
    r = flight_report(plan, log_from(t, p2, ids), planned=track)
    assert r["min_separation_m"]["value"] == pytest.approx(40.0)
    assert sorted(r["min_separation_m"]["uavs"]) == sorted(ids[:2])
    assert r["min_separation_m"]["t_s"] == pytest.approx(t[k])
    assert not r["checks"]["separation"]["pass"]
    assert r["checks"]["separation"]["limit"] == sc.separation
    # one sample 10 m inside obstacle 3
    ob = sc.obstacles[2]
    p3 = p.copy()
    p3[k, 4, :2] = np.array(ob.center) + np.array([ob.radius - 10.0, 0.0])
    r = flight_report(plan, log_from(t, p3, ids), planned=track)
    assert r["min_obstacle_clearance_m"] == pytest.approx(-10.0)
    assert r["obstacle_clearance_at"] == {"uav": ids[4], "obstacle": 3, "t_s": pytest.approx(t[k])}
    assert not r["checks"]["obstacle_clearance"]["pass"]
    assert "obstacle 3" in " ".join(failure_lines(r))
    # thresholds from [verify]: a separation limit of 30 m lets the 40 m pass
    r = flight_report(plan, log_from(t, p2, ids), VerifyConfig(separation=30.0), planned=track)
    assert r["checks"]["separation"] == {"value": pytest.approx(40.0), "limit": 30.0, "pass": True}


def test_rendezvous_reached_counts_the_reached_events(plan, track):
    t, p = flown_as_planned(plan, track)
    ids = [tr.id for tr in plan.trajectories]
    seqs = {u: 40 for u in ids}
    reached = {u: [(0.0, 1, 0.0), (80.0, 40, 1.5)] for u in ids}
    reached[ids[2]] = [(0.0, 1, 0.0)]
    r = flight_report(plan, log_from(t, p, ids, reached), rendezvous_seqs=seqs, planned=track)
    c = r["checks"]["rendezvous_reached"]
    assert (c["value"], c["limit"], c["pass"]) == (len(ids) - 1, len(ids), False)
    assert r["uavs"][str(ids[2])]["rendezvous_reached_s"] is None
    assert r["uavs"][str(ids[0])]["rendezvous_reached_s"] == 80.0
    assert f"UAV {ids[2]}" in " ".join(failure_lines(r))


def test_closest_approach_is_interpolated_between_samples():
    # a straight pass at 30 m/s sampled every 0.5 s: the point 5 m off the line is passed at 10.237 s
    t = np.arange(0.0, 20.0, 0.5)
    p = np.column_stack([30.0 * t, np.zeros_like(t), np.zeros_like(t)])
    when, dist = closest_approach(t, p, np.array([307.1, 5.0, 0.0]))
    assert when == pytest.approx(307.1 / 30.0, abs=1e-9)
    assert dist == pytest.approx(5.0, abs=1e-9)


def test_report_is_json_without_infinities_and_lines_name_every_check(plan, track, tmp_path):
    t, p = flown_as_planned(plan, track)
    one = plan.scenario.first(1)
    from rendezvous.planner.plan_io import Plan, Trajectory

    tr = plan.trajectories[0]
    single = Plan(scenario=one.with_changes(obstacles=()), status="converged", objective=0.0,
                  trajectories=[Trajectory(tr.id, 1, tr.t, tr.states, tr.controls)])
    r = flight_report(single, log_from(t, p[:, :1], [plan.trajectories[0].id]),
                      planned=(track[0], track[1][:1]))
    assert r["checks"]["separation"]["pass"] and r["checks"]["obstacle_clearance"]["pass"]
    write_json(tmp_path / "report.json", r)
    back = json.loads((tmp_path / "report.json").read_text())
    assert back["min_separation_m"]["value"] is None and back["min_obstacle_clearance_m"] is None
    lines = check_lines(back)
    assert [ln.split()[0] for ln in lines] == list(back["checks"])
