"""Seven J3Cubs of configs/paper-v-j3cub.toml flown in the SITL on missions that went through the
real upload path (rendezvous.mav.gcs.upload.upload_all: pymavlink, verified by download, started together into
a fleet process with a hold start). Slow: run with `pytest -m slow`.

Figures seen (calm air unless said):
- flyable synthetic plans from the paper's initial states: arrival within -0.06..+0.04 s of
  80 s (spread 0.10 s), 0.4-2.6 m from the planned point at t = 80 s;
- the same with 5 m/s of wind from the south the plan did not know: spread 0.18 s, <= 7.4 m;
- the initial-guess plan (not flyable for every UAV): the six UAVs whose guess stays inside the
  speed band arrive within +-0.08 s and 0.7-2.4 m; UAV 6, whose guess asks 17.8 m/s (the floor
  is 20), passes 76 m from its point 9.9 s early (204 m off at t = 80 s) and never reaches its
  rendezvous item.
"""

from __future__ import annotations

import numpy as np
import pytest
from rendezvous.mav.gcs.upload import Missions, UploadJob, upload_all
from rendezvous.mav.gcs.vehicles import Vehicle
from rendezvous.mav.links import parse_link
from rendezvous.mav.missions.build import build_missions
from rendezvous.planner.assignment import assign
from rendezvous.planner.guess import guess_plan
from rendezvous.planner.scenario import load_scenario
from rendezvous.sim.fleet import FleetOptions
from rendezvous.sim.fleetproc import FleetProcess

from rendezvous.testing.synthetic import synthetic_plan

pytestmark = pytest.mark.slow


def fly(plan, wind=None):
    sc = plan.scenario
    missions = build_missions(plan)
    with FleetProcess(sc, FleetOptions(base_port=0, speed=None, hold=True,
                                       duration=sc.rendezvous_time + 12.0, wind=wind),
                      max_wall=300.0) as fleet:
        jobs = [UploadJob(Vehicle(uav=u, connection=c, link=parse_link(c), system_id=s),
                          lambda autopilot, u=u: Missions(missions[u].items))
                for u, c, s in fleet.connections]
        reports = upload_all(jobs, autopilot="ardupilot", start=True)
        assert all(r.ok for r in reports), [(r.uav, r.stage, r.error) for r in reports]
        status = fleet.wait(120.0)
        assert status.started == tuple(u.id for u in sc.uavs)
        log = fleet.flight_log()
    rows = {}
    k_f = int(round(sc.rendezvous_time * sc.sim.rate))
    for tr in plan.trajectories:
        p = log.track(tr.id)
        goal = tr.states[-1, :3]
        d = np.linalg.norm(p - goal, axis=1)
        j = int(np.argmin(d))
        rvz = missions[tr.id].rendezvous_seq
        reached = rvz in [seq for _, seq, _ in log.reached[tr.id]]
        rows[tr.id] = (log.t[j] - sc.rendezvous_time, float(d[j]), float(np.linalg.norm(p[k_f] - goal)),
                       reached)
    return rows


def show(capsys, title, rows):
    with capsys.disabled():
        print(f"\n{title}: UAV  arrival_s  closest_m  error_at_tf_m")
        for uav, (dt, dmin, err, reached) in rows.items():
            print(f"{'':>{len(title)}}  {uav:3d}  {dt:+9.2f}  {dmin:9.1f}  {err:13.1f}"
                  + ("" if reached else "  (never reached its rendezvous item)"))


def test_seven_j3cubs_fly_flyable_plans_on_time(configs, capsys):
    sc = load_scenario(configs / "paper-v-j3cub.toml")
    rows = fly(synthetic_plan(sc, seed=11))
    show(capsys, "flyable plans, calm", rows)
    arrivals = [r[0] for r in rows.values()]
    assert all(r[3] for r in rows.values())  # every UAV reached its rendezvous item
    assert max(arrivals) - min(arrivals) < 0.3
    assert all(abs(r[0]) < 0.2 and r[2] < 5.0 for r in rows.values())


def test_unknown_wind_is_absorbed_by_time_tracking(configs, capsys):
    sc = load_scenario(configs / "paper-v-j3cub.toml")
    rows = fly(synthetic_plan(sc, seed=11), wind=(5.0, 0.0))
    show(capsys, "flyable plans, 5 m/s wind unknown to the plan", rows)
    arrivals = [r[0] for r in rows.values()]
    assert all(r[3] for r in rows.values())
    assert max(arrivals) - min(arrivals) < 0.5
    assert all(r[2] < 10.0 for r in rows.values())


def test_seven_j3cubs_fly_the_initial_guess_plan(configs, capsys):
    sc = load_scenario(configs / "paper-v-j3cub.toml")
    plan = guess_plan(sc, assign(sc))
    rows = fly(plan)
    show(capsys, "initial-guess plan", rows)
    lo, hi = sc.limits.speed
    inside = []
    for tr in plan.trajectories:
        ground = np.hypot(*np.diff(tr.states[:, :2], axis=0).T) / np.diff(tr.t)
        if lo <= ground.min() and ground.max() <= hi:
            inside.append(tr.id)
    assert len(inside) >= 5
    for uav in inside:  # the UAVs whose guess the airframe can fly arrive on time
        dt, _, err, reached = rows[uav]
        assert reached and abs(dt) < 0.2 and err < 5.0, (uav, rows[uav])
