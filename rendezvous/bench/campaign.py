"""`rendezvous bench campaign`: campaign throughput with 1 and 2 workers (runs per hour).

The reference dispersions (configs/campaigns/wind5-light.toml) on configs/paper-v-j3cub.toml in
replan mode: the same runs flown by the local engine with each worker count in turn (each in
its own folder under DIR), then runs per hour, the speed-up of the largest count over one worker,
and the machine's load average before and after each (the cores are shared: a busy machine shows
in it). Beside the wall-clock figure, the CPU seconds a run takes in its worker (`cpu_run_s`)
give what the same workers do on free cores (workers x 3600 / CPU s per run).
Targets: >= 1,000 runs per hour on 2 cores; 2 workers >= 1.8x one. Writes DIR/bench_campaign.json.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path
from typing import Any

from rendezvous.infra.output import write_json
from rendezvous.infra.resources import config_path

TARGET_RUNS_PER_HOUR = 1000.0
TARGET_SPEEDUP = 1.8


def run(runs: int, workers: list[int], out: Path, scenario: Path, dispersions: Path) -> int:
    from rendezvous.cli.campaign import load_spec
    from rendezvous.workflows.campaign import CampaignOptions, run_campaign

    spec = load_spec(scenario, dispersions, None, False)
    rows: list[dict[str, Any]] = []
    for w in workers:
        where = out / f"workers-{w}"
        shutil.rmtree(where, ignore_errors=True)
        s = run_campaign(spec, runs, where, CampaignOptions(workers=w, keep_worst=0, pictures=False,
                                                            source=str(scenario)))
        t = s["throughput"]
        cpu = _mean_cpu(where)
        rows.append({"workers": w, "runs": runs, "wall_s": t["wall_s"], "runs_per_hour": t["runs_per_hour"],
                     "cpu_s_per_run": cpu, "runs_per_hour_on_free_cores": w * 3600.0 / cpu if cpu else None,
                     "load_average_before": t["load_average_before"],
                     "load_average_after": t["load_average_after"], "pass_rate": s["pass_rate"]})
        print(f"  {w} worker(s): {runs} runs in {t['wall_s']:.1f} s = {t['runs_per_hour']:.0f} runs/h "
              f"(load average {t['load_average_before'][0]:.2f} before, {t['load_average_after'][0]:.2f} "
              f"after); {cpu:.2f} CPU s per run = {w * 3600.0 / cpu:.0f} runs/h on {w} free core(s)")
    base = rows[0]["runs_per_hour"]
    best = rows[-1]["runs_per_hour"]
    speedup = best / base if base else None
    print(f"speed-up {rows[-1]['workers']} vs {rows[0]['workers']} workers: {speedup:.2f}x (target "
          f">= {TARGET_SPEEDUP}x); {best:.0f} runs/h (target >= {TARGET_RUNS_PER_HOUR:.0f})")
    write_json(out / "bench_campaign.json", {"rows": rows, "speedup": speedup,
                                             "targets": {"runs_per_hour": TARGET_RUNS_PER_HOUR,
                                                         "speedup": TARGET_SPEEDUP},
                                             "scenario": str(scenario), "dispersions": str(dispersions)})
    print(f"wrote {out / 'bench_campaign.json'}")
    return 0


def _mean_cpu(out: Path) -> float:
    """Mean CPU seconds of the worker per run (runs.csv `cpu_run_s`)."""
    import csv

    with open(out / "runs.csv", newline="") as f:
        vals = [float(r["cpu_run_s"]) for r in csv.DictReader(f) if r.get("cpu_run_s")]
    return sum(vals) / len(vals) if vals else 0.0


def cmd_bench_campaign(args: argparse.Namespace) -> int:
    return run(args.runs, args.workers, Path(args.out), args.scenario, args.dispersions)


def register_bench(bench: Any) -> None:
    b = bench.add_parser("campaign", help="campaign throughput (runs/hour) with 1 and 2 workers")
    b.add_argument("--runs", type=int, default=20, metavar="N")
    b.add_argument("--workers", type=int, nargs="+", default=[1, 2], metavar="W")
    b.add_argument("--scenario", type=Path, default=config_path("paper-v-j3cub.toml"))
    b.add_argument("--dispersions", type=Path, default=config_path("campaigns/wind5-light.toml"))
    b.add_argument("--out", type=Path, default=Path("out/bench-campaign"), metavar="DIR")
    b.set_defaults(func=cmd_bench_campaign)
