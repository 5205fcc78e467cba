"""Campaign statistics: the pass rate with its Wilson 95 % interval, and tail figures per column.

Percentiles are taken towards the bad side of each figure: for a figure that must stay small
(arrival spread) P95 is the value 95 % of the runs stay under; for one that must stay large
(minimum separation) it is the value 95 % of the runs stay above (the 5th percentile), so that
"P99 of the minimum separation" is how close the closest pair comes in the worst percent.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

Z95 = 1.959963984540054  # two-sided 95 % normal quantile


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ((0, 1) for n = 0)."""
    if n <= 0:
        return 0.0, 1.0
    p = successes / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


def tail_figures(values: list[float], way: str) -> dict[str, Any]:
    """P50 / P95 / P99 / worst / mean of the finite values, towards the bad side (`way` = "max":
    large is bad, "min": small is bad)."""
    v = np.array([float(x) for x in values if x is not None and x != "" and math.isfinite(float(x))])
    if v.size == 0:
        return {"n": 0, "p50": None, "p95": None, "p99": None, "worst": None, "mean": None}
    def q(p: float) -> float:
        return float(np.percentile(v, p if way == "max" else 100 - p))

    return {"n": int(v.size), "p50": q(50), "p95": q(95), "p99": q(99),
            "worst": float(v.max() if way == "max" else v.min()), "mean": float(v.mean())}


def summarize(rows: list[dict[str, Any]], figures: dict[str, tuple[str, str | None]],
              limits: dict[str, float], check_names: tuple[str, ...]) -> dict[str, Any]:
    """summary.json's statistics over the rows of a campaign."""
    n = len(rows)
    passed = sum(1 for r in rows if r.get("status") == "flown" and r.get("pass") is True)
    flown = [r for r in rows if r.get("status") == "flown"]
    lo, hi = wilson_interval(passed, n)
    out: dict[str, Any] = {
        "runs": n, "flown": len(flown),
        "not_flown": sum(1 for r in rows if r.get("status") == "not_flown"),
        "errors": sum(1 for r in rows if r.get("status") == "error"),
        "passed": passed,
        "pass_rate": passed / n if n else None,
        "pass_rate_ci95": [lo, hi], "ci_method": "Wilson score, 95 %",
        "figures": {}, "checks": {},
    }
    for name, (way, check) in figures.items():
        f = tail_figures([r.get(name) for r in flown], way)
        f["worse_when"] = "larger" if way == "max" else "smaller"
        if check is not None and check in limits:
            f["limit"] = limits[check]
        out["figures"][name] = f
    for name in check_names:
        vals = [r.get(f"{name}_pass") for r in flown if r.get(f"{name}_pass") in (True, False)]
        if vals:
            k = sum(1 for v in vals if v)
            lo, hi = wilson_interval(k, len(vals))
            out["checks"][name] = {"pass_rate": k / len(vals), "ci95": [lo, hi], "n": len(vals)}
    return out
