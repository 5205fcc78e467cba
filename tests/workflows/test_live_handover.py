"""The live replanner's hand-over (`LiveReplanner`) against our own vehicle endpoints on 127.0.0.1,
over real MAVLink, with the time-on-target supervisor commanding meanwhile: a replan of two UAVs
handed over while one vehicle refuses its new mission (it keeps its old one, is reported, and the
other, the mixed plan not separated, is given its old mission back); an error in the bookkeeping
after the uploads (the vehicles that switched are recorded as switched, the replan with the error,
the plan flown and the supervisor's reference follow them); a vehicle refusing the switch to its
verified new mission given its old one back; one that cannot be given its old mission back flying
(and the plan flown showing) its new one; the output folder's replans/."""

from __future__ import annotations

import time

import numpy as np
import pytest
from rendezvous.mav.gcs.compare import compare_missions
from rendezvous.mav.gcs.vehicles import Vehicle
from rendezvous.mav.links import parse_link
from rendezvous.mav.missions.airspeed import AirspeedBand
from rendezvous.mav.missions.build import build_missions, timed_mission
from rendezvous.mav.missions.geodesy import home_of
from rendezvous.mav.vehicle.endpoint import VehicleEndpoint
from rendezvous.mav.vehicle.mission_server import MAV_MISSION_ACCEPTED, MAV_MISSION_DENIED
from rendezvous.planner.hierarchy import plan as make_plan
from rendezvous.planner.plan_io import load_plan
from rendezvous.planner.replan import ReplanOptions, replan
from rendezvous.planner.scenario import load_scenario

from rendezvous.infra.resources import config_path
from rendezvous.testing.standalone import PointVehicle, StandaloneFleet
from rendezvous.workflows.live import _Fleet
from rendezvous.workflows.live_replan import LiveReplanner, LiveReplanOptions, same_point, spliced
from rendezvous.workflows.replan import ReplanLoopOptions, mixed_plan, node_separation
from rendezvous.workflows.supervisor import Supervisor

LEAD = 8.0  # s of vehicle time from the start of the hand-over to its node


class CarryOn(PointVehicle):
    """Our point vehicle, carrying on from its current item *number* when it is given a new
    mission in AUTO, as ArduPlane does (the point vehicle starts it again)."""

    deny_switch = False  # set: DO_SET_MISSION_CURRENT refused (DENIED)

    def on_set_current(self, seq: int, now: float) -> bool:
        return False if self.deny_switch else super().on_set_current(seq, now)

    def on_mission_changed(self, mission_type: int, items: list, now: float) -> None:
        keep = self.current
        super().on_mission_changed(mission_type, items, now)
        if mission_type == 0 and items and self.mode == "AUTO":
            self.current = min(keep, len(items) - 1)


@pytest.fixture(scope="module")
def replanned():
    """A two-UAV plan, and its replan at 20 s in a 2 m/s wind from the south (both UAVs change;
    with one of them on its old trajectory the two come closer than R)."""
    s = load_scenario(config_path("paper-v-j3cub.toml")).first(2)
    p = make_plan(s)
    r = replan(p, 20.0, {tr.id: tr.states[10].copy() for tr in p.trajectories}, (2.0, 0.0),
               ReplanOptions(latency=3.0))
    assert r.usable and r.t_start == pytest.approx(24.0)
    return p, r


class Live:
    """Two of our vehicles flying the plan's missions in AUTO (held still), reached as `fly --live`
    reaches a fleet, with the supervisor and the live replanner on them."""

    def __init__(self, p, refuse: set[int], refuse_second: set[int] = frozenset()) -> None:
        self.locked = False  # set: the vehicles in `refuse` refuse every mission item, those in
        # `refuse_second` every one after their first mission
        uploads = dict.fromkeys(refuse_second, 0)

        def validate(uav: int):
            def check(item, mission_type) -> int:
                if self.locked and uav in refuse_second and item.seq == 0:
                    uploads[uav] += 1
                denied = uav in refuse or uploads.get(uav, 0) > 1
                return MAV_MISSION_DENIED if self.locked and denied else MAV_MISSION_ACCEPTED
            return check

        home = home_of(p.scenario.origin)
        self.endpoints = [VehicleEndpoint(CarryOn(home[0] + 0.001 * u, home[1], home[2] + 500.0,
                                                  moving=False), u, validate=validate(u))
                          for u in (1, 2)]
        self.sim = StandaloneFleet(self.endpoints, [1, 2], max_seconds=60.0).start()
        self.vehicles = {u: Vehicle(uav=u, connection=ep.connection, link=parse_link(ep.connection),
                                    system_id=u) for u, ep in zip((1, 2), self.endpoints, strict=True)}
        self.fleet = _Fleet(list(self.vehicles.values()))
        self.p, self.home = p, home
        self.missions = build_missions(p)

    def start(self, r) -> LiveReplanner:
        from rendezvous.mav.gcs.upload import Missions, UploadJob, upload_all

        for s in self.fleet.sessions.values():
            s.connect(5.0)
        reports = upload_all([UploadJob(v, lambda _ap, u=u: Missions(self.missions[u].items))
                              for u, v in self.vehicles.items()], start=True, links=self.fleet.links)
        assert all(rep.ok for rep in reports), [rep.error for rep in reports]
        self.locked = True
        tel = self.fleet.telemetry
        deadline = time.monotonic() + 5.0
        while any(t.count() < 3 for t in tel.values()) and time.monotonic() < deadline:
            time.sleep(0.02)
        now = time.monotonic()
        self.boot0 = {u: t.vehicle_time(now, 1.0) - (r.t_start - LEAD) for u, t in tel.items()}
        self.supervisor = Supervisor(self.p, self.missions, self.fleet.sessions, tel, self.boot0, self.home,
                                     {u: AirspeedBand(15.0, 30.0) for u in tel}, {u: 1.0 for u in tel})
        return LiveReplanner(self.p, self.missions, {u: m.options for u, m in self.missions.items()},
                             self.vehicles, self.fleet.sessions, tel, self.fleet.links, self.boot0, self.home,
                             1.0, self.supervisor, LiveReplanOptions(loop=ReplanLoopOptions(enabled=False)))

    def held(self, uav: int):
        with self.sim.lock:
            return self.endpoints[uav - 1].missions.items()

    def set_current(self, uav: int, seq: int) -> None:
        with self.sim.lock:
            self.endpoints[uav - 1].vehicle.current = seq
        ch = self.fleet.sessions[uav].channel
        assert ch.wait_for(lambda: getattr(ch.latest.get("MISSION_CURRENT"), "seq", None) == seq, 3.0)

    def past_the_splice(self, r, uav: int) -> tuple[dict[int, list], int]:
        """UAV `uav` already past the splice of replan `r`, flying to a point its new mission
        moves (so it is switched to the new mission's first node): (the missions held before,
        the splice's first item)."""
        old = {u: list(m.items) for u, m in self.missions.items()}
        new, cut = spliced(self.missions[uav], 0.0, timed_mission(r.sub, uav, self.missions[uav].options),
                           r.t_start)
        self.set_current(uav, next(k for k in range(cut, len(old[uav])) if old[uav][k].command == 16
                                   and not same_point(old[uav], new.items, k)))
        return old, cut

    def fly(self, rp: LiveReplanner, r) -> dict:
        """The hand-over of `r`, the supervisor and the replanner stepped as the flight loop does."""
        rec = rp.start("test", r.wind, result=r)
        deadline = time.monotonic() + 20.0
        while rp.busy and time.monotonic() < deadline:
            self.supervisor.step()
            rp.step()
            time.sleep(0.02)
        rp.step()
        assert not rp.busy
        return rec

    def close(self) -> None:
        self.fleet.close()
        self.sim.stop()


@pytest.fixture
def live(replanned):
    made: list[Live] = []

    def make(refuse: set[int] = frozenset(), refuse_second: set[int] = frozenset()) -> Live:
        made.append(Live(replanned[0], set(refuse), set(refuse_second)))
        return made[-1]

    yield make
    for lv in made:
        lv.close()


def test_a_vehicle_refusing_its_new_mission_keeps_the_old_one(replanned, live, tmp_path):
    p, r = replanned
    lv = live({2})
    rp = lv.start(r)
    # UAV 1 already past the splice, flying to a point the new mission moves: it is switched to
    # the new mission's first node
    old, cut = lv.past_the_splice(r, 1)
    rec = lv.fly(rp, r)
    assert "error" not in rec and rec["status"] == r.status
    assert rec["vehicles_changed"] == [1, 2]
    assert rec["vehicles_refused"] == [2] and "upload" in rec["handover_errors"]["2"]
    assert rec["switched_to"]["1"] == cut and rec["switched_to"]["2"] is None
    assert compare_missions(old[2], lv.held(2), "generic") == []  # its old mission, never replaced
    # the mixed plan (UAV 2 on its old trajectory) is not separated: UAV 1 went back too
    sep = node_separation(mixed_plan(p, r.plan, [2]), r.k_start)
    assert rec["mixed_separation_m"] == pytest.approx(sep) and sep < p.scenario.separation
    assert rec["vehicles_reverted"] == [1] and rec["vehicles_updated"] == []
    assert "restore_errors" not in rec
    assert compare_missions(old[1], lv.held(1), "generic") == []
    assert rp.plan is p and rp.missions == lv.missions and len(rp.segments) == 1
    # the supervisor's commands and the hand-over's on the same vehicles: every ack counted
    tracks = lv.supervisor.tracks
    deadline = time.monotonic() + 10.0  # the last acks may still be on their way (a loaded machine)
    while True:
        for u, tr in tracks.items():
            lv.supervisor._drain(u, tr)
        if all(tr.acked + tr.refused == tr.sent for tr in tracks.values()) or time.monotonic() > deadline:
            break
        time.sleep(0.05)
    for u, tr in tracks.items():
        assert tr.sent > 0 and tr.acked + tr.refused == tr.sent, (u, tr.sent, tr.acked, tr.refused)
    # the output folder: the missions sent and the plan flown after the hand-over (unchanged)
    out = rp.write_outputs(tmp_path)
    assert out == {"final_plan": "replans/final/plan.json"} and rec["output_dir"] == "replans/replan-01"
    sent = tmp_path / "replans" / "replan-01"
    assert sorted(f.name for f in (sent / "missions").glob("*.plan")) == ["uav1.plan", "uav2.plan"]
    for d in (sent, tmp_path / "replans" / "final"):
        flown = load_plan(d / "plan.json")
        for tr in p.trajectories:
            assert np.allclose(flown.trajectory(tr.id).states, tr.states)


def test_an_error_after_the_uploads_keeps_the_record_and_the_fleet_consistent(replanned, live, tmp_path,
                                                                                monkeypatch):
    import rendezvous.workflows.replan as loop

    p, r = replanned
    lv = live()
    rp = lv.start(r)
    before = {u: tr.p.copy() for u, tr in lv.supervisor.tracks.items()}

    def broken(plan, k0):
        raise RuntimeError("bookkeeping failed")

    monkeypatch.setattr(loop, "node_separation", broken)  # after every vehicle took its new mission
    rec = lv.fly(rp, r)
    assert rec["status"] == r.status and "RuntimeError: bookkeeping failed" in rec["error"]
    assert rec["vehicles_updated"] == [1, 2] and rec["vehicles_refused"] == []
    assert rec["handover_errors"] == {}
    for u in (1, 2):  # what each vehicle holds is what the replanner says it flies
        assert rp.missions[u] is not lv.missions[u]
        assert compare_missions(rp.missions[u].items, lv.held(u), "generic") == []
        assert np.allclose(rp.plan.trajectory(u).states, r.plan.trajectory(u).states)
        assert u in rp.switched_at
        assert not np.array_equal(lv.supervisor.tracks[u].p, before[u])  # it follows the new plan
    assert len(rp.segments) == 2
    rp.write_outputs(tmp_path)
    flown = load_plan(tmp_path / "replans" / "replan-01" / "plan.json")
    final = load_plan(tmp_path / "replans" / "final" / "plan.json")
    for u in (1, 2):
        assert np.allclose(flown.trajectory(u).states, r.plan.trajectory(u).states)
        assert np.allclose(final.trajectory(u).states, r.plan.trajectory(u).states)


def test_a_vehicle_refusing_the_switch_is_given_its_old_mission_back(replanned, live):
    p, r = replanned
    lv = live()
    rp = lv.start(r)
    old, _ = lv.past_the_splice(r, 1)
    with lv.sim.lock:
        lv.endpoints[0].vehicle.deny_switch = True
    rec = lv.fly(rp, r)
    assert "error" not in rec
    assert rec["vehicles_refused"] == [1] and "switch" in rec["handover_errors"]["1"]
    # verified but not switched: its old mission uploaded again (its switch refused once more)
    assert compare_missions(old[1], lv.held(1), "generic") == []
    assert "1" in rec["restore_errors"]
    assert rp.missions[1] is lv.missions[1]  # it holds its old mission
    # UAV 1 on its old trajectory keeps R from UAV 2's new one: UAV 2 keeps its new mission
    assert node_separation(mixed_plan(p, r.plan, [1]), r.k_start) >= p.scenario.separation
    assert rec["vehicles_updated"] == [2] and "vehicles_reverted" not in rec
    assert compare_missions(rp.missions[2].items, lv.held(2), "generic") == []
    assert np.allclose(rp.plan.trajectory(1).states, p.trajectory(1).states)
    assert np.allclose(rp.plan.trajectory(2).states, r.plan.trajectory(2).states)


def test_a_vehicle_that_cannot_be_given_its_old_mission_back_flies_its_new_one(replanned, live):
    p, r = replanned
    lv = live({2}, refuse_second={1})  # UAV 2 refuses its new mission, UAV 1 takes it, then
    rp = lv.start(r)  # refuses its old one back
    old, _ = lv.past_the_splice(r, 1)
    rec = lv.fly(rp, r)
    assert "error" not in rec and rec["vehicles_refused"] == [2]
    # the mixed plan is not separated, so UAV 1 was to go back, and could not
    assert rec["mixed_separation_m"] < p.scenario.separation
    assert "1" in rec["restore_errors"] and rec["vehicles_reverted"] == []
    assert rec["vehicles_updated"] == [1]
    assert compare_missions(rp.missions[1].items, lv.held(1), "generic") == []  # its new one
    assert compare_missions(old[2], lv.held(2), "generic") == []
    # the plan flown says what each flies: UAV 1 its new trajectory, UAV 2 its old one
    assert np.allclose(rp.plan.trajectory(1).states, r.plan.trajectory(1).states)
    assert np.allclose(rp.plan.trajectory(2).states, p.trajectory(2).states)
    assert rec["flown_separation_m"] == pytest.approx(node_separation(rp.plan, r.k_start))
    assert len(rp.segments) == 2


def test_a_vehicle_refusing_the_switch_that_keeps_its_new_mission_flies_it(replanned, live):
    """Its new mission verified, its switch refused, and its old one not taken back: it flies the
    new one (it holds it), and the plan flown says so."""
    p, r = replanned
    lv = live(refuse_second={1})
    rp = lv.start(r)
    old, _ = lv.past_the_splice(r, 1)
    with lv.sim.lock:
        lv.endpoints[0].vehicle.deny_switch = True
    rec = lv.fly(rp, r)
    assert "error" not in rec and "switch" in rec["handover_errors"]["1"]
    assert "1" in rec["restore_errors"]
    assert rec["vehicles_refused"] == [] and rec["vehicles_updated"] == [1, 2]
    assert compare_missions(rp.missions[1].items, lv.held(1), "generic") == []  # its new one
    assert rp.missions[1] is not lv.missions[1]
    for u in (1, 2):
        assert np.allclose(rp.plan.trajectory(u).states, r.plan.trajectory(u).states)
    assert rec["flown_separation_m"] == pytest.approx(node_separation(rp.plan, r.k_start))
