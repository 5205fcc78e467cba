"""`fly --live` on real ArduPlane SITL aircraft (slow; binary from $RENDEZVOUS_ARDUPLANE): two
aircraft held in loiters at the paper V starts (ArduPlane twin config) are planned from their
live states, uploaded, started together and recorded from telemetry, with the time-on-target
supervisor commanding their airspeeds; the report keeps time and separation. In a wind the plan
does not know, the wind is estimated in flight and the rest replanned and handed over."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest
from rendezvous.mav.gcs.params import MISSION_SENSITIVE, read_params
from rendezvous.mav.gcs.protocol import MavlinkLink, PymavlinkSession
from rendezvous.mav.gcs.vehicles import Vehicle
from rendezvous.mav.links import parse_link
from rendezvous.planner.scenario import load_scenario
from rendezvous.sim.arduplane import find_arduplane, why_no_arduplane
from rendezvous.sim.arduplane_fleet import ArduPlaneFleet, ArduPlaneFleetOptions

from rendezvous.workflows.live import LiveOptions, fly_live

BINARY = find_arduplane()
ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(BINARY is None, reason=f"no ArduPlane SITL: {why_no_arduplane()}")]


def test_two_arduplanes_fly_live_with_the_supervisor(tmp_path):
    scenario = load_scenario(ROOT / "configs" / "paper-v-arduplane.toml").first(2)
    with ArduPlaneFleet(scenario, ArduPlaneFleetOptions(binary=BINARY, speedup=4.0)) as fleet:
        fleet.start()
        fleet.wait_holding(300.0)
        vehicles = [Vehicle(uav=u, connection=c, link=parse_link(c), system_id=s)
                    for u, c, s in fleet.connections]
        result = fly_live(scenario, vehicles, tmp_path / "out",
                          options=LiveOptions(lead=60.0, supervisor=True, quiet=True))
        link = MavlinkLink(vehicles[0].link)  # the mission flown, no parameter was left changed
        try:
            s = PymavlinkSession(link, vehicles[0].system_id)
            s.connect(10.0)
            after = read_params(s.channel, MISSION_SENSITIVE)
        finally:
            link.close()
    assert after["MIN_GROUNDSPEED"] == 0.0 and after["AIRSPEED_CRUISE"] == pytest.approx(25.7, abs=0.05)
    out = tmp_path / "out"
    for name in ("plan.json", "plan.png", "missions", "flight.csv", "report.json", "flight.png"):
        assert (out / name).exists(), name
    r = json.loads((out / "report.json").read_text())
    assert r["flight"]["live"] and abs(r["flight"]["start_late_s"]) < 0.5
    sup = r["flight"]["supervisor"]["uavs"]
    assert all(s["commanding"] and s["commands"] > 20 and s["acked"] > 0.9 * s["commands"]
               for s in sup.values())
    assert r["checks"]["rendezvous_reached"]["pass"]
    assert r["arrival_spread_s"] <= 1.0
    assert all(abs(u["arrival_delay_s"]) <= 1.0 for u in r["uavs"].values())
    assert r["min_separation_m"]["value"] >= scenario.separation
    assert r["formation_error_m"]["max"] <= 15.0
    with (out / "flight.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert {int(row["uav"]) for row in rows} == {1, 2}
    t = sorted({float(row["t_s"]) for row in rows})
    assert t[0] == 0.0 and t[-1] >= scenario.rendezvous_time and math.isclose(t[1] - t[0], 0.1, abs_tol=1e-6)
    assert result.report["wall_time_s"]["cpu_s"] > 0


def test_two_arduplanes_in_an_unknown_wind_are_replanned_in_flight(tmp_path):
    scenario = load_scenario(ROOT / "configs" / "paper-v-arduplane.toml").first(2)
    wind = (5.0, 0.0)  # from the south, unknown to the plan
    with ArduPlaneFleet(scenario, ArduPlaneFleetOptions(binary=BINARY, speedup=4.0, wind=wind)) as fleet:
        fleet.start()
        fleet.wait_holding(300.0)
        vehicles = [Vehicle(uav=u, connection=c, link=parse_link(c), system_id=s)
                    for u, c, s in fleet.connections]
        result = fly_live(scenario, vehicles, tmp_path / "out",
                          options=LiveOptions(lead=60.0, supervisor=True, replan=True, quiet=True))
    out = tmp_path / "out"
    assert (out / "replans.png").stat().st_size > 0
    r = json.loads((out / "report.json").read_text())
    assert r["flight"]["replanning"] is True
    used = [p for p in r["replans"] if p["vehicles_updated"]]
    assert used, r["replans"]
    first = used[0]
    assert first["wind_estimate"]["north_mps"] == pytest.approx(5.0, abs=0.5)
    assert first["handover_errors"] == {} and first["t_start_s"] > first["t_s"]
    assert {"t_s", "trigger", "wind_estimate", "objective", "solve_time_s", "vehicles_updated",
            "handover_wall_s", "measured_states"} <= set(first)
    # every UAV reached the rendezvous item of its last mission, on time and separated
    assert r["checks"]["rendezvous_reached"]["pass"]
    assert r["arrival_spread_s"] <= 0.5
    assert r["min_separation_m"]["value"] >= scenario.separation
    assert result.report["replans"] == r["replans"]
