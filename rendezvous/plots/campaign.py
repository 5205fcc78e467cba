"""The pictures of a Monte Carlo campaign (matplotlib, PNG).

- histograms.png: one histogram per figure of the flown runs, the limit as a red line, P95 dashed;
- cdf.png: the empirical CDF of each figure against its limit;
- polar.png: arrival spread and minimum separation against the wind's speed (radius) and the
  direction it blows from (clockwise from north, north up), failed runs marked;
- worst.png: the worst runs' flights (plan view, planned dashed, flown solid), one panel each.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

LABELS = {"arrival_spread_s": "arrival spread (s)", "formation_error_max_m": "formation error, max (m)",
          "min_separation_m": "minimum separation (m)",
          "min_obstacle_clearance_m": "minimum obstacle clearance (m)",
          "tracking_error_max_m": "tracking error, max (m)"}


def _values(rows: list[dict[str, Any]], name: str) -> np.ndarray:
    out = [float(r[name]) for r in rows if r.get("status") == "flown" and r.get(name) not in (None, "")]
    return np.array([v for v in out if math.isfinite(v)])


def _grid(n: int) -> tuple[Any, Any]:
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.8 * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, axes.flat


def plot_campaign(rows: list[dict[str, Any]], summary: dict[str, Any], out: str | Path) -> None:
    """histograms.png, cdf.png and polar.png into `out`."""
    out = Path(out)
    figs = summary["figures"]
    names = [n for n in LABELS if figs.get(n, {}).get("n")]
    title = (f"{summary['scenario']}: {summary['runs']} runs ({summary['mode']}), pass rate "
             f"{100 * (summary['pass_rate'] or 0):.1f} % "
             f"[{100 * summary['pass_rate_ci95'][0]:.1f}, {100 * summary['pass_rate_ci95'][1]:.1f}] (95 %)")
    for kind in ("histograms", "cdf"):
        fig, axes = _grid(max(1, len(names)))
        for ax, name in zip(axes, names, strict=False):
            v = _values(rows, name)
            f = figs[name]
            if kind == "histograms":
                ax.hist(v, bins=min(40, max(5, int(math.sqrt(v.size)) * 2)), color="#4477aa", alpha=0.85)
                ax.set_ylabel("runs")
            else:
                s = np.sort(v)
                ax.step(s, np.arange(1, s.size + 1) / s.size, where="post", color="#4477aa")
                ax.set_ylabel("fraction of runs <= value")
                ax.set_ylim(0, 1.02)
            if f.get("limit") is not None:
                ax.axvline(f["limit"], color="r", lw=1.4, label=f"limit {f['limit']:g}")
            if f.get("p95") is not None:
                ax.axvline(f["p95"], color="k", ls="--", lw=1.0, label=f"P95 {f['p95']:.3g}")
            ax.set_xlabel(LABELS[name])
            ax.legend(fontsize=8)
            ax.grid(alpha=0.3)
        fig.suptitle(title)
        fig.tight_layout()
        fig.savefig(out / f"{kind}.png", dpi=90)
        plt.close(fig)
    _polar(rows, out / "polar.png", summary)


def _polar(rows: list[dict[str, Any]], path: Path, summary: dict[str, Any]) -> None:
    flown = [r for r in rows if r.get("status") == "flown"]
    fig = plt.figure(figsize=(12, 5.6))
    for k, (name, cmap) in enumerate((("arrival_spread_s", "viridis"), ("min_separation_m", "viridis_r"))):
        ax = fig.add_subplot(1, 2, k + 1, projection="polar")
        ax.set_theta_zero_location("N")
        ax.set_theta_direction(-1)
        sel = [r for r in flown if r.get(name) not in (None, "")]
        th = np.radians([float(r["wind_from_deg"]) for r in sel])
        rad = np.array([float(r["wind_speed_mps"]) for r in sel])
        val = np.array([float(r[name]) for r in sel])
        ok = np.array([bool(r.get("pass")) for r in sel], dtype=bool)
        if sel:
            sc = ax.scatter(th, rad, c=val, cmap=cmap, s=22, edgecolors="none")
            if (~ok).any():
                ax.scatter(th[~ok], rad[~ok], s=60, facecolors="none", edgecolors="r", lw=1.0,
                           label="failed run")
                ax.legend(loc="lower left", bbox_to_anchor=(-0.1, -0.12), fontsize=8)
            fig.colorbar(sc, ax=ax, pad=0.1, shrink=0.8, label=LABELS[name])
        lim = summary["figures"].get(name, {}).get("limit")
        ax.set_title(f"{LABELS[name]} vs wind (from; radius m/s)"
                     + (f", limit {lim:g}" if lim is not None else ""), fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_worst(outcomes: list[tuple[int, Any]], path: str | Path) -> None:
    """worst.png: the plan view of each worst run (`RunOutcome`s with their run number)."""
    from rendezvous.plots.plan import draw_scene, uav_color
    from rendezvous.sim.report import planned_track

    items = [(i, o) for i, o in outcomes if o is not None]
    fig, axes = _grid(max(1, len(items)))
    for ax, (i, o) in zip(axes, items, strict=False):
        sc = o.plan.scenario
        draw_scene(ax, sc)
        ids = [tr.id for tr in o.plan.trajectories]
        order = [o.log.uavs.index(u) for u in ids]
        p = o.log.positions[:, order, :]
        _, s_plan = planned_track(o.plan, 0.2)
        for k in range(len(ids)):
            c = uav_color(k)
            ax.plot(s_plan[k, :, 1], s_plan[k, :, 0], "--", color=c, lw=0.8, alpha=0.8)
            ax.plot(p[:, k, 1], p[:, k, 0], "-", color=c, lw=1.1)
        r = o.report
        ax.set_title(f"run {i}: spread {r['arrival_spread_s']:.2f} s, form. "
                     f"{r['formation_error_m']['max']:.0f} m, sep "
                     f"{(r['min_separation_m']['value'] or float('nan')):.0f} m"
                     + (" FAIL" if not r["pass"] else ""), fontsize=9)
        ax.set_aspect("equal")
    if not items:
        axes[0].text(0.5, 0.5, "no flown run", ha="center", va="center")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
