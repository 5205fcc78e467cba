"""The live fleet's replanning: the states it replans from (every vehicle's last report moved on
to a common instant, air-relative in the estimated wind), and `fly --replan` refused without
--live. The flights against real ArduPlane SITL aircraft are in tests/sim/test_live_arduplane.py."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rendezvous.mav.gcs.telemetry import FIX_FIELDS
from rendezvous.mav.missions.geodesy import local_to_geodetic

from rendezvous.workflows.live_replan import live_states

HOME = (47.0, 8.0, 500.0)


class _Rows:
    """A vehicle's position history as VehicleTelemetry keeps it (rows of FIX_FIELDS)."""

    def __init__(self, rows):
        self._rows = np.array(rows, dtype=float)

    def last(self):
        return self._rows[-1]


def _row(boot, x, y, h, vn, ve, vd):
    lat, lon, alt = (float(v) for v in local_to_geodetic(x, y, h, HOME))
    r = dict.fromkeys(FIX_FIELDS, 0.0)
    r.update(boot_s=boot, lat=lat, lon=lon, alt=alt, vn=vn, ve=ve, vd=vd)
    return [r[f] for f in FIX_FIELDS]


def test_live_states_move_each_report_to_the_latest_and_take_the_air_relative_velocity():
    tel = {1: _Rows([_row(100.0, 0.0, 0.0, 800.0, 30.0, 0.0, 0.0)]),
           2: _Rows([_row(250.05, 500.0, 200.0, 810.0, 0.0, -25.0, -1.0)])}
    boot0 = {1: 90.0, 2: 240.0}  # each vehicle's clock at the common start
    t, states = live_states(tel, boot0, HOME, (5.0, 0.0))
    assert t == pytest.approx(10.05)
    s1, s2 = states[1], states[2]
    assert s1[:3] == pytest.approx([30.0 * 0.05, 0.0, 800.0], abs=0.01)  # moved on by 0.05 s
    assert s1[3] == pytest.approx(25.0) and s1[4] == pytest.approx(0.0)  # 30 m/s ground, 5 tailwind
    assert s2[:3] == pytest.approx([500.0, 200.0, 810.0], abs=0.01)
    air = math.sqrt(5.0**2 + 25.0**2 + 1.0)
    assert s2[3] == pytest.approx(air)
    assert s2[4] == pytest.approx(math.atan2(-25.0, -5.0))
    assert s2[5] == pytest.approx(math.asin(1.0 / air))  # climbing (vd < 0)


def test_fly_replan_without_live_is_one_line_and_exit_2(run_cli, tmp_path):
    from rendezvous.infra.resources import config_path

    out = tmp_path / "out"
    code, _, err = run_cli("fly", config_path("paper-v-arduplane.toml"), "--out", out, "--replan")
    assert code == 2 and err.count("\n") == 1 and "--replan" in err and "--live" in err
    assert not out.exists()


def test_a_spliced_mission_keeps_the_flown_items_and_goes_on_into_the_new_part():
    from rendezvous.mav.missions.build import build_missions
    from rendezvous.planner.hierarchy import plan as make_plan
    from rendezvous.planner.replan import ReplanOptions, replan
    from rendezvous.planner.scenario import load_scenario

    from rendezvous.infra.resources import config_path
    from rendezvous.workflows.live_replan import spliced

    s = load_scenario(config_path("paper-v-j3cub.toml")).first(2)
    p = make_plan(s)
    r = replan(p, 20.0, {tr.id: tr.states[10].copy() for tr in p.trajectories}, (0.0, 0.0),
               ReplanOptions(latency=3.0))
    assert r.usable and r.t_start == pytest.approx(24.0)
    old, new = build_missions(p), build_missions(r.sub)
    for u in (1, 2):
        m, cut = spliced(old[u], 0.0, new[u], r.t_start)
        nav_old = next(w for w in old[u].planned if w.t >= r.t_start - 1e-6)
        assert cut == nav_old.seq  # the old waypoint after the hand-over node
        assert m.items[:cut] == old[u].items[:cut]
        first = next(w.seq for w in new[u].planned if w.node is not None)
        assert [it.seq for it in m.items] == list(range(len(m.items)))
        assert [(it.command, it.x, it.y, it.z) for it in m.items[cut:]] == \
            [(it.command, it.x, it.y, it.z) for it in new[u].items[first:]]
        assert m.rendezvous_seq == new[u].rendezvous_seq - first + cut
        assert [w.seq for w in m.planned if w.node is not None][0] == cut
    with pytest.raises(ValueError, match="no waypoint"):
        spliced(old[1], -1000.0, new[1], r.t_start)


def test_supervised_states_keep_the_planned_ground_velocity_and_the_deviation():
    from rendezvous.planner.assignment import assign
    from rendezvous.planner.guess import guess_plan
    from rendezvous.planner.scenario import load_scenario

    from rendezvous.infra.resources import config_path
    from rendezvous.workflows.live_replan import supervised_states

    s = load_scenario(config_path("paper-v-j3cub.toml")).first(2)
    p = guess_plan(s, assign(s))
    tn = p.trajectories[0].t
    t_meas = float(tn[4]) + 0.3
    at = {tr.id: np.array([np.interp(t_meas, tr.t, tr.states[:, c]) for c in range(6)])
          for tr in p.trajectories}
    t_h, same = supervised_states(p, t_meas, at, tuple(s.wind), 3.0)
    k = int(np.searchsorted(tn, t_meas + 3.0 - 1e-6))
    assert t_h == pytest.approx(tn[k])
    for tr in p.trajectories:
        assert same[tr.id] == pytest.approx(tr.states[k], abs=1e-9)
    moved = {u: x + np.array([12.0, -5.0, 2.0, 3.0, 0.1, 0.0]) for u, x in at.items()}
    _, pred = supervised_states(p, t_meas, moved, (5.0, -2.0), 3.0)
    for tr in p.trajectories:
        x, y = pred[tr.id], tr.states[k]
        assert x[:3] == pytest.approx(y[:3] + [12.0, -5.0, 2.0])  # the deviation is kept
        ground = lambda z, w: np.array([z[3] * math.cos(z[4]) * math.cos(z[5]) + w[0],  # noqa: E731
                                        z[3] * math.sin(z[4]) * math.cos(z[5]) + w[1], z[3] * math.sin(z[5])])
        assert ground(x, (5.0, -2.0)) == pytest.approx(ground(y, s.wind))  # the schedule's ground velocity


def test_fly_live_replan_needs_the_supervisor_and_the_pymavlink_client(run_cli, tmp_path):
    from rendezvous.infra.resources import config_path

    out = tmp_path / "out"
    base = ("fly", config_path("paper-v-arduplane.toml"), "--out", out, "--live", "--vehicles",
            tmp_path / "v.toml", "--replan")
    for extra, what in ((("--supervisor", "off"), "--supervisor on"), (("--backend", "mavsdk"), "pymavlink")):
        code, _, err = run_cli(*base, *extra)
        assert code == 2 and err.count("\n") == 1 and "--replan" in err and what in err
    assert not out.exists()


def test_same_point_tells_an_item_moved_by_metres_from_one_moved_further():
    from dataclasses import replace

    from rendezvous.mav.missions.items import (
        CMD_DO_CHANGE_SPEED,
        CMD_NAV_WAYPOINT,
        FRAME_GLOBAL_INT,
        MissionItem,
    )

    from rendezvous.workflows.live_replan import same_point

    a = MissionItem(seq=1, frame=FRAME_GLOBAL_INT, command=CMD_NAV_WAYPOINT, x=473977420, y=85455940, z=700.0)
    near = replace(a, x=a.x + 450)  # 5 m north
    far = replace(a, x=a.x + 1800)  # 20 m north
    speed = replace(a, command=CMD_DO_CHANGE_SPEED)
    assert same_point([a, a], [a, near], 1) and not same_point([a, a], [a, far], 1)
    assert not same_point([a, a], [a, speed], 1) and not same_point([a], [a, a], 1)


def test_clean_switch_refuses_a_leg_whose_finish_line_runs_along_the_aircrafts_way():
    from rendezvous.workflows.live_replan import clean_switch

    p = np.array([0.0, 0.0])  # flying north to the old target 300 m ahead
    old_target = np.array([300.0, 0.0])
    # the same item moved 20 m east: the leg from the old target runs east, its line north-south
    assert not clean_switch(p, old_target, np.array([300.0, 20.0]), 10.0)
    assert not clean_switch(p, old_target, np.array([302.0, 4.5]), 10.0)  # 66 degrees across
    assert clean_switch(p, old_target, np.array([305.0, 4.5]), 10.0)  # 42 degrees: near the point
    # the next waypoint straight on, or one beside the way but well ahead of the old target
    assert clean_switch(p, old_target, np.array([800.0, 0.0]), 10.0)
    assert clean_switch(p, old_target, np.array([700.0, 150.0]), 10.0)
    # behind the old target (the aircraft already past its line: ArduPlane starts from the
    # aircraft), or with the target unknown: clean unless within the acceptance radius
    assert clean_switch(p, old_target, np.array([150.0, 10.0]), 10.0)
    assert clean_switch(p, None, np.array([300.0, 20.0]), 10.0)
    assert not clean_switch(p, None, np.array([5.0, 5.0]), 10.0)
    assert clean_switch(p, old_target, old_target, 10.0)  # a zero-length leg: started from here
