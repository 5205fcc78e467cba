"""replans.png: the wind estimate and every replan of a flight against time (matplotlib, PNG).

Top: the fleet's wind estimate (north and east, with its 1-sigma band) against the air the flight
really had (when the report knows it), and a vertical line at every replan (solid: missions
handed over; dashed: not used).
Bottom: each replan's solve time (wall and CPU) and the 0.3 s target, labelled with its trigger.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

SOLVE_TARGET = 0.3  # s


def _true_wind(report: dict[str, Any], t: np.ndarray) -> np.ndarray | None:
    """The air the flight had (None: not known, as on a live fleet)."""
    fl = report["flight"]
    if fl.get("wind_mps") is None:
        return None
    w = np.tile(np.asarray(fl["wind_mps"], dtype=float), (len(t), 1))
    step = fl.get("wind_step")
    if step:
        w[t >= step[0]] = step[1]
    return w


def plot_replans(report: dict[str, Any], path: str | Path) -> None:
    """Write replans.png from a report with `replans` and `wind_estimates` (see the docstring)."""
    est = report.get("wind_estimates", [])
    replans = report.get("replans", [])
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    if est:
        t = np.array([e["t_s"] for e in est])
        n = np.array([e["north_mps"] for e in est])
        e_ = np.array([e["east_mps"] for e in est])
        s = np.array([e["sigma_mps"] for e in est])
        for val, name, color in ((n, "north", "tab:blue"), (e_, "east", "tab:orange")):
            ax1.plot(t, val, color=color, label=f"estimate {name}")
            ax1.fill_between(t, val - s, val + s, color=color, alpha=0.2)
        tt = np.linspace(0.0, float(t[-1]), 400)
        w = _true_wind(report, tt)
        if w is not None:
            ax1.plot(tt, w[:, 0], "--", color="tab:blue", lw=1, label="true north")
            ax1.plot(tt, w[:, 1], "--", color="tab:orange", lw=1, label="true east")
    for r in replans:
        used = bool(r.get("vehicles_updated"))
        ax1.axvline(r["t_s"], color="k", ls="-" if used else ":", lw=1)
    ax1.set_ylabel("wind (m/s)")
    ax1.set_title(f"{report.get('scenario', '')}: wind estimate and {len(replans)} replans")
    ax1.legend(loc="best", fontsize=8)
    ax1.grid(alpha=0.3)
    if replans:
        t = [r["t_s"] for r in replans]
        ax2.bar(np.array(t) - 0.4, [r.get("solve_time_s") or 0.0 for r in replans], width=0.8, label="wall")
        ax2.bar(np.array(t) + 0.4, [r.get("cpu_time_s") or 0.0 for r in replans], width=0.8, label="CPU")
        for r in replans:
            ax2.annotate(f"{r.get('status', '?')}\n{len(r.get('vehicles_updated', []))} UAVs",
                         (r["t_s"], r.get("solve_time_s") or 0.0), fontsize=7, ha="center", va="bottom")
    ax2.axhline(SOLVE_TARGET, color="r", ls="--", lw=1, label=f"{SOLVE_TARGET} s target")
    ax2.set_ylabel("replan time (s)")
    ax2.set_xlabel("t (s)")
    ax2.legend(loc="best", fontsize=8)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
