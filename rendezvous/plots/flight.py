"""flight.png: a closed-loop flight against its plan (matplotlib, PNG).

Left, the plan view (east right, north up): zone, obstacles, the planned paths (dashed) and the
flown ones (solid), the desired formation at the rendezvous time placed by the best common
translation (black triangles) and where the UAVs really were then (coloured dots). Right, from
top to bottom: the closest distance between two UAVs against time (simulation rate) with R and
the check's limit marked; each UAV's arrival time at its rendezvous point against the planned
time, with the allowed spread; each UAV's distance from its planned trajectory. In-flight
replans (a report's `replans`) show as dashed lines where the new missions took over.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rendezvous.planner.plan_io import Plan  # noqa: E402
from rendezvous.plots.plan import draw_scene, uav_color  # noqa: E402
from rendezvous.sim.flightlog import FlightLog  # noqa: E402
from rendezvous.sim.report import pair_distances, positions_at, tracking_errors  # noqa: E402


def plot_flight_report(plan: Plan, log: FlightLog, report: dict[str, Any], path: str | Path,
                       planned: tuple[np.ndarray, np.ndarray] | None = None) -> None:
    """Write flight.png (see the module docstring); `planned` is
    `rendezvous.sim.report.planned_track(plan)`."""
    from rendezvous.sim.report import planned_track

    sc = plan.scenario
    tf = sc.rendezvous_time
    ids = [tr.id for tr in plan.trajectories]
    order = [log.uavs.index(u) for u in ids]
    p = log.positions[:, order, :]
    t = log.t
    t_plan, s_plan = planned if planned is not None else planned_track(plan, 1.0 / log.rate)

    fig = plt.figure(figsize=(15, 8.5))
    ax = fig.add_axes((0.06, 0.07, 0.50, 0.86))
    draw_scene(ax, sc)
    for i, u in enumerate(ids):
        c = uav_color(i)
        ax.plot(s_plan[i, :, 1], s_plan[i, :, 0], "--", color=c, lw=0.9, alpha=0.8)
        ax.plot(p[:, i, 1], p[:, i, 0], "-", color=c, lw=1.3,
                label=f"UAV {u} -> P{plan.trajectories[i].point}")
    at_tf = positions_at(t, p, tf)
    offsets = sc.formation.offsets[[tr.point - 1 for tr in plan.trajectories]]
    desired = offsets + (at_tf - offsets).mean(axis=0)
    ring = np.argsort([tr.point for tr in plan.trajectories])
    ax.plot(desired[ring, 1], desired[ring, 0], "k-", lw=0.6, alpha=0.6)
    ax.plot(desired[:, 1], desired[:, 0], "k^", ms=7, mfc="none", label="desired formation (best fit)")
    for i in range(len(ids)):
        ax.plot(at_tf[i, 1], at_tf[i, 0], "o", color=uav_color(i), ms=4)
    ms = report["min_separation_m"]
    if ms["value"] is not None:  # the closest pair, joined
        k = int(np.argmin(np.abs(t - ms["t_s"])))
        a, b = ids.index(ms["uavs"][0]), ids.index(ms["uavs"][1])
        ax.plot([p[k, a, 1], p[k, b, 1]], [p[k, a, 0], p[k, b, 0]], "r:", lw=1.2,
                label=f"closest pair {ms['value']:.0f} m")
    at = report.get("obstacle_clearance_at")
    if at:  # the closest approach to an obstacle
        k = int(np.argmin(np.abs(t - at["t_s"])))
        i = ids.index(at["uav"])
        ax.plot(p[k, i, 1], p[k, i, 0], "rx", ms=9, mew=2,
                label=f"closest to an obstacle {report['min_obstacle_clearance_m']:.1f} m")
    ax.plot([], [], "k--", lw=0.9, label="planned")
    ax.plot([], [], "k-", lw=1.3, label="flown")
    verdict = "PASS" if report["pass"] else "FAIL: " + ", ".join(report.get("failed", []))
    wind = report.get("flight", {}).get("wind_mps", [0.0, 0.0])
    ax.set_title(f"{sc.name}: closed-loop flight, {verdict}\n"
                 f"wind {wind[0]:g} N / {wind[1]:g} E m/s, formation at t = {tf:g} s "
                 f"(max error {report['formation_error_m']['max']:.1f} m)", fontsize=10)
    ax.legend(fontsize=7, loc="best")

    ax_s = fig.add_axes((0.62, 0.71, 0.35, 0.23))
    if sc.n >= 2:
        d, _, _ = pair_distances(p)
        ax_s.plot(t, d.min(axis=1), "k-", lw=1.0, label="closest pair (flown)")
        ax_s.axhline(sc.separation, color="tab:red", ls="--", lw=1.0, label=f"R = {sc.separation:g} m")
        lim = report["checks"]["separation"]["limit"]
        if abs(lim - sc.separation) > 1e-9:
            ax_s.axhline(lim, color="tab:orange", ls=":", lw=1.0, label=f"limit {lim:g} m")
        ms = report["min_separation_m"]
        if ms["value"] is not None:
            ax_s.plot(ms["t_s"], ms["value"], "rv", ms=6,
                      label=f"min {ms['value']:.1f} m (UAVs {ms['uavs'][0]}, {ms['uavs'][1]})")
        ax_s.set_ylim(0.0, float(max(4 * sc.separation, sc.separation + 50)))
        ax_s.axvline(tf, color="0.5", lw=0.8, ls=":")
        ax_s.legend(fontsize=7, loc="upper right")
    ax_s.set_ylabel("separation (m)")
    ax_s.set_xlabel("simulated time (s)")

    ax_a = fig.add_axes((0.62, 0.39, 0.35, 0.23))
    arrivals = np.array([report["arrival_time_s"][str(u)] for u in ids]) - tf
    ax_a.bar(range(len(ids)), arrivals, color=[uav_color(i) for i in range(len(ids))])
    for k, v in enumerate(arrivals):
        ax_a.text(k, v, f"{v:+.2f}", ha="center", va="bottom" if v >= 0 else "top", fontsize=7)
    mid = 0.5 * (arrivals.max() + arrivals.min())
    half = 0.5 * report["checks"]["arrival_spread"]["limit"]
    ax_a.axhspan(mid - half, mid + half, color="tab:green", alpha=0.15,
                 label=f"allowed spread {2 * half:g} s")
    ax_a.axhline(0.0, color="k", lw=0.8)
    ax_a.set_xticks(range(len(ids)), [f"UAV {u}" for u in ids], fontsize=8)
    ax_a.set_ylabel(f"arrival - {tf:g} s (s)")
    ax_a.set_title(f"arrival at the rendezvous points: spread {report['arrival_spread_s']:.2f} s",
                   fontsize=9)
    ax_a.legend(fontsize=7, loc="best")

    ax_t = fig.add_axes((0.62, 0.07, 0.35, 0.23))
    err = tracking_errors(t, p, t_plan, s_plan, tf)
    te = t[t <= tf + 1e-9]
    for i, u in enumerate(ids):
        ax_t.plot(te, err[i], color=uav_color(i), lw=0.9, label=f"UAV {u}")
    ax_t.set_ylabel("distance from plan (m)")
    ax_t.set_xlabel("simulated time (s)")
    ax_t.legend(fontsize=6, ncol=4, loc="upper left")
    for r in report.get("replans", []):  # in-flight replans: when the new missions took over
        if r.get("vehicles_updated"):
            for a in (ax_s, ax_t):
                a.axvline(r.get("switched_at_s", r["t_s"]), color="m", lw=0.8, ls="--")
            ax_t.annotate("replan", (r.get("switched_at_s", r["t_s"]), 0.95), fontsize=6, color="m",
                          xycoords=("data", "axes fraction"), ha="left", va="top")
    for a in (ax_s, ax_a, ax_t):
        a.grid(True, lw=0.3)
    fig.savefig(path, dpi=100)
    plt.close(fig)
