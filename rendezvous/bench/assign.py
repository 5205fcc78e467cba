"""`rendezvous bench assign`: cost matrix (N^2 Dubins paths) plus assignment solve, timed for
several N, next to the paper's enumeration figures."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from rendezvous.infra.output import write_json
from rendezvous.planner.assignment import ENUMERATE_MAX_N, cost_matrix, solve_enumerate, solve_hungarian
from rendezvous.testing.generate import ring_scenario

PAPER_ENUMERATION_S = {7: 0.002, 8: 0.025, 9: 0.25, 10: 2.7}  # MATLAB, i5-2310, the paper's text


def _best_of(fn, repeats: int) -> float:  # noqa: ANN001
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def run(sizes: list[int], repeats: int, out: Path | None) -> int:
    rows = []
    print(f"{'N':>5} {'paths':>7} {'cost matrix':>12} {'hungarian':>10} {'total':>10} "
          f"{'enumerate':>10} {'paper (enum.)':>14}")
    for n in sizes:
        scenario = ring_scenario(n, seed=n)
        t_cost = _best_of(lambda s=scenario: cost_matrix(s), repeats)
        lengths = cost_matrix(scenario).lengths
        t_hung = _best_of(lambda c=lengths: solve_hungarian(c), repeats)
        t_enum = None
        if n <= ENUMERATE_MAX_N:
            t_enum = _best_of(lambda c=lengths: solve_enumerate(c), max(1, repeats // 10))
            assert abs(solve_enumerate(lengths)[1] - solve_hungarian(lengths)[1]) < 1e-6
        paper = PAPER_ENUMERATION_S.get(n)
        rows.append({"n": n, "paths": n * n, "cost_matrix_s": t_cost, "hungarian_s": t_hung,
                     "total_s": t_cost + t_hung, "enumerate_s": t_enum, "paper_enumerate_s": paper})
        enum_txt = f"{t_enum * 1e3:8.2f}ms" if t_enum is not None else f"{'refused':>10}"
        paper_txt = f"{paper:12.3f} s" if paper is not None else f"{'-':>14}"
        print(f"{n:>5} {n * n:>7} {t_cost * 1e3:10.2f}ms {t_hung * 1e3:8.3f}ms "
              f"{(t_cost + t_hung) * 1e3:8.2f}ms {enum_txt} {paper_txt}")
    print("target: N = 200 (40,000 Dubins paths) well under 1 s; best of "
          f"{repeats} runs, numpy {np.__version__}")
    if out is not None:
        write_json(Path(out) / "bench_assign.json", {"rows": rows})
    return 0
