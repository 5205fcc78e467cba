"""Planner verbs of the CLI: `assign`, `plan`, and the `bench assign` / `bench plan` targets.

Only argparse at import time; the work is imported inside each verb.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def register(sub: Any, bench: Any) -> None:
    p = sub.add_parser("assign", help="assign rendezvous points to UAVs by Dubins length")
    p.add_argument("scenario", type=Path, metavar="SCENARIO.toml")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    p.add_argument("--solver", choices=("hungarian", "enumerate"), default="hungarian")
    p.set_defaults(func=cmd_assign)

    b = bench.add_parser("assign", help="cost matrix + assignment time for N = 7, 10, 50, 200")
    b.add_argument("--sizes", type=int, nargs="+", default=[7, 10, 50, 200])
    b.add_argument("--repeats", type=int, default=20)
    b.add_argument("--out", type=Path, default=None, metavar="DIR")
    b.set_defaults(func=cmd_bench_assign)



def assignment_table(scenario: Any, assignment: Any) -> str:
    lines = [f"{'UAV':>4} {'point':>5} {'Dubins length (m)':>18} {'word':>5} {'radius (m)':>10}"]
    for i, (u, j) in enumerate(zip(scenario.uavs, assignment.points, strict=True)):
        p = assignment.costs.path(i, j)
        lines.append(f"{u.id:>4} {j + 1:>5} {p.length:>18.1f} {p.word:>5} {p.radius:>10.1f}")
    lines.append(f"total Dubins length {assignment.total_length:.1f} m ({assignment.solver})")
    return "\n".join(lines)


def assignment_json(scenario: Any, assignment: Any, seconds: float) -> dict[str, Any]:
    paths = []
    for i, (u, j) in enumerate(zip(scenario.uavs, assignment.points, strict=True)):
        p = assignment.costs.path(i, j)
        paths.append({"uav": u.id, "point": j + 1, "length": p.length, "word": p.word,
                      "segments": list(p.segments), "radius": p.radius,
                      "start": list(p.start), "goal": list(p.goal)})
    return {
        "format": "rendezvous.assignment/1",
        "scenario": scenario.name,
        "solver": assignment.solver,
        "assignment": assignment.pairs(scenario),
        "total_length": assignment.total_length,
        "cost_matrix": assignment.costs.lengths,
        "uav_ids": [u.id for u in scenario.uavs],
        "paths": paths,
        "time_s": seconds,
    }


def cmd_assign(args: argparse.Namespace) -> int:
    import time

    from planner.assignment import assign
    from planner.output import write_json
    from planner.plots import plot_assignment
    from planner.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    t0 = time.perf_counter()
    result = assign(scenario, args.solver)
    seconds = time.perf_counter() - t0
    print(assignment_table(scenario, result))
    print(f"assignment time {seconds * 1e3:.2f} ms")
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(args.out / "assignment.json", assignment_json(scenario, result, seconds))
    plot_assignment(scenario, result, args.out / "assignment.png")
    print(f"wrote {args.out / 'assignment.json'} and {args.out / 'assignment.png'}")
    return 0


def cmd_bench_assign(args: argparse.Namespace) -> int:
    from planner.bench_assign import run

    return run(args.sizes, args.repeats, args.out)
