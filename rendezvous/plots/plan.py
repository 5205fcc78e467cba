"""Plan-view pictures (matplotlib, PNG): the scene, the assignment's Dubins paths, the plan with
its altitude, speed and separation against time.

Plan views put east to the right and north up (axes y east, x north), as a map does.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

from rendezvous.planner.scenario import Scenario  # noqa: E402

if TYPE_CHECKING:
    from rendezvous.planner.assignment import Assignment
    from rendezvous.planner.fine_check import FineCheck
    from rendezvous.planner.plan_io import Plan

COLORS = plt.get_cmap("tab10").colors


def uav_color(i: int) -> tuple[float, float, float]:
    return COLORS[i % len(COLORS)]


def draw_scene(ax: plt.Axes, scenario: Scenario, starts: bool = True) -> None:
    """Zone, obstacles and the UAVs' initial positions with heading arrows."""
    zc = scenario.zone.center
    ax.add_patch(Circle((zc[1], zc[0]), scenario.zone.radius, fill=False, ls="--", lw=1.2,
                        color="tab:green", label="rendezvous zone"))
    for k, o in enumerate(scenario.obstacles):
        ax.add_patch(Circle((o.center[1], o.center[0]), o.radius, color="0.55", alpha=0.45,
                            lw=0, label="obstacle" if k == 0 else None))
    if starts:
        for i, u in enumerate(scenario.uavs):
            x, y = u.position[0], u.position[1]
            ax.plot(y, x, "o", color=uav_color(i), ms=5)
            ln = 150.0
            ax.annotate("", xy=(y + ln * np.sin(u.course), x + ln * np.cos(u.course)), xytext=(y, x),
                        arrowprops={"arrowstyle": "->", "color": uav_color(i), "lw": 1.5})
            ax.text(y + 40, x + 40, f"UAV {u.id}", color=uav_color(i), fontsize=8)
    ax.set_xlabel("east y (m)")
    ax.set_ylabel("north x (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, lw=0.3)


def plot_assignment(scenario: Scenario, assignment: Assignment, path: str | Path) -> None:
    """Like the left half of the paper's Figure 7: paths to the points placed at the zone centre."""
    fig, ax = plt.subplots(figsize=(8, 7))
    draw_scene(ax, scenario)
    goals = assignment.costs.goals
    for j, g in enumerate(goals):
        ax.plot(g[1], g[0], "k^", ms=6)
        ax.text(g[1] + 25, g[0] - 45, f"P{j + 1}", fontsize=8)
    for i, (p, j) in enumerate(zip(assignment.paths, assignment.points, strict=True)):
        s = np.linspace(0.0, p.length, max(2, int(p.length / 10.0)))
        xy = p.sample(s)
        ax.plot(xy[:, 1], xy[:, 0], color=uav_color(i), lw=1.3,
                label=f"UAV {scenario.uavs[i].id} -> P{j + 1} {p.word} {p.length:.0f} m")
    ax.set_title(f"{scenario.name}: assignment by Dubins length "
                 f"(total {assignment.total_length:.0f} m, {assignment.solver})")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_plan(plan: Plan, path: str | Path, fine: FineCheck | None = None) -> None:
    """Like the right half of the paper's Figure 7, plus altitude, speed and separation."""
    s = plan.scenario
    fig = plt.figure(figsize=(13, 7.5))
    ax = fig.add_axes((0.05, 0.08, 0.5, 0.84))
    draw_scene(ax, s)
    for i, tr in enumerate(plan.trajectories):
        if fine is not None:
            ax.plot(fine.states[i, :, 1], fine.states[i, :, 0], color=uav_color(i), lw=1.3,
                    label=f"UAV {tr.id} -> P{tr.point}")
        else:
            ax.plot(tr.y, tr.x, color=uav_color(i), lw=1.3, label=f"UAV {tr.id} -> P{tr.point}")
        ax.plot(tr.y, tr.x, ".", color=uav_color(i), ms=2.5)
    end = np.array([[tr.x[-1], tr.y[-1]] for tr in plan.trajectories])
    order = np.argsort([tr.point for tr in plan.trajectories])
    ax.plot(end[order, 1], end[order, 0], "k-", lw=0.6, alpha=0.6)
    ax.plot(end[:, 1], end[:, 0], "k^", ms=6, label="formation at arrival")
    ax.set_title(f"{s.name}: {plan.status}, objective {plan.objective:.1f}")
    ax.legend(fontsize=7, loc="best")
    t = plan.trajectories[0].t
    axes = [fig.add_axes((0.62, 0.70 - 0.3 * k, 0.35, 0.22)) for k in range(3)]
    for i, tr in enumerate(plan.trajectories):
        axes[0].plot(t, tr.h, color=uav_color(i), lw=1.0)
        axes[1].plot(t, tr.V, color=uav_color(i), lw=1.0)
    axes[0].set_ylabel("altitude h (m)")
    axes[1].set_ylabel("speed V (m/s)")
    lo, hi = s.limits.speed
    axes[1].axhline(lo, color="0.5", ls=":")
    axes[1].axhline(hi, color="0.5", ls=":")
    if s.n >= 2:
        if fine is not None and fine.pair_min is not None:
            axes[2].plot(fine.t, fine.pair_min.min(axis=0), "k-", lw=1.0, label="closest pair (fine)")
        P = np.array([[tr.x, tr.y, tr.h] for tr in plan.trajectories]).transpose(0, 2, 1)
        ii, jj = np.triu_indices(s.n, 1)
        d = np.linalg.norm(P[ii] - P[jj], axis=-1).min(axis=0)
        axes[2].plot(t, d, "k.", ms=3, label="closest pair (nodes)")
        axes[2].axhline(s.separation, color="tab:red", ls="--", label=f"R = {s.separation:g} m")
        top = float(max(4 * s.separation, s.separation + 50))
        axes[2].set_ylim(0.0, top)
        axes[2].legend(fontsize=7, loc="upper right")
    axes[2].set_ylabel("separation (m)")
    axes[2].set_xlabel("t (s)")
    for a in axes:
        a.grid(True, lw=0.3)
    fig.savefig(path, dpi=100)
    plt.close(fig)
