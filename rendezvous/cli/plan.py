"""Planner verbs of the CLI: `assign`, `plan`, and the `bench assign` / `bench plan` / `bench suite`
targets.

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

    b = bench.add_parser("suite", help="generated scenario families: our planner beside the NLP")
    b.add_argument("--cases", type=int, default=20, help="number of generated cases")
    b.add_argument("--seed", type=int, default=0, help="suite seed (same seed, same cases)")
    b.add_argument("--start", type=int, default=0, help="index of the first case")
    b.add_argument("--nlp", action="store_true", help="also solve each case with CasADi + IPOPT")
    b.add_argument("--nlp-time-cap", type=float, default=60.0, metavar="S",
                   help="IPOPT CPU-time cap per case (s)")
    b.add_argument("--nlp-max-n", type=int, default=1000, metavar="N",
                   help="solve the NLP only for cases of at most N UAVs")
    b.add_argument("--out", type=Path, default=Path("out/bench-suite"), metavar="DIR")
    add_plan_options(b)
    b.set_defaults(func=cmd_bench_suite)


def add_plan_options(p: argparse.ArgumentParser) -> None:
    """The planner's options, shared by `plan`, `bench plan` and `fly`."""
    p.add_argument("--objective", choices=("l2", "energy"), default="l2",
                   help="l2: sum ||u|| h (the paper's, SOCP); energy: sum ||u||^2 h (QP)")
    p.add_argument("--solver", choices=("clarabel", "osqp", "cvxpy"), default="clarabel")
    p.add_argument("--discretization", choices=("foh", "trapezoid"), default="foh",
                   help="foh: exact with linear controls (default); trapezoid: the paper's Eq. 17")
    p.add_argument("--trust-rule", choices=("paper", "ratio"), default=None,
                   help="trust-region update (default: the planner's tuned setting)")
    p.add_argument("--guess", choices=("dubins", "straight", "timed"), default=None,
                   help="initial guess (default: the planner's setting)")
    p.add_argument("--assignment-solver", choices=("hungarian", "enumerate"), default="hungarian")
    p.add_argument("--max-assignments", type=int, default=3,
                   help="assignments tried, best first, before giving up")
    p.add_argument("--max-iterations", type=int, default=None)


def plan_options_from_args(args: argparse.Namespace) -> Any:
    from dataclasses import replace

    from rendezvous.planner.hierarchy import PlanOptions
    from rendezvous.planner.lowlevel import LowLevelOptions
    from rendezvous.planner.scp import ScpOptions
    from rendezvous.planner.transcription import TranscriptionOptions

    scp = ScpOptions(solver=args.solver)
    if args.trust_rule:
        scp = replace(scp, trust_rule=args.trust_rule)
    if args.max_iterations:
        scp = replace(scp, max_iterations=args.max_iterations)
    if args.solver == "osqp" and args.objective != "energy":
        from rendezvous.infra.errors import InputError

        raise InputError(None, "--solver", "osqp solves quadratic programs only: use it with "
                                           "--objective energy, or --solver clarabel")
    # OSQP has no cones: the zone becomes an inscribed 32-gon (about 0.5 % smaller)
    low = LowLevelOptions(transcription=TranscriptionOptions(
                              objective=args.objective, discretization=args.discretization,
                              zone_polygon=32 if args.solver == "osqp" else 0),
                          scp=scp, **({"guess": args.guess} if args.guess else {}))
    if args.max_assignments < 1:
        from rendezvous.infra.errors import InputError

        raise InputError(None, "--max-assignments", "expected at least 1")
    return PlanOptions(low=low, assignment_solver=args.assignment_solver,
                       max_assignments=args.max_assignments)


def check_out(out: Path, names: tuple[str, ...]) -> None:
    """`out` can take the verb's files (a folder, none of `names` a folder in it): before any work."""
    from rendezvous.infra.output import check_output_dir, check_output_file

    check_output_dir(out, "output folder")
    for name in names:
        check_output_file(out / name)


def cmd_assign(args: argparse.Namespace) -> int:
    import time

    from rendezvous.infra.output import write_json
    from rendezvous.planner.assignment import assign
    from rendezvous.planner.scenario import load_scenario
    from rendezvous.plots.plan import plot_assignment
    from rendezvous.workflows.plan import assignment_json, assignment_table

    check_out(args.out, ("assignment.json", "assignment.png"))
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


def cmd_plan(args: argparse.Namespace) -> int:
    from rendezvous.planner.scenario import load_scenario
    from rendezvous.workflows.plan import plan_summary, run_plan, write_plan_outputs

    check_out(args.out, ("plan.json", "plan.png"))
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
        from rendezvous.workflows.export import export_plan

        for fmt in args.export:
            written += export_plan(plan, args.out, fmt, args.autopilot,
                                   source=str(args.out / "plan.json"))
    print("wrote " + ", ".join(str(p) for p in written[:4])
          + (f" and {len(written) - 4} more" if len(written) > 4 else ""))
    return 0 if plan.converged else 1


def cmd_bench_plan(args: argparse.Namespace) -> int:
    from rendezvous.bench.plan import run

    return run(args)


def cmd_bench_suite(args: argparse.Namespace) -> int:
    from rendezvous.bench.suite import run

    return run(args)


def cmd_bench_assign(args: argparse.Namespace) -> int:
    from rendezvous.bench.assign import run

    return run(args.sizes, args.repeats, args.out)
