"""The live prediction and the time-on-target supervisor on real MAVLink messages (no SITL): a
steady turn is predicted ahead to within a metre and a loiter in wind by the lap to within a few,
lateness is measured along the plan's path, commands go out as DO_CHANGE_SPEED over a real UDP link
inside the band, a vehicle without a band is only watched, a telemetry gap stops the commands and
is reported, the integral term removes a steady lateness, and a plan that did not converge is
flown only when it is flyable."""

from __future__ import annotations

import math
import socket
import time
from pathlib import Path

import numpy as np
import pytest
from rendezvous.mav.gcs.protocol import MavlinkLink
from rendezvous.mav.gcs.telemetry import VehicleTelemetry
from rendezvous.mav.links import mavlink_module, parse_link
from rendezvous.mav.missions.airspeed import AirspeedBand, tas_from_eas
from rendezvous.mav.missions.build import MissionOptions, build_missions
from rendezvous.mav.missions.geodesy import home_of, local_to_geodetic
from rendezvous.planner.assignment import assign
from rendezvous.planner.guess import guess_plan
from rendezvous.planner.scenario import load_scenario
from rendezvous.sim.report import planned_track

from rendezvous.workflows.live import loiter_fit, predict_state
from rendezvous.workflows.supervisor import Supervisor, SupervisorOptions

ROOT = Path(__file__).resolve().parents[2]


def gpi(boot: float, x: float, y: float, h: float, vn: float, ve: float, home) -> object:
    lat, lon, alt = local_to_geodetic(x, y, h, home)
    return mavlink_module().MAVLink_global_position_int_message(
        int(boot * 1e3), int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)), int(float(alt) * 1e3),
        int(h * 1e3), int(vn * 100), int(ve * 100), 0, 0)


class Session:
    def __init__(self, channel) -> None:
        self.channel = channel


def test_a_steady_loiter_is_predicted_ahead():
    home = (47.397742, 8.545594, 488.0)
    tel = VehicleTelemetry(MavlinkLink(parse_link("udpout:127.0.0.1:9")).channel(1))
    r, v = 120.0, 27.0
    w = v / r
    for k in range(60):  # 6 s at 10 Hz, counter-clockwise seen from above (x north, y east)
        t = 0.1 * k
        a = w * t
        tel._on(gpi(100.0 + t, r * math.cos(a), r * math.sin(a), 600.0, -v * math.sin(a), v * math.cos(a),
                    home))
    ahead = 30.0
    s = predict_state(tel.rows(), None, 100.0 + 5.9 + ahead, home)
    a = w * (5.9 + ahead)
    assert math.hypot(s[0] - r * math.cos(a), s[1] - r * math.sin(a)) < 1.5
    assert s[3] == pytest.approx(v, abs=0.1) and s[2] == pytest.approx(600.0, abs=0.01)
    assert math.remainder(s[4] - (a + math.pi / 2), 2 * math.pi) == pytest.approx(0.0, abs=0.02)


def test_a_loiter_in_wind_is_predicted_by_the_lap():
    # a ground circle flown at a constant airspeed in a 5 m/s wind: ground speed and turn rate swing
    # around the lap; a steady turn plus drift would drift off the circle over the lead
    home = (47.397742, 8.545594, 488.0)
    tel = VehicleTelemetry(MavlinkLink(parse_link("udpout:127.0.0.1:9")).channel(1))
    r, va, wind = 135.0, 27.0, np.array([5.0, 0.0])

    def ground_speed(a: float) -> float:  # at bearing a from the centre, flying with a decreasing
        tangent = np.array([math.sin(a), -math.cos(a)])
        along = float(wind @ tangent)
        cross = float(wind @ np.array([-tangent[1], tangent[0]]))
        return along + math.sqrt(va**2 - cross**2)

    a, t, dt, track = 0.3, 0.0, 0.01, []
    while t < 200.0:
        track.append((t, a))
        a -= ground_speed(a) / r * dt
        t += dt
    track = np.array(track)
    for t, a in track[(track[:, 0] < 45.0) & (np.arange(len(track)) % 10 == 0)]:
        g = ground_speed(a)
        x, y = r * math.cos(a), r * math.sin(a)
        tel._on(gpi(100.0 + t, x, y, 600.0, g * math.sin(a), -g * math.cos(a), home))
    target = 44.9 + 150.0
    s = predict_state(tel.rows(), tuple(wind), 100.0 + target, home)
    a = float(np.interp(target, track[:, 0], track[:, 1]))
    assert math.hypot(s[0] - r * math.cos(a), s[1] - r * math.sin(a)) < 3.0
    assert s[3] == pytest.approx(va, abs=0.3)
    assert math.remainder(s[4] - (a - math.pi / 2), 2 * math.pi) == pytest.approx(0.0, abs=0.03)
    fit = loiter_fit(tel.rows(), home)
    assert fit is not None and fit[2] == pytest.approx(r, abs=1.0)


def _circle_rows(home, times, r=120.0, v=27.0, noise=0.0, sense=1.0):  # noqa: ANN001, ANN202
    tel = VehicleTelemetry(MavlinkLink(parse_link("udpout:127.0.0.1:9")).channel(1))
    rng = np.random.default_rng(3)
    for t in times:
        a = sense * v / r * t
        x, y = r * math.cos(a) + rng.normal(0, noise), r * math.sin(a) + rng.normal(0, noise)
        tel._on(gpi(100.0 + t, x, y, 600.0, -sense * v * math.sin(a), sense * v * math.cos(a), home))
    return tel.rows()


@pytest.mark.parametrize("sense", [1.0, -1.0])
def test_the_lap_period_of_a_loiter_either_way_round(sense):
    home = (47.397742, 8.545594, 488.0)
    fit = loiter_fit(_circle_rows(home, np.arange(0.0, 70.0, 0.25), sense=sense), home)
    assert fit is not None and fit[3] == pytest.approx(2 * math.pi * 120.0 / 27.0, rel=1e-3)


def test_no_lap_is_measured_across_a_gap_or_from_a_vehicle_that_does_not_circle():
    home = (47.397742, 8.545594, 488.0)
    times = np.arange(0.0, 70.0, 0.25)
    gap = times[(times < 20.0) | (times > 38.0)]  # 18 s missing of a 28 s lap
    assert loiter_fit(_circle_rows(home, gap), home) is None
    standing = _circle_rows(home, times, r=1e-3, v=1e-4, noise=2.0)  # GPS noise around one point
    assert loiter_fit(standing, home) is None


def test_supervisor_measures_lateness_and_commands_inside_the_band():
    scenario = load_scenario(ROOT / "configs" / "paper-v-arduplane.toml").first(2)
    plan = guess_plan(scenario, assign(scenario))
    missions = build_missions(plan, MissionOptions(autopilot="ardupilot"))
    home = home_of(scenario.origin)
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    link = MavlinkLink(parse_link(f"udpout:127.0.0.1:{rx.getsockname()[1]}"), heartbeat=False).open()
    try:
        sessions = {u: Session(link.channel(u)) for u in (1, 2)}
        tels = {u: VehicleTelemetry(sessions[u].channel) for u in (1, 2)}
        band = AirspeedBand(18.0, 33.0)
        sup = Supervisor(plan, missions, sessions, tels, {1: 100.0, 2: 100.0}, home, {1: band, 2: None},
                         {1: 1.0, 2: 1.0})
        t_plan, states = planned_track(plan, 0.1)
        late = 3.0  # both fly their path 3 s behind it
        for k in range(0, 200):
            t = 20.0 + 0.1 * k
            for i, u in enumerate((1, 2)):
                s = np.array([np.interp(t - late, t_plan, states[i, :, c]) for c in range(6)])
                vn, ve = s[3] * math.cos(s[4]), s[3] * math.sin(s[4])
                tels[u]._on(gpi(100.0 + t, s[0], s[1], s[2], vn, ve, home))
            sup.step()
        sent = []
        ml = mavlink_module().MAVLink(None)
        while True:
            try:
                data = rx.recv(512)
            except TimeoutError:
                break
            for m in ml.parse_buffer(data) or []:
                if m.get_type() == "COMMAND_LONG":
                    sent.append(m)
            if len(sent) >= sup.tracks[1].sent:
                break
        summary = sup.summary()["uavs"]
        assert summary["2"]["commands"] == 0 and not summary["2"]["commanding"]  # only watched
        assert summary["1"]["commands"] == len(sent) > 5
        assert all(m.command == 178 and m.target_system == 1 and m.param1 == 0 for m in sent)
        assert all(band.minimum + 0.5 <= m.param2 <= band.maximum - 0.5 for m in sent)
        hist = np.array(sup.tracks[1].history)
        assert hist[-1, 1] == pytest.approx(late, abs=0.3)  # lateness measured along the path
        i = int(np.searchsorted(t_plan, 40.0 - late))
        planned = float(tas_from_eas(sent[-1].param2, 488.0 + states[0, i, 2]))
        assert planned > states[0, i, 3] + 0.5  # late: faster than the plan
        # a telemetry gap: no positions for longer than `gap`: no commands, and it is counted
        before = sup.tracks[1].sent
        time.sleep(sup.o.gap + 0.2)
        sup.step()
        assert sup.tracks[1].sent == before and sup.summary()["uavs"]["1"]["telemetry_gaps"] == 1
    finally:
        link.close()
        rx.close()


def test_the_integral_removes_a_steady_lateness_the_proportional_term_leaves():
    scenario = load_scenario(ROOT / "configs" / "paper-v-arduplane.toml").first(1)
    plan = guess_plan(scenario, assign(scenario))
    missions = build_missions(plan, MissionOptions(autopilot="ardupilot"))
    home = home_of(scenario.origin)
    link = MavlinkLink(parse_link("udpout:127.0.0.1:9"), heartbeat=False).open()
    try:
        t_plan, states = planned_track(plan, 0.1)
        commands = {}
        for integral in (None, 10.0):
            session = Session(link.channel(1))
            tel = VehicleTelemetry(session.channel)
            sup = Supervisor(plan, missions, {1: session}, {1: tel}, {1: 100.0}, home,
                             {1: AirspeedBand(18.0, 33.0)}, {1: 1.0},
                             SupervisorOptions(integral=integral, slew=100.0))
            for k in range(150):  # 0.3 s behind the plan, steadily, for 15 s
                t = 20.0 + 0.1 * k
                s = np.array([np.interp(t - 0.3, t_plan, states[0, :, c]) for c in range(6)])
                tel._on(gpi(100.0 + t, s[0], s[1], s[2], s[3] * math.cos(s[4]), s[3] * math.sin(s[4]), home))
                sup.step()
            commands[integral] = sup.tracks[1].command
            assert sup.tracks[1].integral == pytest.approx(0.0 if integral is None else 0.45, abs=0.05)
            tel.close()
        assert commands[10.0] > commands[None] + 0.3  # late: the integral asks for more speed
    finally:
        link.close()


def test_a_plan_that_did_not_converge_is_flown_only_when_flyable():
    from dataclasses import replace

    from rendezvous.planner.plan_info import FineCheckSummary

    from rendezvous.workflows.live import flyable_faults

    scenario = load_scenario(ROOT / "configs" / "paper-v-arduplane.toml").first(2)
    plan = guess_plan(scenario, assign(scenario))
    assert flyable_faults(plan) == ["the plan carries no violation figures"]
    fine = FineCheckSummary(dt=0.05, node_error_m=0.01, formation_error_m=1.2, zone_excess_m=0.0,
                            min_separation_m=108.0, separation_at=(0, 1, 120.0), separation_shortfall_m=0.0,
                            min_clearance_m=12.0, clearance_at=(0, 1, 20.0),
                            bound_excess={"altitude": 0.0, "speed": 0.1, "flight_path_angle": 0.0},
                            energy_excess=0.0)
    small = {"defect": 1e-3, "defect_position_m": 1.5, "state": 0.2, "control": 0.0, "obstacle": 0.1,
             "separation": 0.3, "energy": 0.01}
    close = replace(plan, status="max_iterations", info=replace(plan.info, violations=small, fine_check=fine))
    assert flyable_faults(close) == []
    far = replace(close, info=replace(close.info, violations={**small, "defect_position_m": 40.0},
                                      fine_check=replace(fine, formation_error_m=9.0)))
    faults = flyable_faults(far)
    assert len(faults) == 2 and "position defect 40 m over 3" in faults[0]
    assert "formation error 9.00 m" in faults[1]


def test_the_wind_triangle_uses_the_course_a_lag_ahead():
    from rendezvous.workflows.supervisor import _Track

    t = np.arange(0.0, 20.0, 1.0)
    east = np.column_stack([np.zeros(10), 25.0 * np.arange(10), np.zeros(10)])  # east for 10 s ...
    north = np.column_stack([25.0 * np.arange(1, 11), np.full(10, 225.0), np.zeros(10)])  # ... then north
    tr = _Track(uav=1, t=t, p=np.vstack([east, north]), g=np.full(20, 25.0), speed_limits=(20.0, 33.0),
                band=None)
    assert Supervisor._tangent_at(tr, 3.0) == pytest.approx([0.0, 1.0])
    assert Supervisor._tangent_at(tr, 3.0 + SupervisorOptions().lag + 4.0) == pytest.approx([1.0, 0.0])
    assert Supervisor._tangent_at(tr, 99.0) == pytest.approx([1.0, 0.0])  # past the end: the last leg
