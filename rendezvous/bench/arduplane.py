"""`rendezvous bench arduplane`: ArduPlane SITL aircraft flying the paper V through `fly --live`,
with and without the time-on-target supervisor (and with `--replan` also with in-flight
replanning), calm and in a wind the planner does not know.

For every case (wind, supervisor off/on) a fresh fleet (`rendezvous.sim.arduplane_fleet`) is
started and held at the starts, then `rendezvous.workflows.live.fly_live` plans, uploads, starts
and records; the table has the arrival spread, the largest formation error and the smallest
separation (the report's figures), the ground station's CPU and wall time of the live run and
the ArduPlane processes' CPU over it. Without a binary ($RENDEZVOUS_ARDUPLANE or --arduplane) it
says so and exits 2.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

from rendezvous.infra.errors import InputError
from rendezvous.infra.output import write_json
from rendezvous.infra.resources import config_path

DEFAULT_SCENARIO = config_path("paper-v-arduplane.toml")


def _cpu(pid: int) -> float:
    try:
        st = Path(f"/proc/{pid}/stat").read_text().split()
        return (int(st[13]) + int(st[14])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return float("nan")


def run_case(scenario: Any, binary: Path, wind: tuple[float, float], supervisor: bool, speed: float,
             lead: float, out: Path, replan: bool = False) -> dict[str, Any]:
    from rendezvous.mav.gcs.vehicles import Vehicle
    from rendezvous.mav.links import parse_link
    from rendezvous.sim.arduplane_fleet import ArduPlaneFleet, ArduPlaneFleetOptions
    from rendezvous.workflows.fly import FlyError
    from rendezvous.workflows.live import LiveOptions, fly_live

    case = {"uavs": scenario.n, "wind_mps": list(wind), "supervisor": supervisor, "replanning": replan}
    t0 = time.monotonic()
    with ArduPlaneFleet(scenario, ArduPlaneFleetOptions(binary=binary, speedup=speed, wind=wind)) as fleet:
        fleet.start()
        fleet.wait_holding()
        case["hold_wall_s"] = time.monotonic() - t0
        ap0 = sum(_cpu(a.instance.process.pid) for a in fleet.aircraft if a.instance)
        vehicles = [Vehicle(uav=u, connection=c, link=parse_link(c), system_id=s)
                    for u, c, s in fleet.connections]
        t1, c1 = time.monotonic(), time.process_time()
        try:
            options = LiveOptions(lead=lead, supervisor=supervisor, quiet=True, replan=replan)
            result = fly_live(scenario, vehicles, out, options=options)
        except FlyError as exc:
            return {**case, "error": str(exc)}
        case["live_wall_s"] = time.monotonic() - t1
        case["ground_cpu_s"] = time.process_time() - c1
        ap1 = sum(_cpu(a.instance.process.pid) for a in fleet.aircraft if a.instance)
        case["arduplane_cpu_s"] = ap1 - ap0
    r = result.report
    return {**case, "arrival_spread_s": r["arrival_spread_s"],
            "formation_error_max_m": r["formation_error_m"]["max"],
            "min_separation_m": r["min_separation_m"]["value"], "pass": r["pass"],
            "arrival_delay_s": {u: v["arrival_delay_s"] for u, v in r["uavs"].items()},
            "wall_time_s": r["wall_time_s"],
            "replans": [{"t_s": p["t_s"], "status": p.get("status"), "cpu_time_s": p.get("cpu_time_s"),
                         "vehicles_updated": p["vehicles_updated"]} for p in r.get("replans", [])]}


def run(scenario_path: Path | None, binary: Path | None, uavs: int | None,
        winds: list[list[float]] | None, speed: float, lead: float, out: Path, replan: bool = False) -> int:
    from rendezvous.planner.scenario import load_scenario
    from rendezvous.sim.arduplane import find_arduplane, why_no_arduplane

    found = find_arduplane(binary)
    if found is None:
        raise InputError(None, "--arduplane", f"no ArduPlane SITL binary: {why_no_arduplane()}")
    scenario = load_scenario(scenario_path or DEFAULT_SCENARIO)
    if uavs is not None and uavs < scenario.n:
        scenario = scenario.first(uavs)
    rows = []
    for wind in winds or [[0.0, 0.0], [5.0, 0.0]]:
        for sup, rep in ((False, False), (True, False), *(((True, True),) if replan else ())):
            mode = "on+replan" if rep else ("on" if sup else "off")
            name = f"n{scenario.n}-wind{wind[0]:g}_{wind[1]:g}-{mode}"
            row = run_case(scenario, found, (float(wind[0]), float(wind[1])), sup, speed, lead, out / name,
                           rep)
            rows.append(row)
            if "error" in row:
                print(f"{name}: {row['error']}")
            else:
                used = sum(bool(p["vehicles_updated"]) for p in row["replans"])
                print(f"{name}: spread {row['arrival_spread_s']:.2f} s, formation "
                      f"{row['formation_error_max_m']:.1f} m, separation "
                      f"{row['min_separation_m']:.1f} m; live run {row['live_wall_s']:.0f} s wall, "
                      f"{row['ground_cpu_s']:.0f} s CPU ground station, {row['arduplane_cpu_s']:.0f} s CPU "
                      "ArduPlanes" + (f"; replans used {used} of {len(row['replans'])}" if rep else ""),
                      flush=True)
    write_json(out / "bench_arduplane.json",
               {"scenario": scenario.name, "speedup": speed, "lead_s": lead, "cases": rows})
    print(f"wrote {out / 'bench_arduplane.json'}")
    return 0
