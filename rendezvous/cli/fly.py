"""The `rendezvous fly` and `rendezvous demo` verbs, and `rendezvous bench fly`.

    rendezvous fly SCENARIO.toml --out DIR --live --vehicles vehicles.toml [--lead S]
                   [--supervisor on|off] [--replan] [--backend ...] [--force] [--quiet]
                   [planner options]
    rendezvous fly SCENARIO.toml --out DIR [--plan plan.json] [--wind N E] [--turbulence S]
                   [--autopilot ardupilot|px4|generic] [--backend pymavlink|mavsdk] [--force]
                   [--quiet] [the planner's options: --objective, --solver, ...]
    rendezvous demo [--out DIR]            (fly on configs/paper-v-j3cub.toml, DIR out/demo)
    rendezvous bench fly [--out DIR] [--wind N E] [--configs ...] [--no-demo]

`fly` plans (or takes --plan, checked against the scenario), exports the missions, starts the
SITL fleet, uploads over MAVLink (verified by download), starts all missions together, flies
until every UAV has passed its rendezvous point and [verify] margin_after seconds more, and
writes DIR/plan.json, plan.png, missions/, flight.csv, report.json and flight.png
(`rendezvous.workflows.fly`).
It prints every check with its figure and exits 0 only when all of them pass (1 otherwise, or
when the loop could not run; 2 on bad input).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from rendezvous.cli.args import number
from rendezvous.infra.resources import config_path
from rendezvous.mav.missions.items import AUTOPILOTS

DEMO_SCENARIO = config_path("paper-v-j3cub.toml")
DEMO_OUT = Path("out/demo")
SEVERITY = number(0.0, 7.0, what="a MIL-spec severity 0..7")


def _flight_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--wind", type=float, nargs=2, default=None, metavar=("N", "E"),
                   help="wind north/east (m/s) for the flight only (default: the scenario's [sim] wind)")
    p.add_argument("--turbulence", type=SEVERITY, default=None, metavar="S",
                   help="MIL-spec turbulence severity 0..7 for the flight (default: [sim] turbulence)")
    p.add_argument("--autopilot", choices=AUTOPILOTS, default="ardupilot",
                   help="what the SITL vehicles announce and the missions are built for")
    p.add_argument("--backend", choices=("pymavlink", "mavsdk"), default="pymavlink",
                   help="upload client (default pymavlink)")
    p.add_argument("--force", action="store_true", help="fly a plan that is not converged")
    p.add_argument("--quiet", action="store_true", help="no iteration table and progress on stderr")


def register(sub: Any, bench: Any) -> None:
    from rendezvous.cli.plan import add_plan_options

    p = sub.add_parser("fly", help="plan, export, upload over MAVLink, fly in SITL and report")
    p.add_argument("scenario", type=Path, metavar="SCENARIO.toml")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    p.add_argument("--plan", type=Path, default=None, metavar="plan.json",
                   help="fly this plan (made for SCENARIO) instead of planning")
    _flight_args(p)
    p.add_argument("--live", action="store_true",
                   help="fly the fleet of --vehicles as it is flying: plan from its live states, upload, "
                        "start together, record from telemetry (rendezvous.workflows.live)")
    p.add_argument("--vehicles", type=Path, default=None, metavar="vehicles.toml",
                   help="with --live: the vehicles (e.g. written by rendezvous sitl --backend arduplane)")
    p.add_argument("--lead", type=number(5.0, 600.0, what="seconds in 5..600"), default=30.0, metavar="S",
                   help="with --live: seconds (vehicle clock) from reading the states to the common start")
    p.add_argument("--supervisor", choices=("on", "off"), default="on",
                   help="with --live: the ground station's time-on-target airspeed commands (default on)")
    p.add_argument("--replan", action="store_true",
                   help="with --live: estimate the wind from telemetry, replan the rest of the flight and "
                        "hand the changed missions over in flight (rendezvous.workflows.live_replan)")
    add_plan_options(p)
    p.set_defaults(func=cmd_fly)

    d = sub.add_parser("demo", help="fly the paper's V formation of 7 J3Cubs (configs/paper-v-j3cub.toml)")
    d.add_argument("--out", type=Path, default=DEMO_OUT, metavar="DIR", help="default out/demo")
    d.add_argument("--quiet", action="store_true", help="no iteration table and progress on stderr")
    d.set_defaults(func=cmd_demo)

    b = bench.add_parser("fly", help="the J3Cub paper configs flown calm and in unknown wind; demo time")
    b.add_argument("--configs", type=Path, nargs="+", default=None, metavar="SCENARIO.toml",
                   help="default: configs/paper-{v,line,column}-j3cub.toml")
    b.add_argument("--wind", type=float, nargs=2, action="append", default=None, metavar=("N", "E"),
                   help="unknown wind cases (repeatable; default 5 0 and 0 5)")
    b.add_argument("--no-demo", action="store_true", help="skip timing the demo")
    b.add_argument("--out", type=Path, default=Path("out/bench-fly"), metavar="DIR")
    b.set_defaults(func=cmd_bench_fly)
    from rendezvous.bench.airframe import register_bench

    register_bench(bench)


def _print_result(result: Any) -> None:
    from rendezvous.sim.report import check_lines, failure_lines, uav_table

    r = result.report
    w = r["wall_time_s"]
    print(f"{r['scenario']}: closed-loop flight " + ("PASSED" if r["pass"] else "FAILED"))
    print("\n".join(check_lines(r)))
    print(uav_table(r))
    print(f"wall time {w.get('total_s', 0.0):.1f} s: plan {w.get('plan_s', 0.0):.1f}, export "
          f"{w.get('export_s', 0.0):.1f}, fleet start {w.get('fleet_start_s', 0.0):.1f}, upload "
          f"{w.get('upload_s', 0.0):.1f}, flight {w.get('flight_s', 0.0):.1f}, report "
          f"{w.get('report_s', 0.0):.1f}")
    for line in failure_lines(r):
        print(f"FAILED: {line}")


def _fly(scenario_path: Path, out: Path, plan_path: Path | None, plan_options: Any, args: Any) -> Any:
    from rendezvous.planner.plan_io import load_plan
    from rendezvous.planner.scenario import load_scenario
    from rendezvous.workflows.fly import FlyOptions, fly

    scenario = load_scenario(scenario_path)
    plan = load_plan(plan_path) if plan_path is not None else None
    options = FlyOptions(wind=tuple(args.wind) if getattr(args, "wind", None) else None,
                         turbulence=getattr(args, "turbulence", None),
                         autopilot=getattr(args, "autopilot", "ardupilot"),
                         backend=getattr(args, "backend", "pymavlink"),
                         force=getattr(args, "force", False), quiet=args.quiet)
    return fly(scenario, out, plan, plan_options, options, plan_source=plan_path)


def _run(scenario_path: Path, out: Path, plan_path: Path | None, plan_options: Any, args: Any
         ) -> tuple[int, Any]:
    """(exit status, FlyResult or None when the loop could not run)."""
    import sys

    from rendezvous.workflows.fly import FlyError

    try:
        result = _fly(scenario_path, out, plan_path, plan_options, args)
    except FlyError as exc:
        print(f"rendezvous: fly failed: {exc}", file=sys.stderr)
        return 1, None
    _print_result(result)
    print(f"wrote {out / 'report.json'}, {out / 'flight.png'}, {out / 'flight.csv'}, "
          f"{out / 'plan.json'} and {len(result.missions)} missions in {out / 'missions'}")
    return (0 if result.passed else 1), result


def cmd_fly(args: argparse.Namespace) -> int:
    from rendezvous.cli.plan import plan_options_from_args

    if args.live or args.vehicles is not None:
        return _run_live(args, plan_options_from_args(args))
    if args.replan:
        from rendezvous.infra.errors import InputError

        raise InputError(None, "--replan", "with --live only (our SITL fleet replans with "
                                           "`rendezvous fly-replan`)")
    return _run(args.scenario, args.out, args.plan, plan_options_from_args(args), args)[0]


def _run_live(args: argparse.Namespace, plan_options: Any) -> int:
    import sys

    from rendezvous.infra.errors import InputError
    from rendezvous.mav.gcs.vehicles import load_vehicles
    from rendezvous.planner.scenario import load_scenario
    from rendezvous.workflows.fly import FlyError
    from rendezvous.workflows.live import LiveOptions, fly_live

    if not args.live:
        raise InputError(None, "--vehicles", "a vehicles file is for --live (a flying fleet); without "
                                             "--live `fly` starts its own SITL fleet")
    if args.vehicles is None:
        raise InputError(None, "--live", "needs --vehicles FILE (the flying fleet)")
    if args.replan and args.supervisor != "on":
        raise InputError(None, "--replan", "needs --supervisor on (it holds the schedule until each "
                                           "hand-over and follows the replanned flight)")
    if args.replan and args.backend != "pymavlink":
        raise InputError(None, "--replan", "hands missions over with the pymavlink client only "
                                           "(--backend pymavlink)")
    for flag, given in (("--plan", args.plan is not None), ("--wind", args.wind is not None),
                        ("--turbulence", args.turbulence is not None)):
        if given:
            raise InputError(None, flag, "not with --live (it plans from the live states; the air is "
                                         "what the vehicles fly in)")
    scenario = load_scenario(args.scenario)
    vehicles = load_vehicles(args.vehicles)
    options = LiveOptions(lead=args.lead, supervisor=args.supervisor == "on", backend=args.backend,
                          force=args.force, quiet=args.quiet, replan=args.replan)
    try:
        result = fly_live(scenario, vehicles, args.out, plan_options, options)
    except FlyError as exc:
        print(f"rendezvous: fly --live failed: {exc}", file=sys.stderr)
        return 1
    _print_result(result)
    print(f"wrote {args.out / 'report.json'}, {args.out / 'flight.png'}, {args.out / 'flight.csv'}, "
          f"{args.out / 'plan.json'} and {len(result.missions)} missions in {args.out / 'missions'}")
    return 0 if result.passed else 1


def cmd_demo(args: argparse.Namespace) -> int:
    from rendezvous.infra.errors import InputError

    if not DEMO_SCENARIO.is_file():
        raise InputError(DEMO_SCENARIO, None, "the demo scenario is missing (run the demo from a "
                                              "clone of the repository, installed with pip install -e .)")
    print(f"demo: the paper's V formation of 7 J3Cubs (configs/{DEMO_SCENARIO.name}): plan, "
          "export, upload over MAVLink, fly in SITL, report")
    code, result = _run(DEMO_SCENARIO, args.out, None, None, args)
    if result is not None:
        print(f"report:   {args.out / 'report.json'}")
        print(f"pictures: {args.out / 'flight.png'} (flight against plan), {args.out / 'plan.png'} (plan)")
        print(f"flight log: {args.out / 'flight.csv'}; missions: {args.out / 'missions'}/uav*.plan "
              "(QGroundControl)")
    return code


def cmd_bench_fly(args: argparse.Namespace) -> int:
    from rendezvous.bench.fly import run

    return run(args.configs, args.wind, not args.no_demo, args.out)
