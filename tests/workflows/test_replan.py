"""The replanning loop. Slow (`pytest -m slow`): the issue's flights on the in-process SITL fleet,
paper V formation of 7 J3Cubs, 5 m/s from the south that the planner does not know: without
replanning two UAVs come closer than R, with it separation, formation and timing hold; a vehicle
that refuses its new mission keeps the old one. Fast: the decisions on hand-made states."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from rendezvous.mav.gcs.wind import WindEstimate
from rendezvous.planner.hierarchy import plan as make_plan
from rendezvous.planner.scenario import load_scenario

from rendezvous.infra.resources import config_path
from rendezvous.testing.synthetic import synthetic_plan
from rendezvous.workflows.replan import (
    ReplanLoopOptions,
    _Telemetry,
    decide,
    fly_replanning,
    mixed_plan,
    predict_miss,
    settled,
    take_partial,
)

SOUTHERLY = (5.0, 0.0)  # from the south: the air moves north


@pytest.fixture(scope="module")
def v():
    s = load_scenario(config_path("paper-v-j3cub.toml"))
    p = make_plan(s)
    assert p.converged
    return s, p


@pytest.mark.slow
def test_a_windy_flight_that_loses_separation_keeps_it_with_replanning(v, tmp_path):
    s, p = v
    base = fly_replanning(s, tmp_path / "baseline", ReplanLoopOptions(enabled=False, wind=SOUTHERLY),
                          plan=p)
    assert base.report["min_separation_m"]["value"] < s.separation  # the problem is real
    assert base.report["replans"] == []
    res = fly_replanning(s, tmp_path / "replan", ReplanLoopOptions(wind=SOUTHERLY), plan=p)
    rep = res.report
    assert rep["min_separation_m"]["value"] >= s.separation
    assert rep["formation_error_m"]["max"] <= 5.0
    assert rep["arrival_spread_s"] <= 0.3
    assert rep["min_obstacle_clearance_m"] >= 0.0
    assert rep["checks"]["rendezvous_reached"]["pass"]
    used = [r for r in rep["replans"] if r["vehicles_updated"]]
    assert used and used[0]["wind_estimate"]["north_mps"] == pytest.approx(5.0, abs=0.6)
    for r in rep["replans"]:
        assert {"t_s", "trigger", "wind_estimate", "objective", "solve_time_s", "vehicles_updated"} <= set(r)
    on_disk = json.loads((tmp_path / "replan" / "report.json").read_text())
    assert len(on_disk["replans"]) == len(rep["replans"])
    assert (tmp_path / "replan" / "replans.png").stat().st_size > 0
    assert (tmp_path / "replan" / "flight.png").stat().st_size > 0


@pytest.mark.slow
def test_a_vehicle_that_refuses_its_new_mission_keeps_the_old_one(v, tmp_path):
    s, p = v
    res = fly_replanning(s, tmp_path, ReplanLoopOptions(wind=SOUTHERLY, refuse=(6,), max_replans=1),
                         plan=p)
    r = res.replans[0]
    assert r["vehicles_refused"] == [6] and 6 not in r["vehicles_updated"]
    # the refusing UAV's part of the plan flown is its old trajectory
    assert np.allclose(res.final_plan.trajectory(6).states, p.trajectory(6).states)
    if r.get("vehicles_reverted"):  # the others' new plans came too close to it: all old again
        assert r["mixed_separation_m"] < s.separation and r["vehicles_updated"] == []
        assert np.allclose(res.final_plan.trajectory(1).states, p.trajectory(1).states)
    else:  # the others fly their new plans, still separated from it at the nodes
        assert r["mixed_separation_m"] >= s.separation
        assert set(r["vehicles_updated"]) == set(r["vehicles_changed"]) - {6}
        assert not np.allclose(res.final_plan.trajectory(1).states, p.trajectory(1).states)
    assert res.report["uavs"]["6"]["rendezvous_reached_s"] is not None  # it flew its old mission
    events = res.log.reached[6]
    assert events and events[-1][0] > r["switched_at_s"]


# ------------------------------------------------------------------------------------------------
# fast: decisions


class _Frame:
    def to_local(self, lat, lon, alt):
        return lat, lon, alt


def _estimate(n, e, sigma=0.2):
    return WindEstimate(n, e, sigma, sigma, 7, 100, 10.0)


def _tele_at(plan, t, shift=None):
    tele = _Telemetry(_Frame(), None)
    tele.states = lambda wind: (t, {tr.id: np.r_[[np.interp(t, tr.t, tr.states[:, c]) for c in range(6)]]
                                    + (shift.get(tr.id, 0.0) if shift else 0.0)
                                    for tr in plan.trajectories})
    return tele


def test_decide_waits_for_a_certain_estimate_then_triggers_on_the_wind_change():
    s = load_scenario(config_path("paper-v-j3cub.toml")).first(3)
    p = synthetic_plan(s, seed=1)
    o = ReplanLoopOptions()
    tele = _tele_at(p, 10.0)
    assert decide(o, 3.0, -math.inf, _estimate(5.0, 0.0), p, tele) is None  # too early
    assert decide(o, 10.0, -math.inf, _estimate(5.0, 0.0, sigma=2.0), p, tele) is None  # unsure
    assert decide(o, 10.0, 5.0, _estimate(5.0, 0.0), p, tele) is None  # replanned just now
    assert decide(o, 10.0, -math.inf, _estimate(0.3, 0.2), p, tele) is None  # the plan's wind
    assert "wind" in decide(o, 10.0, -math.inf, _estimate(5.0, 0.0), p, tele)


def test_a_partial_plan_is_replanned_again_only_when_a_replan_may_happen():
    s = load_scenario(config_path("paper-v-j3cub.toml")).first(3)
    p = synthetic_plan(s, seed=1)
    o = ReplanLoopOptions()
    tele = _tele_at(p, 20.0)
    calm = _estimate(0.0, 0.0)
    assert decide(o, 20.0, -math.inf, calm, p, tele) is None  # on plan: nothing to do
    assert "partial" in decide(o, 20.0, -math.inf, calm, p, tele, partial=True)
    assert decide(o, 20.0, 15.0, calm, p, tele, partial=True) is None  # replanned just now
    assert decide(o, 20.0, -math.inf, _estimate(0.0, 0.0, sigma=2.0), p, tele, True) is None
    late = s.rendezvous_time - 2.0 * s.step
    assert decide(o, late, -math.inf, calm, p, _tele_at(p, late), partial=True) is None
    missing = _Telemetry(_Frame(), None)
    missing.states = lambda wind: (20.0, {})  # no vehicle heard from: no replan to predict from
    assert decide(o, 20.0, -math.inf, calm, p, missing, partial=True) is None


def test_right_after_a_detected_step_the_estimate_needs_no_settle_wait():
    s = load_scenario(config_path("paper-v-j3cub.toml")).first(3)
    p = synthetic_plan(s, seed=1)
    o = ReplanLoopOptions()
    calm = [(float(t), 0.0, 0.0, 0.05) for t in range(25, 32)]
    at32 = calm + [(32.0, 5.2, 0.3, 0.22)]  # the estimator dropped the calm samples at 32 s
    assert not settled(o, at32)  # without the step: it moved 5 m/s within the settle time
    assert settled(o, at32, (30.5, 32.0))  # 1.5 s of the new air only
    assert not settled(o, at32, (31.5, 32.0))  # its first second: the sideslip of the step
    at33 = at32 + [(33.0, 5.1, 0.2, 0.2)]
    assert settled(o, at33, (31.5, 32.0))
    # once the settle time has passed since the step, the rule again, on the fresh estimates
    assert settled(o, at33 + [(34.0, 5.0, 0.1, 0.18)], (30.5, 32.0))
    assert not settled(o, at33 + [(34.0, 4.5, 0.0, 0.18)], (30.5, 32.0))
    # and the replan is decided at the estimate the step was first seen with
    tele = _tele_at(p, 32.0)
    assert "wind" in decide(o, 32.0, -math.inf, _estimate(5.2, 0.4), p, tele)


def test_a_partial_replan_after_a_step_is_weighed_against_the_trigger_level():
    o = ReplanLoopOptions()  # predict_formation 15 m, partial_gain 0.5
    assert not take_partial(o, 3.0, 3.3)  # the plan flown deviates little
    assert take_partial(o, 3.0, 3.3, before_step=True)  # but it was made for the air before
    assert not take_partial(o, 8.0, 3.3, before_step=True)
    assert take_partial(o, 3.0, 20.0) and take_partial(o, 9.0, 20.0, before_step=True)


def test_the_hand_over_is_one_of_the_known_ways():
    from rendezvous.cli.replan import HANDOVERS as CLI_HANDOVERS
    from rendezvous.workflows.replan import HANDOVERS

    assert CLI_HANDOVERS == HANDOVERS
    assert ReplanLoopOptions(handover="in-process").handover == "in-process"
    with pytest.raises(ValueError, match="handover"):
        ReplanLoopOptions(handover="mavlnk")


def test_a_uav_off_its_plan_triggers_a_predicted_formation_miss():
    s = load_scenario(config_path("paper-v-j3cub.toml")).first(3)
    p = synthetic_plan(s, seed=1)
    uid = p.trajectories[0].id
    form, sep = predict_miss(p, 20.0, _tele_at(p, 20.0).states((0.0, 0.0))[1])
    assert form == pytest.approx(0.0, abs=1e-6)
    off = _tele_at(p, 20.0, {uid: np.array([40.0, 0.0, 0.0, 0.0, 0.0, 0.0])})
    form, _ = predict_miss(p, 20.0, off.states((0.0, 0.0))[1])
    assert form == pytest.approx(40.0 * 2.0 / 3.0, rel=1e-6)  # less the common part
    assert "formation" in decide(ReplanLoopOptions(), 20.0, -math.inf, _estimate(0.0, 0.0), p, off)


def test_a_predicted_separation_triggers_only_clearly_below_r():
    s = load_scenario(config_path("paper-v-j3cub.toml")).first(3)
    p = synthetic_plan(s, seed=1)
    uid = p.trajectories[0].id
    _, sep0 = predict_miss(p, 20.0, _tele_at(p, 20.0).states((0.0, 0.0))[1])
    o = ReplanLoopOptions(predict_formation=1e9)  # the separation alone decides
    for short, fires in ((o.separation_slack - 1.0, False), (o.separation_slack + 1.0, True)):
        shift = np.array([sep0 - s.separation + short, 0.0, 0.0, 0.0, 0.0, 0.0])
        tele = _tele_at(p, 20.0, {uid: shift})
        _, sep = predict_miss(p, 20.0, tele.states((0.0, 0.0))[1])
        assert sep == pytest.approx(s.separation - short, abs=1e-6)
        trigger = decide(o, 20.0, -math.inf, _estimate(0.0, 0.0), p, tele)
        assert (trigger is not None and "separation" in trigger) == fires


def test_mixed_plan_keeps_the_refusing_uav_s_trajectory():
    s = load_scenario(config_path("paper-v-j3cub.toml")).first(3)
    old, new = synthetic_plan(s, seed=1), synthetic_plan(s, seed=2)
    keep = old.trajectories[1].id
    m = mixed_plan(old, new, [keep])
    assert m.trajectory(keep) is old.trajectory(keep)
    assert m.trajectory(new.trajectories[0].id) is new.trajectories[0]
    assert mixed_plan(old, new, []) is new


def test_fly_replan_on_a_bad_scenario_is_one_line_and_exit_2(run_cli, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nrendezvous_time = "soon"\n')
    code, out, err = run_cli("fly-replan", bad, "--out", tmp_path / "out")
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "rendezvous_time" in err
    assert not (tmp_path / "out").exists()


def test_bench_replan_lists_the_issue_s_cases(run_cli):
    code, out, _ = run_cli("bench", "replan", "--help")
    assert code == 0 and "5 from S" in out and "calm->5 S at 30 s" in out


@pytest.mark.slow
def test_a_mission_handed_over_mavlink_starts_at_its_first_item_on_its_own_clock():
    from rendezvous.mav.missions.build import build_missions
    from rendezvous.planner.replan import ReplanOptions, replan
    from rendezvous.sim.fleet import Fleet, FleetOptions

    from rendezvous.workflows.replan import TELEMETRY_RATES, first_seq, mavlink_handover

    s = load_scenario(config_path("paper-v-j3cub.toml")).first(2)
    p = make_plan(s)
    old = build_missions(p)
    with Fleet(s, FleetOptions(base_port=0, speed=None, rates=TELEMETRY_RATES)) as fleet:
        by_id = {v.uav_id: v for v in fleet.vehicles}
        for v in fleet.vehicles:
            v.on_mission_changed(0, old[v.uav_id].items, 0.0)
            assert v.on_mission_start(0, 0, 0.0) == 0
        while fleet.t < 20.0 - 1e-9:
            fleet.step()
        seq_before = {u: v.mission_seq for u, v in by_id.items()}
        # the rest of the plan from its own state at 20 s (no change needed: nothing solved)
        r = replan(p, 20.0, {tr.id: tr.states[10].copy() for tr in p.trajectories}, (0.0, 0.0),
                   ReplanOptions(latency=0.0))
        assert r.usable and r.t_start == pytest.approx(20.0)
        new = build_missions(r.sub)
        errors = mavlink_handover(fleet, {u: (m.items, first_seq(m)) for u, m in new.items()})
        assert errors == {u: "" for u in new}
        for u, v in by_id.items():
            assert [it.seq for it in v.items] == [it.seq for it in new[u].items]
            # started at the new mission's first node (not at the old mission's item number,
            # which the vehicle carries on from when given a mission in AUTO), on its own clock
            starts = [e for e in v.log.events if e[1] == "start" and e[0] >= 20.0 - 1e-9]
            assert starts[-1][2] == first_seq(new[u])
            assert v.mission_seq < seq_before[u]
            assert v.autopilot.tau == pytest.approx(0.0, abs=0.05)


def test_fly_replan_out_that_is_a_file_is_refused_before_flying(run_cli, tmp_path):
    a_file = tmp_path / "a-file"
    a_file.write_text("keep")
    code, _, err = run_cli("fly-replan", config_path("paper-v-j3cub.toml"), "--out", a_file,
                           "--quiet")
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    assert str(a_file) in err and "is a file, not a folder" in err
    assert a_file.read_text() == "keep"
