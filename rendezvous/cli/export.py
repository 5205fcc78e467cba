"""The `rendezvous export` verb (plan.json -> one mission file per UAV) and `bench export`.

    rendezvous export DIR/plan.json --format qgc|wpl|json --autopilot ardupilot|px4|generic
                      --out DIR2 [--force] [--altitude relative|amsl] [--fence] [--fence-zone]
                      [--max-error M] [--max-time-error S] [--no-plot]

Bad input (another format or version, a plan not converged without --force, origin missing, a
trajectory breaking the limits) is one line on stderr, exit status 2, and nothing written. The
output folder is checked before any work (a file, a path under a file, no permission: one line,
exit 2); a full disk while writing is one line too and leaves the folder as it was. The folder
ends up holding exactly the plan's missions (see `rendezvous.workflows.export.write_missions`).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from rendezvous.cli.args import positive
from rendezvous.mav.dialect import AUTOPILOTS
from rendezvous.mav.missions.formats import FORMAT_REGISTRY


def register(sub: Any, bench: Any) -> None:
    p = sub.add_parser("export", help="write each UAV's timed mission (QGC .plan, QGC WPL 110, JSON)")
    p.add_argument("plan", type=Path, metavar="DIR/plan.json", help="a plan.json (or its folder)")
    p.add_argument("--format", choices=tuple(FORMAT_REGISTRY), default="qgc")
    p.add_argument("--autopilot", choices=AUTOPILOTS, default="ardupilot")
    p.add_argument("--out", type=Path, required=True, metavar="DIR2")
    p.add_argument("--force", action="store_true", help="export a plan that is not converged")
    p.add_argument("--altitude", choices=("relative", "amsl"), default="relative",
                   help="waypoint altitudes above home (frame 6, default) or AMSL (frame 5)")
    p.add_argument("--fence", action="store_true", help="obstacles as exclusion circles (.plan, .json)")
    p.add_argument("--fence-zone", action="store_true",
                   help="also the rendezvous zone as an inclusion circle")
    p.add_argument("--max-error", type=positive, default=None, metavar="M",
                   help="drop nodes while the cross-track error stays within M metres")
    p.add_argument("--max-time-error", type=positive, default=0.5, metavar="S",
                   help="timing bound (s) used with --max-error (default 0.5)")
    p.add_argument("--no-plot", action="store_true", help="do not write missions.png")
    p.set_defaults(func=cmd_export)

    b = bench.add_parser("export", help="mission build time per plan (every node / --max-error)")
    b.add_argument("scenario", type=Path, nargs="?", default=Path("configs/paper-v-j3cub.toml"),
                   metavar="SCENARIO.toml")
    b.add_argument("--repeats", type=int, default=5)
    b.add_argument("--intervals", type=int, nargs="+", default=[40, 400])
    b.set_defaults(func=cmd_bench_export)


def summary_table(plan: Any, missions: dict[int, Any], names: dict[int, str]) -> str:
    lines = [f"{'UAV':>4} {'point':>5} {'waypoints':>9} {'items':>6} {'cross-track (m)':>15} "
             f"{'timing (s)':>10}  file"]
    for tr in plan.trajectories:
        tm = missions[tr.id]
        lines.append(f"{tr.id:>4} {tr.point:>5} {len(tm.nodes):>9} {len(tm.items):>6} "
                     f"{tm.cross_track_error:>15.2f} {tm.timing_error:>10.3f}  {names.get(tr.id, '')}")
    return "\n".join(lines)


def cmd_export(args: argparse.Namespace) -> int:
    from rendezvous.infra.errors import PlanError
    from rendezvous.infra.output import check_output_dir
    from rendezvous.mav.missions.build import MissionOptions, build_missions
    from rendezvous.mav.missions.formats import FORMATS, mission_format
    from rendezvous.workflows.export import load_exportable_plan, write_missions

    check_output_dir(args.out, "export folder")  # before any work
    path = args.plan / "plan.json" if args.plan.is_dir() else args.plan
    plan = load_exportable_plan(path, args.force)
    options = MissionOptions(autopilot=args.autopilot, altitude=args.altitude,
                             max_error=args.max_error, max_time_error=args.max_time_error)
    try:
        missions = build_missions(plan, options)
    except ValueError as exc:
        raise PlanError(path, "uavs", str(exc)) from None
    notes: list[str] = []
    files = write_missions(plan, missions, args.out, args.format, fence=args.fence,
                           fence_zone=args.fence_zone, plot=not args.no_plot, notes=notes)
    for line in notes:
        print(line)
    for uav, m in missions.items():
        if m.unsimplified:
            print(f"note: UAV {uav}: --max-error not applied (a waypoint at every node): {m.unsimplified}")
    if not plan.converged:
        print(f"note: exported a plan that is not converged (status {plan.status!r}, --force)")
    if (args.fence or args.fence_zone) and not mission_format(args.format).has_fence:
        print("note: QGC WPL 110 has no geofence; --fence applies to .plan and .mission.json only")
    names = {tr.id: f"uav{tr.id}{FORMATS[args.format]}" for tr in plan.trajectories}
    print(summary_table(plan, missions, names))
    print(f"wrote {len(files)} files to {args.out}")
    return 0


def cmd_bench_export(args: argparse.Namespace) -> int:
    import time

    from rendezvous.mav.missions.build import MissionOptions, build_missions
    from rendezvous.planner.assignment import assign
    from rendezvous.planner.guess import guess_plan
    from rendezvous.planner.scenario import load_scenario

    base = load_scenario(args.scenario)
    print(f"{'intervals':>9} {'max_error':>9} {'build all UAVs (ms)':>20} {'items':>7}")
    for k in args.intervals:
        scenario = base.with_changes(intervals=k)
        plan = guess_plan(scenario, assign(scenario))
        for max_error in (None, 5.0):
            best = float("inf")
            for _ in range(max(1, args.repeats)):
                t0 = time.perf_counter()
                missions = build_missions(plan, MissionOptions(max_error=max_error))
                best = min(best, time.perf_counter() - t0)
            items = sum(len(m.items) for m in missions.values())
            label = "-" if max_error is None else f"{max_error:g}"
            print(f"{k:>9} {label:>9} {best * 1e3:>20.1f} {items:>7}")
    print("target: < 100 ms for the paper case (K = 40, 7 UAVs), every node")
    return 0
