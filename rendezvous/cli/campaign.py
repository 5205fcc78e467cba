"""The `rendezvous campaign` verb: Monte Carlo verification of a scenario under dispersions.

    rendezvous campaign SCENARIO.toml --runs N --out DIR [--dispersions FILE] [--engine local|ray]
                        [--address ADDR] [--workers W] [--seed S] [--resume] [--replay i]
                        [--mavlink] [--keep-worst K] [--no-pictures] [--quiet]

Dispersions come from the scenario's [campaign] table or from --dispersions FILE (which wins);
see `rendezvous.planner.dispersions`. Writes DIR/runs.jsonl (streamed), runs.csv, summary.json,
histograms.png, cdf.png, polar.png, worst.png and DIR/worst/run-NNNNNN/ (`rendezvous.workflows.campaign`).
`--replay i` flies run i alone into DIR/replay/run-NNNNNN/ (the `rendezvous fly` folder).
Exit status 0 when every run passed, 1 when some failed (or the campaign could not run), 2 on bad input.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from rendezvous.cli.args import number

COUNT = number(1, what="an integer >= 1", integer=True)
INDEX = number(0, what="an integer >= 0", integer=True)


def register(sub: Any, bench: Any) -> None:
    p = sub.add_parser("campaign", help="Monte Carlo campaign: N dispersed flights, their statistics")
    p.add_argument("scenario", type=Path, metavar="SCENARIO.toml")
    p.add_argument("--runs", type=COUNT, default=None, metavar="N", help="runs 0..N-1")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    p.add_argument("--dispersions", type=Path, default=None, metavar="FILE",
                   help="a TOML with the campaign keys (default: the scenario's [campaign] table)")
    p.add_argument("--engine", choices=("local", "ray"), default="local",
                   help="local: a process pool (default); ray: a Ray cluster (--address) or local Ray")
    p.add_argument("--address", default=None, metavar="ADDR",
                   help="an existing Ray cluster (e.g. ray://head:10001 or auto); default: start one")
    p.add_argument("--workers", type=COUNT, default=None, metavar="W",
                   help="worker processes (default: the CPU count)")
    p.add_argument("--seed", type=INDEX, default=None, metavar="S",
                   help="campaign seed (default: [campaign] seed)")
    p.add_argument("--resume", action="store_true", help="continue the campaign in DIR")
    p.add_argument("--replay", type=INDEX, default=None, metavar="i",
                   help="fly run i alone with its full fly folder (DIR/replay/run-NNNNNN)")
    p.add_argument("--mavlink", action="store_true",
                   help="fly every run through the MAVLink loop of `rendezvous fly` (slower)")
    p.add_argument("--keep-worst", type=INDEX, default=3, metavar="K",
                   help="folders of the K worst runs kept whole (default 3)")
    p.add_argument("--no-pictures", action="store_true", help="no PNG pictures")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=cmd_campaign)
    from rendezvous.bench.campaign import register_bench

    register_bench(bench)


def load_spec(scenario_path: Path, dispersions_path: Path | None, seed: int | None, mavlink: bool
              ) -> Any:
    """The CampaignSpec of the command line (InputError naming the file and key on bad input)."""
    from dataclasses import replace

    from rendezvous.planner.dispersions import (
        Dispersions,
        check_engine,
        load_dispersions_file,
        scenario_dispersions,
    )
    from rendezvous.planner.scenario import load_scenario
    from rendezvous.sim.aircraft import resolve_airframe
    from rendezvous.workflows.campaign_run import CampaignSpec

    scenario = load_scenario(scenario_path)
    resolve_airframe(scenario.sim.airframe, scenario_path)  # before any run is started
    if dispersions_path is not None:
        d = load_dispersions_file(dispersions_path)
    else:
        d = scenario_dispersions(scenario_path) or Dispersions(source=str(scenario_path))
    if seed is not None:
        d = replace(d, seed=seed)
    check_engine(d, mavlink)
    return CampaignSpec(scenario=scenario, dispersions=d, seed=d.seed, mavlink=mavlink)


def cmd_campaign(args: argparse.Namespace) -> int:
    import os
    import sys

    from rendezvous.infra.errors import InputError
    from rendezvous.workflows.campaign import CampaignError, CampaignOptions, replay, run_campaign

    if args.address and args.engine != "ray":
        raise InputError(None, "--address", "a Ray cluster address needs --engine ray")
    from rendezvous.infra.output import check_output_dir

    check_output_dir(args.out, "campaign folder")  # before any run
    spec = load_spec(args.scenario, args.dispersions, args.seed, args.mavlink)
    if args.replay is not None:
        out = args.out / "replay" / f"run-{args.replay:06d}"
        row = replay(spec, args.replay, out)
        print(f"run {args.replay} (seed {spec.seed}): {row.get('status')}"
              + (f", {'PASSED' if row.get('pass') else 'FAILED'}" if row.get("status") == "flown" else ""))
        for k in ("arrival_spread_s", "formation_error_max_m", "min_separation_m",
                  "min_obstacle_clearance_m"):
            if row.get(k) is not None:
                print(f"  {k:<26} {row[k]:.3f}")
        print(f"wrote {out}")
        return 0 if row.get("pass") else 1
    if args.runs is None:
        raise InputError(None, "--runs", "expected the number of runs (or --replay i)")
    workers = args.workers or os.cpu_count() or 1
    options = CampaignOptions(engine=args.engine, workers=workers, address=args.address,
                              resume=args.resume, keep_worst=args.keep_worst,
                              pictures=not args.no_pictures, quiet=args.quiet,
                              source=str(args.scenario))
    try:
        s = run_campaign(spec, args.runs, args.out, options)
    except CampaignError as exc:
        print(f"rendezvous: campaign failed: {exc}", file=sys.stderr)
        return 1
    print_summary(s)
    print(f"wrote {args.out / 'runs.csv'}, {args.out / 'summary.json'}, pictures and "
          f"{len(s['worst_runs'])} worst run folders in {args.out / 'worst'}")
    return 0 if s["passed"] == s["runs"] else 1


def print_summary(s: dict[str, Any]) -> None:
    lo, hi = s["pass_rate_ci95"]
    print(f"{s['scenario']}: {s['runs']} runs ({s['mode']}, seed {s['seed']}): {s['passed']} passed, "
          f"{s['flown'] - s['passed']} failed, {s['not_flown']} not flown, {s['errors']} errors")
    print(f"pass rate {100 * (s['pass_rate'] or 0):.1f} % (95 % interval {100 * lo:.1f} .. {100 * hi:.1f} %)")
    print(f"  {'figure':<26} {'P50':>9} {'P95':>9} {'P99':>9} {'worst':>9} {'limit':>8}")
    for name, f in s["figures"].items():
        if not f.get("n"):
            continue
        lim = f.get("limit")
        print(f"  {name:<26} {f['p50']:>9.3f} {f['p95']:>9.3f} {f['p99']:>9.3f} {f['worst']:>9.3f} "
              f"{'' if lim is None else format(lim, 'g'):>8}")
    t = s["throughput"]
    if t.get("runs_per_hour"):
        print(f"throughput: {t['runs_this_session']} runs in {t['wall_s']:.0f} s = "
              f"{t['runs_per_hour']:.0f} runs/h ({t['engine']}, {t['workers']} workers; load average "
              f"{t['load_average_before'][0]:.1f})")
    for e in s["errors_list"][:5]:
        print(f"  run {e['run']}: error: {e['error']}")
    if s.get("replay_mismatches"):
        print(f"WARNING: {len(s['replay_mismatches'])} replayed figures differ from the table")
