"""`rendezvous bench replan`: the J3Cub V / line / column configs in wind the planner does not
know, flown without and with in-flight replanning, side by side.

Every config is planned once in calm air (its plan is shared by all cases). Cases: 5 m/s from
the north, east, south and west, 8 m/s from the south, and calm air stepping to 5 m/s from the
south at t = 30 s. Each case is flown twice through `rendezvous.workflows.replan.fly_replanning`
on the in-process SITL fleet (the same loop, telemetry and report; replanning off, then on).
Targets with replanning: arrival spread <= 0.3 s, formation error <= 5 m, separation >= R, no
obstacle entered, every replan <= 0.3 s. Writes DIR/bench_replan.json and a table; each flight's
outputs (report.json, flight.png, replans.png) stay under DIR/CONFIG/CASE/{baseline,replan}.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from pathlib import Path
from typing import Any

from rendezvous.infra.output import write_json
from rendezvous.infra.progress import Progress
from rendezvous.infra.resources import config_path

CONFIGS = tuple(config_path(f"paper-{s}-j3cub.toml") for s in ("v", "line", "column"))
# name -> (constant wind, or (t, wind) step from calm); north, east m/s where the air goes
CASES: dict[str, tuple[tuple[float, float], tuple[float, tuple[float, float]] | None]] = {
    "5 from N": ((-5.0, 0.0), None), "5 from E": ((0.0, -5.0), None),
    "5 from S": ((5.0, 0.0), None), "5 from W": ((0.0, 5.0), None),
    "8 from S": ((8.0, 0.0), None), "calm->5 S at 30 s": ((0.0, 0.0), (30.0, (5.0, 0.0))),
}
TARGETS = {"arrival_spread_s": 0.3, "formation_error_m": 5.0, "replan_s": 0.3}


def _figures(report: dict[str, Any], separation: float) -> dict[str, Any]:
    from rendezvous.sim.report import summary_figures

    f = summary_figures(report)
    reps = report.get("replans", [])
    f["separation_ok"] = f["min_separation_m"] is not None and f["min_separation_m"] >= separation
    f["replans"] = len(reps)
    f["replans_used"] = sum(1 for r in reps if r.get("vehicles_updated"))
    f["replan_wall_max_s"] = max((r["solve_time_s"] for r in reps), default=0.0)
    f["replan_cpu_max_s"] = max((r.get("cpu_time_s", 0.0) for r in reps), default=0.0)
    f["replan_cpu_s"] = [r.get("cpu_time_s", 0.0) for r in reps]
    f["replan_status"] = [r.get("status") for r in reps]
    f["replan_flown"] = [bool(r.get("vehicles_updated")) for r in reps]
    return f


def met(f: dict[str, Any]) -> bool:
    clr = f["min_obstacle_clearance_m"]
    return (f["arrival_spread_s"] <= TARGETS["arrival_spread_s"]
            and f["formation_error_max_m"] <= TARGETS["formation_error_m"] and f["separation_ok"]
            and (clr is None or clr >= 0.0))


def run(configs: list[Path], cases: list[str], out: Path) -> int:
    from rendezvous.planner.hierarchy import plan as make_plan
    from rendezvous.planner.scenario import load_scenario
    from rendezvous.workflows.replan import ReplanLoopOptions, fly_replanning

    rows: list[dict[str, Any]] = []
    plan_times: dict[str, dict[str, float]] = {}
    total = len(configs) * len(cases) * 2
    k = 0
    with Progress("bench replan") as progress:
        for path in configs:
            s = load_scenario(path)
            t0, c0 = time.perf_counter(), time.process_time()
            plan = make_plan(s)
            plan_times[s.name] = {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}
            for case in cases:
                wind, step = CASES[case]
                row: dict[str, Any] = {"config": s.name, "case": case, "wind_mps": list(wind),
                                       "wind_step": [step[0], list(step[1])] if step else None}
                for enabled in (False, True):
                    k += 1
                    label = "replan" if enabled else "baseline"
                    progress.update(f"{s.name} {case} {label} ({k}/{total})", force=True)
                    where = out / s.name / case.replace(" ", "_").replace(">", "") / label
                    res = fly_replanning(s, where, ReplanLoopOptions(enabled=enabled, wind=wind,
                                                                     wind_step=step), plan=plan)
                    row[label] = _figures(res.report, s.separation)
                rows.append(row)
    _print(rows, plan_times)
    write_json(out / "bench_replan.json", {"rows": rows, "targets": TARGETS,
                                           "full_plan_time_s": plan_times})
    print(f"wrote {out / 'bench_replan.json'}")
    return 0


def _print(rows: list[dict[str, Any]], plan_times: dict[str, dict[str, float]]) -> None:
    print(f"{'config':<19} {'case':<18} | {'without replanning':^27} | {'with replanning':^27} | "
          f"{'replans':>7} {'max s wall/CPU':>14}  target")
    print(f"{'':<19} {'':<18} | {'spread s':>8} {'form m':>8} {'sep m':>8} | {'spread s':>8} "
          f"{'form m':>8} {'sep m':>8} |")
    for r in rows:
        b, p = r["baseline"], r["replan"]
        print(f"{r['config']:<19} {r['case']:<18} | {b['arrival_spread_s']:>8.2f} "
              f"{b['formation_error_max_m']:>8.1f} {b['min_separation_m']:>8.1f} | "
              f"{p['arrival_spread_s']:>8.2f} {p['formation_error_max_m']:>8.1f} "
              f"{p['min_separation_m']:>8.1f} | {p['replans_used']:>3}/{p['replans']:<3} "
              f"{p['replan_wall_max_s']:>6.2f}/{p['replan_cpu_max_s']:<6.2f}  "
              f"{'met' if met(p) else 'missed'}"
              + ("" if p["replan_cpu_max_s"] <= TARGETS["replan_s"] else " (replan time missed)"))
    cpu = [c for r in rows for c in r["replan"]["replan_cpu_s"]]
    used = [c for r in rows for c, flown in zip(r["replan"]["replan_cpu_s"],
                                                r["replan"]["replan_flown"], strict=True) if flown]
    if cpu:
        print(f"replan CPU over {len(cpu)} replans: median {statistics.median(cpu):.2f} s, max "
              f"{max(cpu):.2f} s; the {len(used)} flown: median "
              f"{statistics.median(used) if used else math.nan:.2f} s, max "
              f"{max(used, default=math.nan):.2f} s (target {TARGETS['replan_s']} s)")
    for name, t in plan_times.items():
        print(f"full plan of {name} (same run, for scale): {t['wall_s']:.2f} s wall, {t['cpu_s']:.2f} s CPU")


def cmd_bench_replan(args: argparse.Namespace) -> int:
    return run(list(args.configs or CONFIGS), list(args.cases or CASES), Path(args.out))


def register_bench(bench: Any) -> None:
    b = bench.add_parser("replan", help="J3Cub configs in unknown wind, without and with in-flight "
                                        "replanning, side by side")
    b.add_argument("--configs", type=Path, nargs="+", default=None, metavar="SCENARIO.toml")
    b.add_argument("--cases", nargs="+", default=None, choices=tuple(CASES), metavar="CASE",
                   help=f"default all: {', '.join(CASES)}")
    b.add_argument("--out", type=Path, default=Path("out/bench-replan"), metavar="DIR")
    b.set_defaults(func=cmd_bench_replan)
