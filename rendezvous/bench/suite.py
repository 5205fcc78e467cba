"""`rendezvous bench suite`: the planner on seeded generated scenarios, beside the NLP baseline.

Cases come from `rendezvous.testing.generate.suite_case(index, seed)` (families in turn: V, line,
column and custom formations, spacing equal to the separation, tight and loose time, obstacles
across the direct paths, planned wind, 12-20 UAVs; paper or J3Cub limits, zone and final course
drawn in every family). Each case is analysed (`rendezvous.planner.feasibility`), planned by
`rendezvous.planner.hierarchy.plan` and, with `--nlp`, solved by CasADi + IPOPT from the Dubins
guess of the same first assignment, with a wall-time cap. Writes `suite.csv`, `suite.json` (rows,
the table by family and the headline figures) and `failures/case-NNN.png` for every case that did
not converge; prints the table and a progress line per case on stderr.
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import statistics
import time
from pathlib import Path
from typing import Any

from rendezvous.infra.output import write_json, write_text_atomic
from rendezvous.infra.progress import Progress
from rendezvous.testing.generate import FAMILIES, SuiteCase, suite_case

COLUMNS = ("case", "family", "n", "shape", "limits", "obstacles", "wind", "slack", "tf_s",
           "status", "objective", "time_s", "cpu_s", "iterations", "nlp_status", "nlp_feasible",
           "nlp_objective", "nlp_time_s", "nlp_cpu_s", "ratio", "reason")
NLP_FEASIBLE_TOL = 1e-3  # largest violation of P5 (m, m/s, rad) a solved NLP may keep


NLP_GUESSES = ("timed", "dubins")  # the NLP's initial guesses, in order (as the planner's)


def _nlp(case: SuiteCase, cap: float) -> dict[str, Any]:
    """The NLP from the planner's initial guess, and from its fallback guess when that does not
    give a feasible solution (IPOPT capped at `cap` s of CPU time per try); times are summed."""
    from rendezvous.planner.assignment import assign
    from rendezvous.planner.guess import initial_guess
    from rendezvous.planner.nlp_baseline import solve_nlp

    s = case.scenario
    a = assign(s)
    t0 = time.perf_counter()
    c0 = time.process_time()
    for guess in NLP_GUESSES:
        r = solve_nlp(s, a, initial_guess(s, a, guess), objective="l2",
                      ipopt_options={"max_cpu_time": float(cap)})
        feasible = bool(r.success and r.max_violation <= NLP_FEASIBLE_TOL
                        and r.max_defect <= NLP_FEASIBLE_TOL)
        if feasible:
            break
    out = {"nlp_status": r.status, "nlp_feasible": feasible, "nlp_objective": r.l2_cost,
           "nlp_time_s": time.perf_counter() - t0, "nlp_cpu_s": time.process_time() - c0,
           "nlp_max_violation": r.max_violation, "nlp_max_defect": r.max_defect, "nlp_guess": guess}
    if feasible:  # the NLP's solution held to our standard: re-integrated, checked between the nodes
        import numpy as np

        from rendezvous.planner.fine_check import fine_check
        from rendezvous.planner.lowlevel import FORMATION_TOLERANCE

        check = fine_check(s, a.points, np.array([t.states for t in r.trajectories]),
                           np.array([t.controls for t in r.trajectories]), 0.05)
        out["nlp_fine_ok"] = bool(check.passes(s, FORMATION_TOLERANCE))
        out["nlp_fine_failures"] = check.failures(s)
    return out


def run_case(case: SuiteCase, options: Any, nlp_cap: float | None,
             failures: Path | None = None, nlp_max_n: int = 1000) -> dict[str, Any]:
    """One row of the suite: the analysis, our plan, and the NLP (IPOPT capped at `nlp_cap` s of
    CPU time, so that the cap does not depend on the machine's load) when `nlp_cap` is given and
    the case has at most `nlp_max_n` UAVs."""
    from rendezvous.planner.feasibility import analyse
    from rendezvous.planner.hierarchy import plan

    s = case.scenario
    row: dict[str, Any] = {"case": case.index, "family": case.family, "n": s.n,
                           "shape": case.tags["shape"], "limits": case.tags["limits"],
                           "obstacles": len(s.obstacles), "wind": case.tags["wind"],
                           "slack": case.tags["slack"], "tf_s": s.rendezvous_time,
                           "scenario": s.name}
    t0 = time.perf_counter()
    report = analyse(s)
    row["feasibility_ms"] = (time.perf_counter() - t0) * 1e3
    if not report.feasible:
        row.update(status="infeasible", objective=math.nan, time_s=time.perf_counter() - t0,
                   iterations=0, reason=report.reasons[0])
    else:
        t0, c0 = time.perf_counter(), time.process_time()
        p = plan(s, options)
        row.update(status=p.status, objective=p.objective, time_s=time.perf_counter() - t0,
                   cpu_s=time.process_time() - c0,
                   iterations=len(p.iterations),
                   reason="" if p.converged else "; ".join(
                       [p.status] + list(p.info.diagnosis or ())[:2]))
        if not p.converged and failures is not None:
            from rendezvous.plots.plan import plot_plan

            failures.mkdir(parents=True, exist_ok=True)
            plot_plan(p, failures / f"case-{case.index:03d}.png", p.check)
    if nlp_cap is not None and s.n <= nlp_max_n and report.memory_bytes < 2 ** 30:
        row.update(_nlp(case, nlp_cap))
        if row["nlp_feasible"] and row["status"] == "converged":
            row["ratio"] = row["objective"] / row["nlp_objective"]
    return row


def _median(values: list[float]) -> float:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    return statistics.median(vals) if vals else math.nan


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The table by family and the headline figures of the issue's 'done when'."""
    def stats(rs: list[dict[str, Any]]) -> dict[str, Any]:
        solved = [r for r in rs if r.get("nlp_feasible")]
        both = [r for r in solved if r["status"] == "converged"]
        fine = [r for r in solved if r.get("nlp_fine_ok")]
        return {"cases": len(rs), "converged": sum(r["status"] == "converged" for r in rs),
                "nlp_solved_fine": len(fine),
                "converged_of_nlp_solved_fine": sum(r["status"] == "converged" for r in fine),
                "infeasible": sum(r["status"] == "infeasible" for r in rs),
                "nlp_solved": len(solved), "converged_of_nlp_solved": len(both),
                "median_ratio": _median([r.get("ratio") for r in both]),
                "median_time_s": _median([r["time_s"] for r in rs]),
                "median_cpu_s": _median([r.get("cpu_s") for r in rs]),
                "median_nlp_cpu_s": _median([r.get("nlp_cpu_s") for r in rs]),
                "median_cpu_s_nlp_cases": _median([r.get("cpu_s") for r in rs
                                                   if r.get("nlp_cpu_s") is not None]),
                "median_time_s_nlp_cases": _median([r["time_s"] for r in rs
                                                    if r.get("nlp_time_s") is not None]),
                # IPOPT's CPU per wall second: above 1 where its linear algebra ran threads
                "nlp_cpu_per_wall": _median([r["nlp_cpu_s"] / r["nlp_time_s"] for r in rs
                                             if r.get("nlp_cpu_s") is not None
                                             and r.get("nlp_time_s")]),
                "max_time_s": max((r["time_s"] for r in rs), default=math.nan),
                "median_nlp_time_s": _median([r.get("nlp_time_s") for r in rs])}

    fams = [f for f in FAMILIES if any(r["family"] == f for r in rows)]
    by_family = {f: stats([r for r in rows if r["family"] == f]) for f in fams}
    total = stats(rows)
    large = [r["time_s"] for r in rows if r["n"] >= 20 and r["status"] != "infeasible"]
    refused_but_solved = [r["case"] for r in rows
                          if r["status"] == "infeasible" and r.get("nlp_feasible")]
    failures = [{"case": r["case"], "family": r["family"], "n": r["n"], "status": r["status"],
                 "reason": r["reason"], "nlp_feasible": r.get("nlp_feasible")}
                for r in rows if r["status"] != "converged"]
    return {"by_family": by_family, "total": total,
            "converged_fraction_of_nlp_solved": (total["converged_of_nlp_solved"]
                                                 / total["nlp_solved"] if total["nlp_solved"]
                                                 else math.nan),
            "speedup_median": (total["median_nlp_time_s"] / total["median_time_s_nlp_cases"]
                               if total["median_time_s_nlp_cases"] else math.nan),
            "cpu_speedup_median": (total["median_nlp_cpu_s"] / total["median_cpu_s_nlp_cases"]
                                   if total["median_cpu_s_nlp_cases"] else math.nan),
            "converged_fraction_of_nlp_solved_fine": (total["converged_of_nlp_solved_fine"]
                                                      / total["nlp_solved_fine"]
                                                      if total["nlp_solved_fine"] else math.nan),
            "max_time_20_uavs_s": max(large, default=math.nan),
            "refused_but_nlp_solved": refused_but_solved, "failures": failures}


def _fmt(v: Any, spec: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(v, spec)


def table(rows: list[dict[str, Any]], summary: dict[str, Any]) -> str:
    out = [f"{'case':>4} {'family':<10} {'N':>2} {'shape':<6} {'limits':<6} {'obs':>3} {'wind':<4} "
           f"{'tf s':>6} {'status':<22} {'objective':>9} {'time s':>7} {'NLP':<4} {'NLP obj':>9} "
           f"{'NLP s':>6} {'ratio':>6}"]
    for r in rows:
        nlp = "" if "nlp_feasible" not in r else ("ok" if r["nlp_feasible"] else "fail")
        out.append(f"{r['case']:>4} {r['family']:<10} {r['n']:>2} {r['shape']:<6} {r['limits']:<6} "
                   f"{r['obstacles']:>3} {'yes' if r['wind'] else 'no':<4} {r['tf_s']:>6.1f} "
                   f"{r['status'][:22]:<22} {_fmt(r['objective'], '9.2f')} {r['time_s']:>7.2f} "
                   f"{nlp:<4} {_fmt(r.get('nlp_objective'), '9.2f')} "
                   f"{_fmt(r.get('nlp_time_s'), '6.1f')} {_fmt(r.get('ratio'), '6.3f')}")
    out.append("")
    out.append(f"{'family':<10} {'cases':>5} {'conv':>4} {'infeas':>6} {'NLP ok':>6} "
               f"{'conv|NLP':>8} {'med ratio':>9} {'med s':>6} {'max s':>6} {'NLP med s':>9}")
    for name, st in list(summary["by_family"].items()) + [("all", summary["total"])]:
        out.append(f"{name:<10} {st['cases']:>5} {st['converged']:>4} {st['infeasible']:>6} "
                   f"{st['nlp_solved']:>6} {st['converged_of_nlp_solved']:>8} "
                   f"{_fmt(st['median_ratio'], '9.4f')} {_fmt(st['median_time_s'], '6.2f')} "
                   f"{_fmt(st['max_time_s'], '6.2f')} {_fmt(st['median_nlp_time_s'], '9.2f')}")
    out.append(f"converged of the NLP-solved: {_fmt(summary['converged_fraction_of_nlp_solved'], '.3f')}"
               f" (target 0.95); median objective ratio {_fmt(summary['total']['median_ratio'], '.4f')}"
               f" (target <= 1.02); planner vs NLP median time "
               f"{_fmt(summary['speedup_median'], '.1f')}x wall, "
               f"{_fmt(summary['cpu_speedup_median'], '.1f')}x CPU on the NLP cases (target 20x; "
               f"IPOPT {_fmt(summary['total']['nlp_cpu_per_wall'], '.2f')} CPU s per wall s); "
               "slowest 20-UAV case "
               f"{_fmt(summary['max_time_20_uavs_s'], '.2f')} s (target 10 s)")
    out.append(f"NLP solutions that also pass our fine-grid check (re-integrated, between the nodes): "
               f"{summary['total']['nlp_solved_fine']} of {summary['total']['nlp_solved']}; converged "
               f"of those: {summary['total']['converged_of_nlp_solved_fine']} "
               f"({_fmt(summary['converged_fraction_of_nlp_solved_fine'], '.3f')})")
    if summary["refused_but_nlp_solved"]:
        out.append(f"REFUSED BUT SOLVED BY THE NLP: cases {summary['refused_but_nlp_solved']}")
    for f in summary["failures"]:
        out.append(f"  case {f['case']} ({f['family']}, N = {f['n']}): {f['reason']}")
    return "\n".join(out)


def _csv(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: r.get(k, "") for k in COLUMNS})
    return buf.getvalue()


def run(args: argparse.Namespace) -> int:
    from rendezvous.cli.plan import plan_options_from_args
    from rendezvous.infra.errors import InputError

    if not 1 <= args.cases <= 10000:
        raise InputError(None, "--cases", f"expected 1 to 10000 cases, got {args.cases}")
    if args.nlp and not args.nlp_time_cap > 0:
        raise InputError(None, "--nlp-time-cap", f"expected a positive number of seconds, got "
                                                 f"{args.nlp_time_cap:g}")
    options = plan_options_from_args(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    indices = range(args.start, args.start + args.cases)
    with Progress("bench suite") as progress:
        for k, index in enumerate(indices, start=1):
            case = suite_case(index, args.seed)
            progress.update(f"case {index} ({k}/{args.cases}): {case.family}, N = {case.scenario.n}",
                            force=True)
            row = run_case(case, options, args.nlp_time_cap if args.nlp else None,
                           out / "failures", args.nlp_max_n)
            rows.append(row)
            write_text_atomic(out / "suite.csv", _csv(rows))  # a partial table survives a stop
            progress.update(f"case {index}: {row['status']} in {row['time_s']:.2f} s"
                            + (f", NLP {row['nlp_status']} in {row['nlp_time_s']:.1f} s"
                               if "nlp_status" in row else ""), force=True)
    summary = summarize(rows)
    print(table(rows, summary))
    write_text_atomic(out / "suite.csv", _csv(rows))
    write_json(out / "suite.json", {"format": "rendezvous.bench-suite/1", "seed": args.seed,
                                    "start": args.start, "cases": args.cases, "nlp": bool(args.nlp),
                                    "nlp_time_cap_s": args.nlp_time_cap if args.nlp else None,
                                    "rows": rows, "summary": summary})
    print(f"wrote {out / 'suite.csv'}, {out / 'suite.json'}"
          + (f" and {len(summary['failures'])} failure pictures in {out / 'failures'}"
             if summary["failures"] else ""))
    return 0
