"""The [campaign] table: validated like every scenario key (bad keys exit 2 naming them), and the
draws: run i depends on (seed, i) alone, and each dispersion draws from its own stream."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rendezvous.planner.dispersions import (
    dispersed_scenarios,
    draw,
    load_dispersions,
    load_dispersions_file,
)
from rendezvous.planner.scenario import load_scenario

from rendezvous.infra.errors import InputError

ROOT = Path(__file__).resolve().parents[2]
PAIR = ROOT / "tests" / "workflows" / "campaign_scenario.toml"
V = ROOT / "configs" / "paper-v-j3cub.toml"
REFERENCE = ROOT / "configs" / "campaigns" / "wind5-light.toml"


@pytest.mark.parametrize("text, key", [
    ("[campaign.wind]\nsped = [0.0, 5.0]\n", "campaign.wind.sped"),
    ("[campaign]\nmodes = \"replan\"\n", "campaign.modes"),
    ("[campaign.initial]\nposition = -1.0\n", "campaign.initial.position"),
    ("[campaign.wind]\nknown = \"maybe\"\n", "campaign.wind.known"),
    ("[campaign.flight]\nturbulence = [3.0, 1.0]\n", "campaign.flight.turbulence"),
    ("[campaign.airframe]\nmass = \"5 %\"\n", "campaign.airframe.mass"),
    ("[campaign]\nmode = \"nominal\"\n[campaign.wind]\nknown = \"known\"\n", "campaign.wind.known"),
])
def test_bad_dispersion_keys_exit_2_naming_the_key(tmp_path, run_cli, text, key):
    f = tmp_path / "dispersions.toml"
    f.write_text(text)
    out = tmp_path / "out"
    code, stdout, stderr = run_cli("campaign", PAIR, "--runs", "2", "--out", out, "--dispersions", f)
    assert code == 2
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and str(f) in lines[0] and key in lines[0], stderr
    assert "Traceback" not in stderr and not out.exists()


def test_a_bad_key_in_the_scenarios_campaign_table_is_an_error_of_every_verb(tmp_path, run_cli):
    bad = tmp_path / "bad.toml"
    bad.write_text(PAIR.read_text().replace("[campaign.sensors]\nposition", "[campaign.sensors]\npositon"))
    for verb in (("campaign", bad, "--runs", "1", "--out", tmp_path / "c"),
                 ("plan", bad, "--out", tmp_path / "p")):
        code, _, stderr = run_cli(*verb)
        assert code == 2 and "campaign.sensors.positon" in stderr and str(bad) in stderr, stderr
    assert not (tmp_path / "c").exists() and not (tmp_path / "p").exists()


def test_the_flight_path_must_be_able_to_fly_the_dispersions(tmp_path, run_cli):
    f = tmp_path / "d.toml"
    f.write_text("[campaign.link]\nloss = 0.1\n")
    code, _, stderr = run_cli("campaign", PAIR, "--runs", "1", "--out", tmp_path / "o", "--dispersions", f)
    assert code == 2 and "campaign.link.loss" in stderr and "--mavlink" in stderr
    code, _, stderr = run_cli("campaign", PAIR, "--runs", "1", "--out", tmp_path / "o", "--mavlink")
    assert code == 2 and "campaign.sensors.position" in stderr


def test_reference_dispersions_file_reads_as_the_issue_states():
    d = load_dispersions_file(REFERENCE)
    assert d.mode == "replan" and d.initial.position == 20.0
    assert math.isclose(math.degrees(d.initial.course), 5.0)
    assert d.wind.speed == (0.0, 5.0) and d.wind.known_fraction == 0.0
    assert math.isclose(d.wind.direction[1] - d.wind.direction[0], 2 * math.pi)
    assert d.turbulence == (3.0, 3.0)


def test_run_i_depends_on_seed_and_i_alone():
    s = load_scenario(V)
    d = load_dispersions_file(REFERENCE)
    a = [draw(d, s, 1, i) for i in range(50)]
    assert draw(d, s, 1, 17) == a[17]  # drawn again, alone: the same
    assert draw(d, s, 2, 17) != a[17]
    speeds = np.array([x.wind_speed for x in a])
    assert speeds.min() >= 0.0 and speeds.max() <= 5.0 and np.ptp(speeds) > 3.0
    dirs = np.array([x.wind_from for x in a])
    assert dirs.min() >= 0.0 and dirs.max() <= 2 * math.pi and np.ptp(dirs) > math.pi
    dx = np.array([u.dx for x in a for u in x.uavs])
    assert 15.0 < dx.std() < 25.0  # 20 m standard deviation, 350 samples
    assert not any(x.wind_known for x in a)
    # adding a dispersion does not move the values the others draw
    more = load_dispersions({"initial": {"position": 20.0, "course": 5.0, "speed": 1.0},
                             "wind": {"speed": [0.0, 5.0]}, "flight": {"turbulence": 3.0},
                             "airframe": {"mass": 5.0}}, "x")
    b = draw(more, s, 1, 17)
    assert b.wind_speed == a[17].wind_speed and b.wind_from == a[17].wind_from
    assert [u.dx for u in b.uavs] == [u.dx for u in a[17].uavs]


def test_dispersed_scenarios_replan_and_nominal():
    s = load_scenario(V)
    d = load_dispersions({"initial": {"position": 20.0, "altitude": 500.0, "speed": 50.0},
                          "wind": {"speed": [4.0, 4.0], "direction": [90.0, 90.0], "known": 1.0}}, "x")
    dr = draw(d, s, 3, 0)
    planned, flown = dispersed_scenarios(s, dr, "replan")
    assert np.allclose(dr.wind, (0.0, -4.0), atol=1e-12)  # from the east: blowing west
    assert planned.wind == dr.wind and flown.sim.wind == dr.wind and planned.uavs == flown.uavs
    for u in flown.uavs:  # clipped to the limits however large the draw
        assert s.limits.altitude[0] <= u.position[2] <= s.limits.altitude[1]
        assert s.limits.speed[0] <= u.speed <= s.limits.speed[1]
        for o in s.obstacles:
            assert math.hypot(u.position[0] - o.center[0], u.position[1] - o.center[1]) >= o.radius
    planned, flown = dispersed_scenarios(s, dr, "nominal")
    assert planned is s and flown.uavs != s.uavs


def test_errors_are_input_errors():
    with pytest.raises(InputError, match="campaign.uav_loss.after"):
        load_dispersions({"uav_loss": {"after": [30.0, 10.0]}}, "f.toml")
