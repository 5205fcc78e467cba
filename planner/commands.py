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

    p = sub.add_parser("plan", help="assignment + SCP trajectories -> DIR/plan.json and plan.png")
    p.add_argument("scenario", type=Path, metavar="SCENARIO.toml")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    add_plan_options(p)
    p.add_argument("--export", nargs="+", choices=("qgc", "wpl", "json"), default=None,
                   metavar="FORMAT", help="also write each UAV's mission (qgc, wpl, json) into DIR")
    p.add_argument("--autopilot", choices=("ardupilot", "px4", "generic"), default="ardupilot",
                   help="mission flavour for --export")
    p.add_argument("--quiet", action="store_true", help="no per-iteration table on stderr")
    p.set_defaults(func=cmd_plan)

    b = bench.add_parser("plan", help="the paper's Figures 10-12: objective and time for N = 1..7")
    b.add_argument("--shapes", nargs="+", default=["v", "line", "column"])
    b.add_argument("--sizes", type=int, nargs="+", default=list(range(1, 8)))
    b.add_argument("--nlp", action="store_true", help="also solve P5 with CasADi + IPOPT")
    b.add_argument("--large", type=int, default=20, help="UAVs of the generated large case (0: skip)")
    b.add_argument("--repeats", type=int, default=1)
    b.add_argument("--out", type=Path, default=Path("out/bench-plan"), metavar="DIR")
    add_plan_options(b)
    b.set_defaults(func=cmd_bench_plan)


def add_plan_options(p: argparse.ArgumentParser) -> None:
    """The planner's options, shared by `plan`, `bench plan` and `fly`."""
    p.add_argument("--objective", choices=("l2", "energy"), default="l2",
                   help="l2: sum ||u|| h (the paper's, SOCP); energy: sum ||u||^2 h (QP)")
    p.add_argument("--solver", choices=("clarabel", "osqp", "cvxpy"), default="clarabel")
    p.add_argument("--discretization", choices=("foh", "trapezoid"), default="foh",
                   help="foh: exact with linear controls (default); trapezoid: the paper's Eq. 17")
    p.add_argument("--trust-rule", choices=("paper", "ratio"), default=None,
                   help="trust-region update (default: the planner's tuned setting)")
    p.add_argument("--guess", choices=("dubins", "straight"), default="dubins")
    p.add_argument("--assignment-solver", choices=("hungarian", "enumerate"), default="hungarian")
    p.add_argument("--max-assignments", type=int, default=3,
                   help="assignments tried, best first, before giving up")
    p.add_argument("--max-iterations", type=int, default=None)


def plan_options_from_args(args: argparse.Namespace) -> Any:
    from dataclasses import replace

    from planner.hierarchy import PlanOptions
    from planner.lowlevel import LowLevelOptions
    from planner.scp import ScpOptions
    from planner.transcription import TranscriptionOptions

    scp = ScpOptions(solver=args.solver)
    if args.trust_rule:
        scp = replace(scp, trust_rule=args.trust_rule)
    if args.max_iterations:
        scp = replace(scp, max_iterations=args.max_iterations)
    if args.solver == "osqp" and args.objective != "energy":
        from planner.errors import InputError

        raise InputError(None, "--solver", "osqp solves quadratic programs only: use it with "
                                           "--objective energy, or --solver clarabel")
    # OSQP has no cones: the zone becomes an inscribed 32-gon (about 0.5 % smaller)
    low = LowLevelOptions(transcription=TranscriptionOptions(
                              objective=args.objective, discretization=args.discretization,
                              zone_polygon=32 if args.solver == "osqp" else 0),
                          scp=scp, guess=args.guess)
    if args.max_assignments < 1:
        from planner.errors import InputError

        raise InputError(None, "--max-assignments", "expected at least 1")
    return PlanOptions(low=low, assignment_solver=args.assignment_solver,
                       max_assignments=args.max_assignments)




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


def plan_summary(plan: Any) -> str:
    s = plan.scenario
    fc = plan.extra.get("fine_check", {})
    lines = [f"{s.name}: {plan.status}",
             "assignment: " + ", ".join(f"UAV {a['uav']} -> P{a['point']}" for a in plan.assignment),
             f"objective ({plan.extra.get('objective_kind', 'l2')}): {plan.objective:.3f}",
             f"iterations: {len(plan.iterations)}  time: {plan.timing.get('total_s', 0.0):.3f} s "
             f"(assignment {plan.timing.get('assignment_s', 0.0) * 1e3:.1f} ms, "
             f"convex solver {plan.timing.get('solver_s', 0.0):.3f} s)"]
    if fc:
        clr = fc.get("min_clearance_m")
        clr_txt = "no obstacles" if clr is None else f"{clr:.2f} m"
        lines.append(f"on the fine grid ({fc.get('dt', 0):g} s): min separation "
                     f"{fc['min_separation_m']:.2f} m (R = {s.separation:g} m, planned with "
                     f"{s.planning_separation:g} m), min obstacle clearance {clr_txt}, formation "
                     f"error {fc['formation_error_m']:.3f} m")
    for d in plan.extra.get("diagnosis", []):
        lines.append(f"  {d}")
    return "\n".join(lines)


def run_plan(scenario: Any, options: Any, quiet: bool = False) -> Any:
    """Plan with the iteration table on stderr; the `plan` verb and `fly` use it."""
    import sys

    from planner.hierarchy import plan
    from planner.scp import TABLE_HEADER, format_row

    state = {"header": False}

    def log(row: dict[str, Any]) -> None:
        if quiet:
            return
        if not state["header"]:
            print(TABLE_HEADER, file=sys.stderr)
            state["header"] = True
        print(format_row(row), file=sys.stderr, flush=True)

    def say(text: str) -> None:
        if not quiet:
            print(text, file=sys.stderr, flush=True)

    return plan(scenario, options, log=log, say=say)


def write_plan_outputs(plan: Any, out: Path) -> None:
    import numpy as np

    from planner.fine_check import fine_check
    from planner.plan_io import save_plan
    from planner.plots import plot_plan

    out.mkdir(parents=True, exist_ok=True)
    save_plan(plan, out / "plan.json")
    check = plan.check
    if check is None:  # a plan read from a file: re-integrate it for the picture
        S = np.array([tr.states for tr in plan.trajectories])
        U = np.array([tr.controls for tr in plan.trajectories])
        check = fine_check(plan.scenario, tuple(tr.point - 1 for tr in plan.trajectories), S, U)
    plot_plan(plan, out / "plan.png", check)


def cmd_plan(args: argparse.Namespace) -> int:
    from planner.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    options = plan_options_from_args(args)
    plan = run_plan(scenario, options, args.quiet)
    write_plan_outputs(plan, args.out)
    print(plan_summary(plan))
    written = [args.out / "plan.json", args.out / "plan.png"]
    if args.export and not plan.converged:
        print(f"missions not exported: the plan is {plan.status} (export it anyway with "
              f"`rendezvous export {args.out / 'plan.json'} --force`)")
    elif args.export:
        from mav.export import export_plan

        for fmt in args.export:
            written += export_plan(plan, args.out, fmt, args.autopilot,
                                   source=str(args.out / "plan.json"))
    print("wrote " + ", ".join(str(p) for p in written[:4])
          + (f" and {len(written) - 4} more" if len(written) > 4 else ""))
    return 0 if plan.converged else 1


def cmd_bench_plan(args: argparse.Namespace) -> int:
    from planner.bench_plan import run

    return run(args)


def cmd_bench_assign(args: argparse.Namespace) -> int:
    from planner.bench_assign import run

    return run(args.sizes, args.repeats, args.out)
