"""Wind from telemetry: a SITL flight in a known wind, read over MAVLink on 127.0.0.1, and the
estimator's arithmetic on hand-made messages (airspeed scale, WIND message, disagreement)."""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest
from rendezvous.mav.gcs.telemetry_tap import TelemetryTap
from rendezvous.mav.gcs.wind import FleetWindEstimator, WindOptions
from rendezvous.mav.links import mavlink_module
from rendezvous.mav.missions.build import build_missions
from rendezvous.planner.scenario import load_scenario
from rendezvous.sim.fleet import Fleet, FleetOptions

from rendezvous.testing.synthetic import synthetic_plan

RATES = {"GLOBAL_POSITION_INT": 4.0, "ATTITUDE": 4.0, "VFR_HUD": 4.0}


def fly_and_estimate(scenario, wind, seconds):
    missions = build_missions(synthetic_plan(scenario, seed=3))
    est = FleetWindEstimator()
    with Fleet(scenario, FleetOptions(base_port=0, speed=None, wind=wind, rates=RATES)) as fleet:
        for v in fleet.vehicles:
            v.on_mission_changed(0, missions[v.uav_id].items, 0.0)
            assert v.on_mission_start(0, 0, 0.0) == 0
        with TelemetryTap([(u, c) for u, c, _ in fleet.connections]) as tap:
            fleet.service()
            import time

            deadline = time.monotonic() + 5.0
            while not tap.poll(est.observe) and time.monotonic() < deadline:  # first datagrams
                fleet.service()
                fleet.wait_sockets(0.01)
            while fleet.t < seconds:
                fleet.step()
                tap.poll(est.observe)
            assert tap.received > 0
    return est.estimate()


def test_the_wind_of_a_sitl_flight_is_estimated_from_its_telemetry(configs):
    s = load_scenario(configs / "paper-v-j3cub.toml").first(3)
    wind = (3.0, -4.0)
    e = fly_and_estimate(s, wind, 30.0)
    assert e is not None and e.vehicles == 3
    assert e.north == pytest.approx(wind[0], abs=0.4)
    assert e.east == pytest.approx(wind[1], abs=0.4)
    assert 0.0 < e.sigma < 0.5
    assert abs(math.hypot(e.north - wind[0], e.east - wind[1])) < 3 * max(e.sigma, 0.15)


def _msgs(t, vn, ve, psi, airspeed):
    ml = mavlink_module()
    ms = int(t * 1000)
    return [ml.MAVLink_attitude_message(ms, 0.0, 0.0, psi, 0.0, 0.0, 0.0),
            ml.MAVLink_vfr_hud_message(airspeed, math.hypot(vn, ve), int(math.degrees(psi) % 360), 50,
                                       500.0, 0.0),
            ml.MAVLink_global_position_int_message(ms, 0, 0, 0, 0, int(round(vn * 100)),
                                                   int(round(ve * 100)), 0, 0)]


def test_a_wrong_airspeed_scale_is_separated_from_the_wind_once_the_heading_varies():
    wind, tas, scale = np.array([-5.0, 1.0]), 30.0, 1.067  # the sensor reads TAS / 1.067
    est = FleetWindEstimator(WindOptions(window=60.0))
    for k in range(60):
        t = 0.5 * k
        psi = 0.12 * t  # a slow turn through 200 degrees
        vg = tas * np.array([math.cos(psi), math.sin(psi)]) + wind
        for m in _msgs(t, vg[0], vg[1], psi, tas / scale):
            est.observe(1, m)
    e = est.estimate()
    assert e is not None
    assert e.airspeed_scale[1] == pytest.approx(scale, abs=0.01)
    assert (e.north, e.east) == pytest.approx(tuple(wind), abs=0.05)


def test_fleet_fusion_weighs_by_uncertainty_and_inflates_on_disagreement():
    est = FleetWindEstimator()
    rng = np.random.default_rng(0)
    for uav, wind in ((1, (0.0, 5.0)), (2, (0.0, 5.0)), (3, (0.0, 5.0))):
        for k in range(20):
            t, psi = 0.5 * k, 0.3
            vg = 30.0 * np.array([math.cos(psi), math.sin(psi)]) + wind + rng.normal(0, 0.05, 2)
            for m in _msgs(t, vg[0], vg[1], psi, 30.0):
                est.observe(uav, m)
    agree = est.estimate()
    assert agree.vehicles == 3 and agree.east == pytest.approx(5.0, abs=0.1)
    for k in range(20):  # a fourth vehicle in a different air mass
        t, psi = 0.5 * k, 0.3
        vg = 30.0 * np.array([math.cos(psi), math.sin(psi)]) + (0.0, 9.0)
        for m in _msgs(t, vg[0], vg[1], psi, 30.0):
            est.observe(4, m)
    split = est.estimate()
    assert split.sigma_east > 3 * agree.sigma_east


def test_an_ardupilot_wind_message_counts_as_that_vehicle_s_own_estimate():
    ml = mavlink_module()
    est = FleetWindEstimator()
    est.observe(7, ml.MAVLink_global_position_int_message(1000, 0, 0, 0, 0, 3000, 0, 0, 0))
    est.observe(7, ml.MAVLink_wind_message(180.0, 5.0, 0.0))  # from the south: blows north
    e = est.estimate()
    assert e is not None and e.samples == 0
    assert (e.north, e.east) == pytest.approx((5.0, 0.0), abs=1e-6)
    assert e.sigma == pytest.approx(0.5)


def _fly(est, uav, t, psi, wind, tas=30.0):
    vg = tas * np.array([math.cos(psi), math.sin(psi)]) + wind
    for m in _msgs(t, vg[0], vg[1], psi, tas):
        est.observe(uav, m)


@pytest.mark.parametrize("detect", [True, False])
def test_a_step_of_the_air_is_followed_within_seconds_not_a_window(detect):
    o = WindOptions() if detect else WindOptions(change_jump=0.0)
    est = FleetWindEstimator(o)
    headings = {1: 0.2, 2: 1.9, 3: -2.5}
    for k in range(80):  # 20 s at 4 Hz: calm, then 5 m/s from the south at t = 15 s
        t = 0.25 * k
        wind = np.array([5.0, 0.0]) if t >= 15.0 else np.zeros(2)
        for uav, psi in headings.items():
            _fly(est, uav, t, psi + 0.02 * t, wind)
        if t == 17.75:
            e = est.estimate()  # 2.75 s after the step
    assert (e.north, e.east) == pytest.approx((5.0, 0.0), abs=0.3) if detect else e.north < 3.5


def test_one_vehicle_s_own_air_is_not_a_step_of_the_fleet_s():
    est = FleetWindEstimator()
    for k in range(80):
        t = 0.25 * k
        for uav, psi in {1: 0.2, 2: 1.9, 3: -2.5}.items():
            wind = np.array([5.0, 0.0]) if uav == 1 and t >= 15.0 else np.zeros(2)
            _fly(est, uav, t, psi, wind)
        est.estimate()
    # no vehicle forgot its window: each still holds 6 s of samples
    assert all(len(v.samples) >= 23 for v in est._vehicles.values())


def _wind_message(wind):
    speed = float(np.hypot(wind[0], wind[1]))
    frm = math.degrees(math.atan2(-wind[1], -wind[0])) if speed > 1e-6 else 0.0
    return mavlink_module().MAVLink_wind_message(frm, speed, 0.0)


def test_a_step_is_seen_within_two_seconds_and_the_autopilots_lagging_wind_left_out():
    """Estimated once a second, as the loop does; each vehicle also sends its autopilot's own
    wind (WIND, 1 Hz), a first-order lag of 3 s that is still far from the new air."""
    est = FleetWindEstimator()
    headings = {1: 0.2, 2: 1.9, 3: -2.5}
    lagged = {u: np.zeros(2) for u in headings}
    seen = []
    for k in range(4 * 18 + 1):  # 18 s at 4 Hz: calm, then 5 m/s from the south at t = 15 s
        t = 0.25 * k
        wind = np.array([5.0, 0.0]) if t >= 15.0 else np.zeros(2)
        for uav, psi in headings.items():
            _fly(est, uav, t, psi + 0.02 * t, wind)
            lagged[uav] += 0.25 / 3.25 * (wind - lagged[uav])
            if k % 4 == 0:
                est.observe(uav, _wind_message(lagged[uav]))
        if k % 4 == 0:
            seen.append((t, est.estimate()))
    before = [e for t, e in seen if t < 15.0]
    assert all(e.changed_at is None for e in before)
    at = dict(seen)
    e = at[17.0]  # two seconds after the step
    assert e.changed_at is not None and 15.0 <= e.changed_at < 15.5
    assert (e.north, e.east) == pytest.approx((5.0, 0.0), abs=0.3)
    assert all(v.wind_msg == deque() for v in est._vehicles.values())


def test_a_sitl_fleet_turning_in_a_steady_wind_sees_no_step_until_the_air_steps(configs):
    """Seven J3Cubs on their own turning paths (sideslip in the turns) in a steady wind, the
    estimate made once a second as the loop does: no step for 25 s and the estimate on the wind;
    then the air steps by 5 m/s and the step is seen within two seconds."""
    s = load_scenario(configs / "paper-v-j3cub.toml")
    missions = build_missions(synthetic_plan(s, seed=5))
    wind, stepped = (0.0, 5.0), (5.0, 5.0)
    est = FleetWindEstimator()
    estimates = {}
    with Fleet(s, FleetOptions(base_port=0, speed=None, wind=wind, rates=RATES)) as fleet:
        for v in fleet.vehicles:
            v.on_mission_changed(0, missions[v.uav_id].items, 0.0)
            assert v.on_mission_start(0, 0, 0.0) == 0
        with TelemetryTap([(u, c) for u, c, _ in fleet.connections]) as tap:
            t_next, in_step = 1.0, False
            while fleet.t < 30.0:
                fleet.step()
                if fleet.t >= 25.0 - 1e-9 and not in_step:
                    for v in fleet.vehicles:
                        v.aircraft.set_wind(stepped)
                    in_step = True
                tap.poll(est.observe)
                if fleet.t >= t_next - 1e-9:
                    estimates[round(t_next)] = est.estimate()
                    t_next += 1.0
    steady = [e for t, e in estimates.items() if 10 <= t <= 25]
    assert len(steady) == 16 and all(e.changed_at is None for e in steady)
    assert all(math.hypot(e.north - wind[0], e.east - wind[1]) < 0.5 for e in steady)
    e = estimates[27]
    assert e.changed_at is not None and 25.0 <= e.changed_at < 26.0
    for t in (27, 28, 29, 30):
        e = estimates[t]
        assert math.hypot(e.north - stepped[0], e.east - stepped[1]) < 0.5, (t, e.vector)
