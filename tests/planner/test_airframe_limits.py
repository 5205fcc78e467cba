"""Plans the airframe can fly (planner side): the energy-rate constraint holds between
the nodes of a delivered plan, a speed table bound is respected, and a plan made in a known wind
ends in formation, in the zone, when re-integrated in that wind."""

from __future__ import annotations

import numpy as np
from rendezvous.planner import dynamics
from rendezvous.planner.hierarchy import plan
from rendezvous.planner.scenario import G, load_scenario, scenario_from_dict


def j3cub(configs, **limits):  # noqa: ANN001
    data = load_scenario(configs / "paper-v-j3cub.toml").to_dict()
    data["limits"].update(limits)
    return data


def energy_on_grid(s, tr, dt=0.02):  # noqa: ANN001
    wind = np.array(s.wind) if any(s.wind) else None
    t, x = dynamics.integrate_foh(tr.states[0], tr.controls, tr.t, dt, wind)
    u1 = np.interp(t, tr.t, tr.u1)
    u2 = np.interp(t, tr.t, tr.u2)
    return x, G * np.sin(x[:, 5]) + u1, u2


def test_energy_rate_holds_on_the_fine_grid_of_a_delivered_plan(configs):
    s = scenario_from_dict(j3cub(configs, energy_rate=[-0.55, 0.75]))
    p = plan(s)
    assert p.status == "converged", p.info.diagnosis
    worst = []
    for tr in p.trajectories:
        _, e, _ = energy_on_grid(s, tr)
        worst.append((e.min(), e.max()))
        assert e.max() <= 0.75 + 0.005 and e.min() >= -0.55 - 0.005
    # the constraint is active somewhere: the box limits alone allow about +-1.36 m/s^2
    assert max(hi for _, hi in worst) > 0.7 or min(lo for lo, _ in worst) < -0.5


def test_energy_rate_table_depends_on_speed_and_turn_rate(configs):
    table = {"speed": [20.0, 30.0, 40.0], "lateral": [0.0, 5.0],
             "min": [[-0.6, -0.65, -0.7], [-0.8, -0.85, -0.9]],
             "max": [[0.8, 0.9, 0.6], [0.4, 0.6, 0.3]]}
    s = scenario_from_dict(j3cub(configs, energy_rate=table))
    p = plan(s)
    assert p.status == "converged", p.info.diagnosis
    for tr in p.trajectories:
        x, e, u2 = energy_on_grid(s, tr)
        lo, hi = s.limits.energy_rate.bounds(x[:, 3], np.abs(u2))
        assert np.all(e <= hi + 0.005) and np.all(e >= lo - 0.005)


def test_a_plan_in_a_known_wind_ends_in_formation_when_flown_in_that_wind(configs):
    data = j3cub(configs, energy_rate=[-0.55, 0.75])
    data["wind"] = {"velocity": [0.0, 5.0]}  # 5 m/s from the west
    s = scenario_from_dict(data)
    p = plan(s)
    assert p.status == "converged", p.info.diagnosis
    offs = s.formation.offsets[[tr.point - 1 for tr in p.trajectories]]

    def flown(wind):  # noqa: ANN001
        ends = []
        for tr in p.trajectories:
            _, x = dynamics.integrate_foh(tr.states[0], tr.controls, tr.t, 0.02, wind)
            ends.append(x[-1, :3])
        ends = np.array(ends)
        ref = np.mean(ends[:, :2] - offs[:, :2], axis=0)
        return ref, float(np.linalg.norm(ends[:, :2] - offs[:, :2] - ref, axis=-1).max())

    ref, err = flown(np.array([0.0, 5.0]))
    assert err < 3.0
    assert np.linalg.norm(ref - np.array(s.zone.center)) <= s.zone.radius + 1.0
    # the wind is really in the plan: the same controls flown in calm air end 400 m further west
    calm_ref, _ = flown(None)
    np.testing.assert_allclose(ref - calm_ref, [0.0, 5.0 * s.rendezvous_time], atol=1.0)
    for tr in p.trajectories:  # the planned airspeed stays inside the band less the headroom
        lo, hi = s.limits.planning_speed
        assert tr.V.min() >= lo - 1e-3 and tr.V.max() <= hi + 1e-3
    # the ground track feels the wind: ground speed differs from airspeed by up to 5 m/s
    tr = p.trajectories[0]
    ground = np.hypot(tr.V * np.cos(tr.gamma) * np.cos(tr.chi),
                      tr.V * np.cos(tr.gamma) * np.sin(tr.chi) + 5.0)
    assert np.abs(ground - tr.V * np.cos(tr.gamma)).max() > 2.0
