"""The `rendezvous fly-replan` verb and `rendezvous bench replan`.

    rendezvous fly-replan SCENARIO.toml --out DIR [--wind N E] [--wind-step T N E] [--no-replan]
                          [--latency S] [--handover mavlink|in-process] [--quiet]

Plans the scenario, flies it on the in-process SITL fleet in the air given (unknown to the
planner), estimates the wind from the vehicles' telemetry and replans the rest of the flight in
flight (`rendezvous.workflows.replan`); writes report.json (with `replans`), flight.csv,
flight.png and replans.png into DIR. Exit status 0 when every check passes, 1 otherwise.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from rendezvous.cli.args import nonnegative

HANDOVERS = ("mavlink", "in-process")  # rendezvous.workflows.replan.HANDOVERS


def cmd_fly_replan(args: argparse.Namespace) -> int:
    from rendezvous.infra.output import check_output_dir
    from rendezvous.planner.scenario import load_scenario
    from rendezvous.sim.report import check_lines, failure_lines
    from rendezvous.workflows.replan import ReplanLoopOptions, fly_replanning

    check_output_dir(args.out, "output folder")  # before any work
    s = load_scenario(args.scenario)
    step = (args.wind_step[0], (args.wind_step[1], args.wind_step[2])) if args.wind_step else None
    o = ReplanLoopOptions(enabled=not args.no_replan, wind=tuple(args.wind) if args.wind else None,
                          wind_step=step, latency=args.latency, handover=args.handover,
                          quiet=args.quiet)
    res = fly_replanning(s, args.out, o)
    for line in check_lines(res.report):
        print(line)
    for r in res.replans:
        print(f"  replan at {r['t_s']:.1f} s ({r['trigger']}): {r['status']}, {r['solve_time_s']:.2f} s "
              f"wall / {r['cpu_time_s']:.2f} s CPU, UAVs updated {r['vehicles_updated']}")
    for line in failure_lines(res.report):
        print(line)
    print(f"wrote {Path(args.out) / 'report.json'}")
    return 0 if res.passed else 1


def register(sub: Any, bench: Any) -> None:
    p = sub.add_parser("fly-replan", help="fly in SITL with the wind estimated and the rest replanned "
                                          "in flight")
    p.add_argument("scenario", type=Path, metavar="SCENARIO.toml")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    p.add_argument("--wind", type=float, nargs=2, default=None, metavar=("N", "E"),
                   help="the flight's wind (m/s, where the air goes); default the scenario's [sim]")
    p.add_argument("--wind-step", type=float, nargs=3, default=None, metavar=("T", "N", "E"),
                   help="the wind becomes N E at time T")
    p.add_argument("--no-replan", action="store_true", help="the same loop without replanning")
    p.add_argument("--latency", type=nonnegative, default=1.0, metavar="S",
                   help="s from a measurement to the mission hand-over (default 1)")
    p.add_argument("--handover", choices=HANDOVERS, default="mavlink",
                   help="how new missions reach the vehicles: uploaded and started over MAVLink "
                        "(default) or through the vehicles' Python API")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_fly_replan)
    from rendezvous.bench.replan import register_bench

    register_bench(bench)
