"""`rendezvous bench plan`: the paper's Figures 10-12 (objective and planning time for V, line and
column formations with N = 1..7), the NLP baseline beside it (CasADi + IPOPT on P5 with the same
Dubins guess, `--nlp`), and a generated 20-UAV case. Writes a table, JSON and a PNG.

Targets: the 7-UAV paper cases under 0.5 s each; at least 50x faster than the NLP
baseline with an objective no worse; 20 UAVs under 10 s. Timings are wall time of the whole
planner (assignment + SCP + fine-grid check), best of `--repeats`.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from rendezvous.infra.output import write_json
from rendezvous.infra.progress import Progress
from rendezvous.infra.resources import configs_dir
from rendezvous.planner.scenario import Scenario, load_scenario
from rendezvous.testing.generate import ring_scenario

CONFIGS = configs_dir()
PAPER_7UAV_S = {"scp": 88.5, "gpops": 426.5}  # the paper's averages over the three cases


def _plan_once(scenario: Scenario, options: Any) -> tuple[Any, float]:
    from rendezvous.planner.hierarchy import plan

    t0 = time.perf_counter()
    p = plan(scenario, options)
    return p, time.perf_counter() - t0


def _nlp(scenario: Scenario, objective: str) -> dict[str, Any]:
    from rendezvous.planner.assignment import assign
    from rendezvous.planner.guess import initial_guess
    from rendezvous.planner.nlp_baseline import solve_nlp

    a = assign(scenario)
    r = solve_nlp(scenario, a, initial_guess(scenario, a, "dubins"), objective=objective)
    return {"status": r.status, "objective": r.objective, "time_s": r.solve_time_s + r.build_time_s,
            "solve_s": r.solve_time_s, "iterations": r.iterations}


def run(args: argparse.Namespace) -> int:
    from rendezvous.cli.plan import plan_options_from_args

    options = plan_options_from_args(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    cases = [(shape, n) for shape in args.shapes for n in args.sizes]
    with Progress("bench plan") as progress:
        for k, (shape, n) in enumerate(cases, start=1):
            scenario = load_scenario(CONFIGS / f"paper-{shape}.toml").first(n)
            progress.update(f"{shape} N = {n} ({k}/{len(cases)})", force=True)
            best, p = float("inf"), None
            for _ in range(max(1, args.repeats)):
                p, seconds = _plan_once(scenario, options)
                best = min(best, seconds)
            assert p is not None
            row = {"shape": shape, "n": n, "status": p.status, "objective": p.objective,
                   "time_s": best, "iterations": len(p.iterations),
                   "solver_s": p.timing.get("solver_s")}
            if args.nlp:
                progress.update(f"{shape} N = {n}: NLP baseline", force=True)
                row["nlp"] = _nlp(scenario, args.objective)
            rows.append(row)
        large = None
        if args.large:
            scenario = ring_scenario(args.large, seed=1, obstacles=args.large // 2)
            progress.update(f"generated {args.large} UAVs", force=True)
            p, seconds = _plan_once(scenario, options)
            large = {"n": args.large, "obstacles": len(scenario.obstacles), "status": p.status,
                     "objective": p.objective, "time_s": seconds, "iterations": len(p.iterations)}
    _print(rows, large)
    write_json(out / "bench_plan.json", {"rows": rows, "large": large,
                                         "paper_7uav_average_s": PAPER_7UAV_S})
    _plot(rows, out / "bench_plan.png")
    print(f"wrote {out / 'bench_plan.json'} and {out / 'bench_plan.png'}")
    return 0


def _print(rows: list[dict[str, Any]], large: dict[str, Any] | None) -> None:
    head = f"{'shape':<7} {'N':>2} {'status':<10} {'objective':>10} {'time s':>8} {'its':>4}"
    nlp = any("nlp" in r for r in rows)
    if nlp:
        head += f" {'NLP obj':>10} {'NLP s':>8} {'speed-up':>9} {'obj diff':>9}"
    print(head)
    for r in rows:
        line = (f"{r['shape']:<7} {r['n']:>2} {r['status'][:10]:<10} {r['objective']:>10.2f} "
                f"{r['time_s']:>8.3f} {r['iterations']:>4}")
        if "nlp" in r:
            b = r["nlp"]
            line += (f" {b['objective']:>10.2f} {b['time_s']:>8.2f} {b['time_s'] / r['time_s']:>8.1f}x "
                     f"{100 * (r['objective'] - b['objective']) / b['objective']:>+8.1f}%")
        print(line)
    print(f"the paper (MATLAB, SeDuMi, i5-2310): 7 UAVs SCP {PAPER_7UAV_S['scp']} s, "
          f"GPOPS-II {PAPER_7UAV_S['gpops']} s on average; targets: 7 UAVs < 0.5 s, >= 50x the NLP")
    if large:
        print(f"generated {large['n']} UAVs with {large['obstacles']} obstacles: {large['status']}, "
              f"objective {large['objective']:.1f}, {large['time_s']:.2f} s, "
              f"{large['iterations']} iterations (target < 10 s)")


def _plot(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shapes = sorted({r["shape"] for r in rows}, key=["v", "line", "column"].index)
    fig, axes = plt.subplots(2, len(shapes), figsize=(4.5 * len(shapes), 7), squeeze=False)
    for c, shape in enumerate(shapes):
        rs = [r for r in rows if r["shape"] == shape]
        n = [r["n"] for r in rs]
        axes[0, c].plot(n, [r["objective"] for r in rs], "o-", label="SCP (ours)")
        axes[1, c].semilogy(n, [r["time_s"] for r in rs], "o-", label="SCP (ours)")
        if all("nlp" in r for r in rs):
            axes[0, c].plot(n, [r["nlp"]["objective"] for r in rs], "s--", label="CasADi + IPOPT")
            axes[1, c].semilogy(n, [r["nlp"]["time_s"] for r in rs], "s--", label="CasADi + IPOPT")
        axes[0, c].set_title(f"{shape} formation")
        axes[0, c].set_ylabel("objective sum ||u|| h")
        axes[1, c].set_ylabel("planning time (s)")
        axes[1, c].set_xlabel("number of UAVs")
        for a in axes[:, c]:
            a.grid(True, lw=0.3)
            a.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
