"""ArduPlane's and PX4's storage rules (measured on ArduPlane 4.7 SITL, docs/arduplane.md) and the
verification that accepts an item read back in its stored form; EAS conversion and the band."""

from __future__ import annotations

import pytest
from rendezvous.mav.gcs.compare import compare_missions
from rendezvous.mav.gcs.storage import stored_item
from rendezvous.mav.missions.airspeed import AirspeedBand, eas_from_tas, tas_from_eas
from rendezvous.mav.missions.build import MissionOptions, timed_mission
from rendezvous.mav.missions.items import MissionItem

X, Y = 474202234, 85614943


def wp(command=16, frame=6, **k):
    return MissionItem(seq=1, frame=frame, command=command, x=X, y=Y, **k)


# (uploaded, what the ArduPlane SITL gave back) pairs, as measured
MEASURED = [
    (wp(param1=5.0, param2=29.83, param3=12.7, param4=33.0, z=600.6099),
     wp(frame=3, param2=29.0, param3=12.0, z=600.5999755859375)),
    (wp(param2=300.0, z=-3.257), wp(frame=3, param2=255.0, z=-3.25)),
    (wp(frame=5, param2=0.7, z=700.999), wp(frame=0, z=700.989990234375)),
    (wp(17, param3=-300.4, z=600.0), wp(17, frame=3, param3=-300.0, z=600.0)),
    (wp(17, param3=612.7, z=600.0), wp(17, frame=3, param3=612.0, z=600.0)),
    (wp(19, param1=20.0, param3=-80.4, z=600.0), wp(19, frame=3, param1=20.0, param3=-1.0, z=600.0)),
    (wp(19, param1=20.0, param3=80.4, z=600.0), wp(19, frame=3, param1=20.0, param3=1.0, z=600.0)),
    (MissionItem(seq=1, frame=2, command=178, param2=27.3, param3=-1.0),
     MissionItem(seq=1, frame=0, command=178, param2=27.299999237060547, param3=-1.0)),
]


@pytest.mark.parametrize("sent,got", MEASURED)
def test_ardupilot_storage_rules_reproduce_the_measured_downloads(sent, got):
    pred = stored_item(sent, "ardupilot")
    assert pred is not None
    assert pred.frame == got.frame and pred.z == pytest.approx(got.z, abs=1e-6)
    assert (pred.param1, pred.param2, pred.param3, pred.param4) == pytest.approx(
        (got.param1, got.param2, got.param3, got.param4), abs=1e-6)
    home = MissionItem(seq=0, frame=0, command=16)
    assert compare_missions([home, sent], [home, got], "ardupilot") == []
    if sent != got:
        assert compare_missions([home, sent], [home, got], "generic")


def test_a_real_difference_is_still_reported_against_the_stored_form():
    home = MissionItem(seq=0, frame=0, command=16)
    sent = wp(param2=29.83, z=600.6)
    diffs = compare_missions([home, sent], [home, wp(frame=3, param2=28.0, z=600.6)], "ardupilot")
    assert diffs == ["item 1: param2 28.0, expected as ardupilot stores it 29.0"]
    assert compare_missions([home, sent], [home, wp(frame=3, param2=29.0, z=610.0)], "ardupilot")


def test_px4_returns_waypoint_param3_as_zero():
    sent = wp(param3=5.0, param2=10.0, z=500.0).with_seq(0)
    got = wp(param3=0.0, param2=10.0, z=500.0, current=1).with_seq(0)
    assert compare_missions([sent], [got], "px4") == []
    assert compare_missions([sent], [got], "generic")


def test_eas_conversion_and_the_band():
    assert float(eas_from_tas(30.0, 0.0)) == pytest.approx(30.0)
    assert float(eas_from_tas(30.0, 1088.0)) / 30.0 == pytest.approx(0.948, abs=0.002)
    assert float(tas_from_eas(eas_from_tas(27.0, 2000.0), 2000.0)) == pytest.approx(27.0)
    band = AirspeedBand(15.0, 35.0)
    assert band.contains(15.0) and not band.contains(35.1) and band.clip(40.0, 1.0) == 34.0
    with pytest.raises(ValueError):
        AirspeedBand(20.0, 10.0)


def test_arduplane_missions_carry_eas_airspeeds_and_no_ground_speed(j3cub_plan):
    plain = timed_mission(j3cub_plan, 2, MissionOptions(autopilot="ardupilot"))
    band = AirspeedBand(15, 35)
    eas = timed_mission(j3cub_plan, 2, MissionOptions(autopilot="ardupilot", airspeed_band=band))
    assert any(it.command == 178 and it.param1 == 1 for it in plain.items)
    assert not any(it.command == 178 and it.param1 == 1 for it in eas.items)
    air = [it.param2 for it in plain.items if it.command == 178 and it.param1 == 0]
    air_eas = [it.param2 for it in eas.items if it.command == 178]
    assert len(air) == len(air_eas) and all(0.9 < e / a < 0.97 for e, a in zip(air_eas, air, strict=True))
    assert [w.t for w in eas.planned] == [w.t for w in plain.planned]
    with pytest.raises(ValueError, match=r"UAV 2: leg 1 needs an airspeed of .* outside the vehicle's "
                                         r"AIRSPEED_MIN..AIRSPEED_MAX 15..20 m/s EAS"):
        timed_mission(j3cub_plan, 2, MissionOptions(autopilot="ardupilot",
                                                    airspeed_band=AirspeedBand(15, 20)))


@pytest.fixture(scope="module")
def j3cub_plan():
    from pathlib import Path

    from rendezvous.planner.assignment import assign
    from rendezvous.planner.guess import guess_plan
    from rendezvous.planner.scenario import load_scenario

    s = load_scenario(Path(__file__).resolve().parents[2] / "configs" / "paper-v-j3cub.toml")
    return guess_plan(s, assign(s))
