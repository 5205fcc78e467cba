"""Picture of exported missions (PNG): each UAV's planned trajectory, its mission waypoints as
recovered from the items alone, the rendezvous points, the formation leg and the loiter circles.
East to the right, north up, as in `rendezvous.plots.plan`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rendezvous.plots.plan import draw_scene, plt, uav_color


def plot_missions(plan: Any, missions: dict[int, Any], path: str | Path) -> None:
    """`missions`: UAV id -> `rendezvous.mav.missions.build.TimedMission`."""
    from matplotlib.patches import Circle

    from rendezvous.mav.missions.fit import hermite, node_velocities
    from rendezvous.mav.missions.schedule import recover_schedule

    s = plan.scenario
    fig, ax = plt.subplots(figsize=(8, 7))
    draw_scene(ax, s)
    for i, tr in enumerate(plan.trajectories):
        tm = missions[tr.id]
        c = uav_color(i)
        fine = hermite(tr.t, tr.states[:, :3], node_velocities(tr.states, s.wind))
        ax.plot(fine.p[:, 1], fine.p[:, 0], "-", color=c, lw=0.8, alpha=0.6)
        sched = recover_schedule(tm.items, tm.home)
        p = sched.local_positions(s.origin)
        ax.plot(p[:-1, 1], p[:-1, 0], ".", color=c, ms=3)
        r = next(k for k, w in enumerate(sched.waypoints) if w.seq == tm.rendezvous_seq)
        ax.plot(p[r, 1], p[r, 0], "^", color=c, ms=7, mec="k", mew=0.5)
        ax.plot(p[r:-1, 1], p[r:-1, 0], "--", color=c, lw=1.0)
        loiter = sched.waypoints[-1]
        ax.add_patch(Circle((p[-1, 1], p[-1, 0]), abs(loiter.loiter_radius), fill=False, ls=":",
                            color=c, lw=0.8))
        ax.text(p[0, 1] + 40, p[0, 0] - 80, f"{len(tm.nodes)} wp", color=c, fontsize=7)
    ax.set_title(f"{s.name}: timed missions ({next(iter(missions.values())).autopilot}), "
                 f"waypoints from the items, rendezvous ^", fontsize=9)
    ax.legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
