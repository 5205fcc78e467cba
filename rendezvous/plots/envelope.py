"""Picture of a measured airframe envelope (matplotlib, PNG): the energy-rate table against
airspeed (full throttle and idle, one line per lateral acceleration, with the trim cross-check and
the onset rate), and the bank limit with the level trim band."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from rendezvous.sim.envelope import Envelope  # noqa: E402

_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def plot_envelope(env: Envelope, path: str | Path) -> None:
    """Energy-rate bounds against airspeed (left) and bank limit against airspeed (right)."""
    fig, (ax, axb) = plt.subplots(1, 2, figsize=(13, 5.5), gridspec_kw={"width_ratios": [3, 2]})
    for j, a in enumerate(env.lateral):
        color = _COLORS[j % len(_COLORS)]
        for which, style in (("max", "-"), ("min", "--")):
            cells = [c for c in env.cells if c.lateral == a and c.which == which and c.run is not None]
            v = [c.speed for c in cells]
            label = f"{'full throttle' if which == 'max' else 'idle'}, lateral {a:g} m/s^2"
            ax.plot(v, [c.value for c in cells], style, color=color, marker="o", ms=4, label=label)
            ax.plot(v, [c.trim_rate for c in cells], "x", color=color, ms=6)
            ax.plot(v, [c.run.onset for c in cells], ".", color=color, ms=4, alpha=0.5)
            for c in cells:
                if c.note:
                    ax.annotate(f"thr {c.run.throttle:.2f}", (c.speed, c.value), fontsize=7,
                                textcoords="offset points", xytext=(4, -10 if which == "min" else 6))
    ax.axhline(0.0, color="k", lw=0.6)
    for v, _ in env.dropped:
        ax.axvline(v, color="0.6", lw=0.8, ls=":")
    ax.plot([], [], "x", color="k", label="steady state by trim (steepest climb / descent)")
    ax.plot([], [], ".", color="k", alpha=0.5, label="onset: first 2 s after the throttle step")
    ax.set_xlabel("airspeed (m/s)")
    ax.set_ylabel("g sin(gamma) + dV/dt (m/s^2)")
    ax.set_title(f"{env.airframe} at {env.altitude:g} m: sustained energy rate")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7, loc="best")

    v = [b.speed for b in env.bank_limits]
    axb.plot(v, [math.degrees(b.bank) for b in env.bank_limits], "o-", color="tab:blue", label="bank limit")
    for b in env.bank_limits:
        axb.annotate(b.limited_by, (b.speed, math.degrees(b.bank)), fontsize=7, textcoords="offset points",
                     xytext=(3, 4))
    s = env.suggestion
    axb.axhline(s.safe_bank_deg, color="tab:green", ls="--", lw=1.0,
                label=f"|u2| = {s.safe_lateral:g} m/s^2 ({s.safe_bank_deg:.1f} deg)")
    axb.axvspan(env.band.low, env.band.high, color="0.92", zorder=0, label="level trim band")
    axb.set_xlim(env.band.low - 2.0, env.band.high + 2.0)
    axb.set_ylim(0.0, 90.0)
    axb.set_xlabel("airspeed (m/s)")
    axb.set_ylabel("bank (deg)")
    axb.set_title(f"level trim {env.band.low:g}..{env.band.high:g} m/s; steepest level turn")
    axb.grid(True, lw=0.3)
    axb.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
