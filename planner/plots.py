"""Plan-view pictures (matplotlib, PNG): the scene, the assignment's Dubins paths, the plan.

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

from planner.scenario import Scenario  # noqa: E402

if TYPE_CHECKING:
    from planner.assignment import Assignment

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
