"""The lockstep fleet in-process (no sockets where not needed): hold start, determinism, loiter,
wind estimation, the reference that waits for a late aircraft, and the fleet process's
self-termination."""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from rendezvous.mav.missions.build import build_missions
from rendezvous.planner.scenario import load_scenario
from rendezvous.sim.fleet import Fleet, FleetOptions
from rendezvous.sim.fleetproc import FleetProcess, FleetProcessError

from rendezvous.testing.synthetic import synthetic_plan


@pytest.fixture
def two(configs):
    return load_scenario(configs / "paper-v-j3cub.toml").first(2)


def start_all(fleet: Fleet, missions) -> None:
    for v in fleet.vehicles:
        v.on_mission_changed(0, missions[v.uav_id].items, 0.0)
        assert v.on_mission_start(0, 0, 0.0) == 0


def test_hold_keeps_the_clock_at_zero_until_every_vehicle_is_started(two):
    missions = build_missions(synthetic_plan(two, seed=2))
    with Fleet(two, FleetOptions(base_port=0, speed=None, hold=True, duration=2.0)) as fleet:
        first = fleet.vehicles[0]
        first.on_mission_changed(0, missions[first.uav_id].items, 0.0)
        first.on_mission_start(0, 0, 0.0)
        before = [(v.x, v.y, v.h) for v in fleet.vehicles]
        assert not fleet.hold(max_wall=0.2)  # one vehicle is not started yet
        assert fleet.t == 0.0 and fleet.steps == 0
        assert [(v.x, v.y, v.h) for v in fleet.vehicles] == before
        assert fleet.mav_clock > 0.15  # MAVLink was serviced on the wall clock meanwhile
        second = fleet.vehicles[1]
        second.on_mission_changed(0, missions[second.uav_id].items, 0.0)
        second.on_mission_start(0, 0, 0.0)
        clock = fleet.mav_clock
        assert fleet.run() == "until"
        assert fleet.t == pytest.approx(2.0)
        assert fleet.mav_clock >= clock + 2.0  # never goes back
        # both started exactly at t = 0 from their initial states
        for v, u in zip(fleet.vehicles, two.uavs, strict=True):
            assert v.start_time == 0.0
            assert np.allclose(fleet.flight_log().track(v.uav_id)[0], u.position, atol=0.01)


def test_deterministic_for_a_seed_with_turbulence(two):
    sc = two.with_changes(sim=replace(two.sim, turbulence=3.0, seed=7))
    missions = build_missions(synthetic_plan(sc, seed=2))

    def fly(scenario):
        with Fleet(scenario, FleetOptions(mavlink=False, speed=None, duration=20.0)) as fleet:
            start_all(fleet, missions)
            fleet.run()
            return fleet.flight_log()

    a, b = fly(sc), fly(sc)
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.samples, b.samples, equal_nan=True)
    c = fly(sc.with_changes(sim=replace(sc.sim, seed=8)))
    assert not np.array_equal(a.positions, c.positions)


def test_without_a_mission_it_loiters(two):
    with Fleet(two, FleetOptions(mavlink=False, speed=None, duration=90.0)) as fleet:
        fleet.run()
        for v, u in zip(fleet.vehicles, two.uavs, strict=True):
            cx, cy = v.autopilot.loiter_center
            tail = fleet.flight_log().track(v.uav_id)[-1500:]  # the last 30 s
            r = np.hypot(tail[:, 0] - cx, tail[:, 1] - cy)
            assert np.all(np.abs(r - v.autopilot.loiter_radius) < 8.0)
            assert np.all(np.abs(tail[:, 2] - u.position[2]) < 5.0)
            assert v.mode == "LOITER"


def test_wind_is_estimated_from_air_and_ground_velocity(two):
    with Fleet(two.first(1), FleetOptions(mavlink=False, speed=None, duration=30.0,
                                          wind=(4.0, -3.0))) as fleet:
        fleet.run()
        wn, we = fleet.vehicles[0].autopilot.wind
        assert wn == pytest.approx(4.0, abs=0.3) and we == pytest.approx(-3.0, abs=0.3)


def test_a_late_aircraft_is_not_dragged_across_by_its_reference(two):
    """Started 500 m behind its first waypoint, the reference waits for the aircraft and then
    leads it along the path: it neither cuts the corner nor falls further behind."""
    sc = two.first(1)
    plan = synthetic_plan(sc, seed=4)
    missions = build_missions(plan)
    u = sc.uavs[0]
    moved = replace(u, position=(u.position[0] - 500.0 * math.cos(u.course),
                                 u.position[1] - 500.0 * math.sin(u.course), u.position[2]))
    late = sc.with_changes(uavs=(moved,))
    with Fleet(late, FleetOptions(mavlink=False, speed=None, duration=90.0)) as fleet:
        v = fleet.vehicles[0]
        v.on_mission_changed(0, missions[u.id].items, 0.0)
        assert v.on_mission_start(0, 0, 0.0) == 0
        fleet.run(until=10.0)
        assert v.autopilot.tau < 1.0  # the reference waited
        path = v.reference.sample(np.linspace(0.0, v.reference.duration, 4000))[:, :2]
        lags = []
        for t in range(15, 95, 5):
            fleet.run(until=float(t))
            off_path = np.min(np.hypot(path[:, 0] - v.x, path[:, 1] - v.y))
            assert off_path < 15.0, f"t = {t} s: {off_path:.1f} m off the path"
            lags.append(t - v.autopilot.tau)
        assert lags[0] > 10.0 and lags[-1] < 1.5  # it caught up (reference <= 15 % faster)
        assert all(b <= a + 1e-9 for a, b in zip(lags, lags[1:], strict=False))


def test_fleet_process_stops_by_itself_when_its_parent_dies(two):
    root = Path(__file__).resolve().parents[2]
    script = textwrap.dedent(f"""
        import os, sys
        sys.path.insert(0, {str(root)!r})
        from rendezvous.planner.scenario import load_scenario
        from rendezvous.sim.fleet import FleetOptions
        from rendezvous.sim.fleetproc import FleetProcess
        sc = load_scenario({str(two.source)!r}).first(1)
        fp = FleetProcess(sc, FleetOptions(base_port=0, speed=None, hold=True), max_wall=60.0)
        fp.start()
        print(fp._proc.pid, flush=True)
        os._exit(0)  # gone without stopping it
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    pid = int(out.stdout.split()[-1])
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        try:
            with open(f"/proc/{pid}/stat") as f:
                if f.read().split()[2] == "Z":
                    break
        except FileNotFoundError:
            break
        time.sleep(0.1)
    else:
        pytest.fail(f"the fleet process {pid} is still running 10 s after its parent died")


def test_fleet_process_ends_after_its_wall_time_limit(two):
    fp = FleetProcess(two.first(1), FleetOptions(base_port=0, speed=None, hold=True), max_wall=1.0)
    try:
        fp.start()
        with pytest.raises(FleetProcessError):
            fp.wait(10.0)  # never started, so never done: the child gives up after 1 s
    finally:
        fp.stop()


def test_real_time_pacing_never_runs_ahead_of_the_wall_clock(two):
    with Fleet(two.first(1), FleetOptions(base_port=0, speed=10.0, duration=2.0)) as fleet:
        t0 = time.monotonic()
        assert fleet.run() == "until"
        wall = time.monotonic() - t0
    assert fleet.t == pytest.approx(2.0)
    assert wall >= 2.0 / 10.0 - 0.01  # 10 x real time at most


def test_run_finishes_once_every_uav_reached_its_item_and_the_time_has_passed(two):
    plan = synthetic_plan(two, seed=2)
    missions = build_missions(plan)
    finish = tuple((u, m.rendezvous_seq) for u, m in missions.items())
    tf = two.rendezvous_time
    options = FleetOptions(mavlink=False, speed=None, duration=tf + 60.0, finish_after=tf + 2.0,
                           finish_reached=finish)
    with Fleet(two, options) as fleet:
        start_all(fleet, missions)
        assert fleet.run(until=tf - 5.0) == "until"  # before the item: nobody has arrived
        assert fleet.arrived == () and not fleet.finished
        assert fleet.run() == "finished"
        assert tf + 2.0 <= fleet.t < tf + 3.0  # stopped soon after finish_after, not at the duration
        assert fleet.arrived == tuple(u.id for u in two.uavs)
        for u, seq in finish:
            assert seq in [e.seq for e in fleet.vehicles[two.uav_index(u)].log.reached]
    # an item nobody reaches: the full duration is flown
    never = tuple((u, 999) for u, _ in finish)
    with Fleet(two, replace(options, duration=tf + 4.0, finish_reached=never)) as fleet:
        start_all(fleet, missions)
        assert fleet.run() == "until" and fleet.t == pytest.approx(tf + 4.0)
