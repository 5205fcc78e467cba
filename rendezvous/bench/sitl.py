"""`rendezvous bench sitl`: the real-time factor of the SITL fleet, as verification runs it.

The 7 UAVs of configs/paper-v-j3cub.toml (or another scenario) get missions built from its
initial-guess plan (`rendezvous.planner.guess`: realistic paths, not necessarily flyable to the metre),
uploaded and verified by our pymavlink client (`rendezvous.mav.gcs.upload.upload_all`) into a fleet running
in a child process with a hold start, started together; the fleet then flies `seconds` of
simulated time as fast as possible with MAVLink serviced after every step (telemetry at
simulated-time rates to the connected ground station). The figure is simulated time / wall time
of that flight. For comparison, the same flight in-process without MAVLink, and the bare JSBSim
loop (the aircraft alone, no autopilot).
"""

from __future__ import annotations

import time
from pathlib import Path

from rendezvous.infra.output import write_json
from rendezvous.infra.resources import config_path

TARGET_RTF = 50.0
DEFAULT_SCENARIO = config_path("paper-v-j3cub.toml")


def _missions(scenario):  # noqa: ANN001, ANN202
    from rendezvous.mav.missions.build import build_missions
    from rendezvous.planner.assignment import assign
    from rendezvous.planner.guess import guess_plan

    return build_missions(guess_plan(scenario, assign(scenario)))


def _in_process(scenario, missions, seconds: float) -> float:  # noqa: ANN001
    from rendezvous.sim.fleet import Fleet, FleetOptions

    with Fleet(scenario, FleetOptions(mavlink=False, speed=None, duration=seconds)) as fleet:
        for v in fleet.vehicles:
            v.on_mission_changed(0, missions[v.uav_id].items, 0.0)
            v.on_mission_start(0, 0, 0.0)
        t0 = time.perf_counter()
        fleet.run()
        return time.perf_counter() - t0


def _bare(scenario, seconds: float) -> float:  # noqa: ANN001
    from rendezvous.sim.fleet import build_vehicle

    vehicles = [build_vehicle(scenario, i) for i in range(scenario.n)]
    steps = int(round(seconds * scenario.sim.rate))
    runs = [v.aircraft.fdm.run for v in vehicles]
    t0 = time.perf_counter()
    for _ in range(steps):
        for r in runs:
            r()
    return time.perf_counter() - t0


def run(scenario_path: Path | None, seconds: float, out: Path | None) -> int:
    from rendezvous.mav.gcs.upload import Missions, UploadJob, upload_all
    from rendezvous.mav.gcs.vehicles import Vehicle
    from rendezvous.mav.links import parse_link
    from rendezvous.planner.scenario import load_scenario
    from rendezvous.sim.fleet import FleetOptions
    from rendezvous.sim.fleetproc import FleetProcess

    scenario = load_scenario(scenario_path or DEFAULT_SCENARIO)
    missions = _missions(scenario)
    steps = int(round(seconds * scenario.sim.rate))
    print(f"SITL benchmark: {scenario.n} x {scenario.sim.airframe} ({scenario.name}), {seconds:g} s "
          f"simulated at {scenario.sim.rate:g} Hz ({steps} lockstep steps)")
    t0 = time.perf_counter()
    with FleetProcess(scenario, FleetOptions(base_port=0, speed=None, hold=True, duration=seconds),
                      max_wall=300.0) as fleet:
        t_ready = time.perf_counter() - t0
        jobs = [UploadJob(Vehicle(uav=uav, connection=conn, link=parse_link(conn), system_id=sid),
                          lambda autopilot, u=uav: Missions(missions[u].items))
                for uav, conn, sid in fleet.connections]
        t1 = time.perf_counter()
        reports = upload_all(jobs, autopilot="ardupilot", start=True, discovery_timeout=10.0)
        t_upload = time.perf_counter() - t1
        failed = [r for r in reports if not r.ok]
        if failed:
            for r in failed:
                print(f"  UAV {r.uav}: {r.stage} failed: {r.error}")
            return 1
        status = fleet.wait(300.0)
    rtf = seconds / status.wall_flight
    print(f"  fleet process ready (spawn, load, trim)   {t_ready:6.2f} s  (build {status.wall_build:.2f} s)")
    print(f"  upload + verify + start, {scenario.n} vehicles     {t_upload:6.2f} s")
    print(f"  flight with MAVLink serviced            {status.wall_flight:6.2f} s  "
          f"real-time factor {rtf:6.1f}x  (target >= {TARGET_RTF:g}x: "
          f"{'met' if rtf >= TARGET_RTF else 'MISSED'})")
    t_inproc = _in_process(scenario, missions, seconds)
    print(f"  same flight in-process, no MAVLink      {t_inproc:6.2f} s  real-time factor "
          f"{seconds / t_inproc:6.1f}x")
    t_bare = _bare(scenario, seconds)
    print(f"  bare JSBSim loop (no autopilot)         {t_bare:6.2f} s  real-time factor "
          f"{seconds / t_bare:6.1f}x")
    print("timings are wall time on a shared 2-core machine: noisy upper bounds")
    if out is not None:
        write_json(Path(out) / "bench_sitl.json", {
            "aircraft": scenario.n, "airframe": scenario.sim.airframe, "seconds": seconds,
            "rate_hz": scenario.sim.rate, "steps": steps, "ready_s": t_ready, "build_s": status.wall_build,
            "upload_s": t_upload, "flight_s": status.wall_flight, "rtf": rtf, "target_rtf": TARGET_RTF,
            "in_process_no_mavlink_s": t_inproc, "bare_jsbsim_s": t_bare})
        print(f"wrote {Path(out) / 'bench_sitl.json'}")
    return 0
