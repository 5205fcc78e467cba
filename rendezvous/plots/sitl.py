"""Pictures of a SITL flight (matplotlib, PNG): flown tracks in plan view over the scene, and
altitude and airspeed against time. Plan view: east to the right, north up, as a map."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from rendezvous.planner.scenario import Scenario  # noqa: E402
from rendezvous.plots.plan import draw_scene, uav_color  # noqa: E402
from rendezvous.sim.flightlog import FlightLog  # noqa: E402


def plot_flight(log: FlightLog, scenario: Scenario, path: str | Path, title: str | None = None) -> None:
    """Flown tracks (plan view, with reached waypoints), altitude and airspeed against time."""
    fig = plt.figure(figsize=(13, 7))
    ax = fig.add_subplot(1, 2, 1)
    draw_scene(ax, scenario)
    for i, uav in enumerate(log.uavs):
        p = log.track(uav)
        ax.plot(p[:, 1], p[:, 0], color=uav_color(i), lw=1.2, label=f"UAV {uav}")
        ax.plot(p[-1, 1], p[-1, 0], "s", color=uav_color(i), ms=4)
    ax.set_title(title or f"{scenario.name}: SITL flight, {log.t[-1]:.1f} s")
    ax.legend(fontsize=7, loc="best")
    ax_h = fig.add_subplot(2, 2, 2)
    ax_v = fig.add_subplot(2, 2, 4, sharex=ax_h)
    for i, uav in enumerate(log.uavs):
        t = log.column("t_s", uav)
        ax_h.plot(t, log.column("h_m", uav), color=uav_color(i), lw=1.0)
        ax_v.plot(t, log.column("speed_mps", uav), color=uav_color(i), lw=1.0)
    ax_h.set_ylabel("altitude h (m)")
    ax_v.set_ylabel("airspeed (m/s)")
    ax_v.set_xlabel("simulated time (s)")
    for a in (ax_h, ax_v):
        a.grid(True, lw=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
