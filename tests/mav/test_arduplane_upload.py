"""`rendezvous upload` against a real ArduPlane SITL (binary from $RENDEZVOUS_ARDUPLANE): the
mission and fence verify by download under ArduPlane's storage rules, the mission carries EAS
airspeeds inside the vehicle's AIRSPEED_MIN..MAX and no ground-speed items, no parameter changes,
and a plan outside the band is refused naming the leg."""

from __future__ import annotations

from pathlib import Path

import pytest
from rendezvous.mav.gcs.compare import compare_missions
from rendezvous.mav.gcs.params import MISSION_SENSITIVE, read_params, set_param
from rendezvous.mav.gcs.protocol import MavlinkLink, PymavlinkSession
from rendezvous.mav.gcs.vehicles import vehicles_toml
from rendezvous.mav.links import parse_link
from rendezvous.mav.missions.airspeed import AirspeedBand
from rendezvous.mav.missions.build import MissionOptions, timed_mission
from rendezvous.mav.missions.fence import fence_items
from rendezvous.mav.missions.items import CMD_DO_CHANGE_SPEED, SPEED_AIRSPEED
from rendezvous.planner.assignment import assign
from rendezvous.planner.guess import guess_plan
from rendezvous.planner.plan_io import save_plan
from rendezvous.planner.scenario import load_scenario
from rendezvous.sim.arduplane import ArduPlaneInstance, find_arduplane, wait_mission_storage, why_no_arduplane

# the vehicles here do not sit at their UAVs' planned starts (that check is tested on its own)
UPLOAD = ("upload", "--no-position-check")


BINARY = find_arduplane()
pytestmark = pytest.mark.skipif(BINARY is None, reason=f"no ArduPlane SITL: {why_no_arduplane()}")
ROOT = Path(__file__).resolve().parents[2]
UAV = 3


class Session:
    """A short-lived link to the instance (its SERIAL0 takes one client at a time)."""

    def __init__(self, inst: ArduPlaneInstance) -> None:
        self.link = MavlinkLink(parse_link(inst.connection))
        self.s = PymavlinkSession(self.link, inst.system_id)

    def __enter__(self) -> PymavlinkSession:
        self.s.connect(10.0)
        return self.s

    def __exit__(self, *exc: object) -> None:
        self.link.close()


def test_upload_to_arduplane_verifies_with_and_without_fence(tmp_path, run_cli):
    scenario = load_scenario(ROOT / "configs" / "paper-v-j3cub.toml")
    plan = guess_plan(scenario, assign(scenario))
    save_plan(plan, tmp_path / "plan.json")
    o = scenario.origin
    inst = ArduPlaneInstance.start(BINARY, UAV, (o.lat, o.lon, o.alt, 0.0))
    try:
        with Session(inst) as s:
            wait_mission_storage(s)
            before = read_params(s.channel, MISSION_SENSITIVE)
        assert set(before) == set(MISSION_SENSITIVE)
        band = AirspeedBand(before["AIRSPEED_MIN"], before["AIRSPEED_MAX"])
        vehicles = tmp_path / "vehicles.toml"
        vehicles.write_text(vehicles_toml([(UAV, inst.connection, UAV)]))

        # a real ArduPlane reports where it is: on the ground at home, not at UAV 3's planned start
        code, out, err = run_cli("upload", tmp_path / "plan.json", "--vehicles", vehicles, "--force",
                                 "--quiet")
        assert code == 1 and f"UAV {UAV}:" in err and f"from UAV {UAV}'s planned start" in err, err
        code, out, err = run_cli(*UPLOAD, tmp_path / "plan.json", "--vehicles", vehicles, "--force",
                                 "--quiet")
        assert code == 0, err
        assert "note: no vehicle for UAV 1, 2, 4, 5, 6, 7 of the plan" in err
        assert "1 missions uploaded and verified" in out and "ardupilot" in out
        code, out, err = run_cli(*UPLOAD, tmp_path / "plan.json", "--vehicles", vehicles, "--force",
                                 "--fence", "--fence-zone", "--uav", UAV, "--quiet")
        assert code == 0, err

        expected = timed_mission(plan, UAV, MissionOptions(autopilot="ardupilot", airspeed_band=band))
        with Session(inst) as s:
            held = s.download()
            fence = s.download(1)
            after = read_params(s.channel, MISSION_SENSITIVE)
        assert compare_missions(expected.items, held, "ardupilot") == []
        assert compare_missions(fence_items(scenario, True), fence, "ardupilot") == []
        # the exact comparison of today's verification would fail: radii, frames, centimetres
        assert compare_missions(expected.items, held, "generic")
        speeds = [it for it in held if it.command == CMD_DO_CHANGE_SPEED]
        assert speeds and all(int(it.param1) == SPEED_AIRSPEED for it in speeds)
        assert all(band.contains(it.param2) for it in speeds)
        true = timed_mission(plan, UAV, MissionOptions(autopilot="ardupilot"))
        tas = [it.param2 for it in true.items if it.command == CMD_DO_CHANGE_SPEED and it.param1 == 0]
        ratio = [e.param2 / t for e, t in zip(speeds, tas, strict=True)]
        assert 0.93 < min(ratio) <= max(ratio) < 0.96  # EAS at 890..1090 m AMSL
        assert after == before

        with Session(inst) as s:
            assert set_param(s.channel, "AIRSPEED_MAX", 22.0) == 22.0
        code, out, err = run_cli(*UPLOAD, tmp_path / "plan.json", "--vehicles", vehicles, "--force",
                                 "--quiet")
        assert code == 1
        assert f"UAV {UAV} failed (build)" in err and "outside the vehicle's AIRSPEED_MIN..AIRSPEED_MAX " \
                                                    "15..22 m/s EAS" in err
        with Session(inst) as s:
            assert compare_missions(expected.items, s.download(), "ardupilot") == []  # kept
    finally:
        inst.stop()
    assert not inst.alive() and not inst.workdir.exists()
