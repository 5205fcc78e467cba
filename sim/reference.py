"""The timed reference trajectory the SITL autopilot tracks, rebuilt from a mission's schedule.

A `rendezvous.mav.missions.schedule.Schedule` (recovered from the received mission items only) gives each
NAV_WAYPOINT a time. `reference_from_schedule` turns the timed waypoints into local positions
(x north, y east, h up around the home position) and fits a C2 cubic spline in time through
them: position, velocity and acceleration at any time, passing through every waypoint exactly
at its scheduled time. With waypoints at every planning node (2 s apart) the spline reproduces
the planned curve to well under a metre; with sparse waypoints it is the smoothest path that
keeps the schedule. The start velocity is the aircraft's own when the mission starts where it
is (otherwise the first leg's), the end velocity is the last leg's; before the first and after
the last waypoint the reference continues straight at those velocities.
`TimedReference.at(t)` is a scalar evaluation (no numpy) for the per-step loop.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from rendezvous.mav.missions.items import CMD_NAV_WAYPOINT
from rendezvous.mav.missions.schedule import Schedule
from rendezvous.sim.localframe import LocalFrame
from scipy.interpolate import CubicSpline

MIN_LEG_TIME = 1e-3  # s: a waypoint not this much later than the previous one is dropped
MIN_LEG_LENGTH = 0.05  # m: nor one this close to it
REPARAM_SAMPLES = 8  # Simpson intervals / 2 per leg for the arc length


@dataclass(frozen=True)
class TimedReference:
    times: tuple[float, ...]  # scheduled time of each timed waypoint (s), increasing
    points: np.ndarray  # (M, 3) local positions x, y, h (m)
    seqs: tuple[int, ...]  # mission seq of each timed waypoint
    lengths: tuple[float, ...]  # arc length along the path (m) at each waypoint
    timing: tuple[tuple[float, ...], ...]  # per leg: arc length since its start, c1..c3 in tau
    reparam: tuple[tuple[float, ...], ...]  # per leg: geometric parameter u(arc length), q1..q3
    geometry: tuple[tuple[tuple[float, ...], ...], ...]  # per leg, per axis: c0..c3 in u
    start_velocity: tuple[float, float, float]
    end_velocity: tuple[float, float, float]

    @property
    def duration(self) -> float:
        return self.times[-1]

    def at(self, t: float) -> tuple[float, float, float, float, float, float, float, float, float]:
        """(x, y, h, vx, vy, vh, ax, ay, ah) at time t (s since mission start)."""
        ts = self.times
        if t <= ts[0] or t >= ts[-1]:
            first = t <= ts[0]
            p = self.points[0] if first else self.points[-1]
            v = self.start_velocity if first else self.end_velocity
            dt = t - (ts[0] if first else ts[-1])
            return (p[0] + v[0] * dt, p[1] + v[1] * dt, p[2] + v[2] * dt, v[0], v[1], v[2],
                    0.0, 0.0, 0.0)
        i = bisect.bisect_right(ts, t) - 1
        tau = t - ts[i]
        c1, c2, c3 = self.timing[i]
        w = tau * (c1 + tau * (c2 + tau * c3))  # arc length since waypoint i
        wd = c1 + tau * (2.0 * c2 + 3.0 * tau * c3)  # speed along the path
        wdd = 2.0 * c2 + 6.0 * tau * c3
        q1, q2, q3 = self.reparam[i]
        u = w * (q1 + w * (q2 + w * q3))  # geometric parameter
        du = q1 + w * (2.0 * q2 + 3.0 * w * q3)
        ddu = 2.0 * q2 + 6.0 * w * q3
        ud = du * wd  # du/dt
        udd = ddu * wd * wd + du * wdd
        out = [0.0] * 9
        for a, c in enumerate(self.geometry[i]):
            dp = c[1] + u * (2.0 * c[2] + 3.0 * u * c[3])
            out[a] = c[0] + u * (c[1] + u * (c[2] + u * c[3]))
            out[3 + a] = dp * ud
            out[6 + a] = (2.0 * c[2] + 6.0 * u * c[3]) * ud * ud + dp * udd
        return tuple(out)  # type: ignore[return-value]

    def sample(self, t: np.ndarray) -> np.ndarray:
        """(len(t), 9) array of `at` for many times (plots, tests)."""
        return np.array([self.at(float(x)) for x in np.asarray(t, dtype=float).ravel()])

    def peak_acceleration(self, n: int = 20) -> float:
        """Largest horizontal acceleration of the reference (m/s^2), sampled n times per leg."""
        ts = np.concatenate([np.linspace(a, b, n, endpoint=False)
                             for a, b in zip(self.times[:-1], self.times[1:], strict=True)])
        s = self.sample(ts)
        return float(np.max(np.hypot(s[:, 6], s[:, 7]))) if len(s) else 0.0


def _monotone_slopes(t: np.ndarray, s: np.ndarray, d0: float, d1: float) -> np.ndarray:
    """Knot slopes of a monotone cubic Hermite through (t, s) (Fritsch-Carlson weighted harmonic
    means of the adjacent leg speeds), with the given end slopes."""
    h = np.diff(t)
    m = np.diff(s) / h
    d = np.empty(len(t))
    d[0], d[-1] = d0, d1
    for k in range(1, len(t) - 1):
        if m[k - 1] <= 0.0 or m[k] <= 0.0:
            d[k] = 0.0
            continue
        w1, w2 = 2.0 * h[k] + h[k - 1], h[k] + 2.0 * h[k - 1]
        d[k] = (w1 + w2) / (w1 / m[k - 1] + w2 / m[k])
    return d


def fit_reference(times: Sequence[float], points: np.ndarray, seqs: Sequence[int] | None = None,
                  start_velocity: Sequence[float] | None = None,
                  end_velocity: Sequence[float] | None = None) -> TimedReference:
    """The timed reference through `points` (M, 3) at `times`.

    Geometry and timing are fitted separately so that sparse waypoints with different leg speeds
    do not make the speed overshoot: the path is a C2 cubic spline in the cumulative chord length
    s through the waypoints, clamped to the start and end directions; the time law s(t) is a
    monotone cubic Hermite through (t_k, s_k) whose speed stays between adjacent leg speeds.
    Missing end velocities are the chord velocities of the first / last leg.
    """
    t = np.asarray(times, dtype=float)
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(t) != len(p) or len(t) < 2:
        raise ValueError("a timed reference needs at least two waypoints, one time each")
    seq = list(seqs) if seqs is not None else list(range(len(t)))
    keep = [0]
    for i in range(1, len(t)):  # a waypoint not later, or not away from the previous one, is dropped
        if t[i] > t[keep[-1]] + MIN_LEG_TIME and np.linalg.norm(p[i] - p[keep[-1]]) > MIN_LEG_LENGTH:
            keep.append(i)
    t, p, seq = t[keep], p[keep], [seq[i] for i in keep]
    if len(t) < 2:
        raise ValueError("a timed reference needs waypoints at two different times and places")
    v0 = np.asarray(start_velocity, dtype=float) if start_velocity is not None \
        else (p[1] - p[0]) / (t[1] - t[0])
    v1 = np.asarray(end_velocity, dtype=float) if end_velocity is not None \
        else (p[-1] - p[-2]) / (t[-1] - t[-2])
    chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    n0 = max(float(np.linalg.norm(v0)), 1e-6)
    n1 = max(float(np.linalg.norm(v1)), 1e-6)
    geo = CubicSpline(chord, p, axis=0, bc_type=((1, v0 / n0), (1, v1 / n1)))
    c = geo.c  # (4, M-1, 3), highest power first
    geometry = tuple(tuple(tuple(float(c[3 - k, i, a]) for k in range(4)) for a in range(3))
                     for i in range(len(t) - 1))
    # arc length of each leg (Simpson on the spline's speed) and the inverse map u(arc length):
    # a cubic Hermite with exact ends and end slopes 1 / |P'(u)|, continuous across waypoints
    d1 = geo.derivative()
    arcs, reparam = [], []
    for i in range(len(t) - 1):
        h = chord[i + 1] - chord[i]
        uu = np.linspace(0.0, h, 2 * REPARAM_SAMPLES + 1)
        speed = np.linalg.norm(d1(chord[i] + uu), axis=1)
        wgt = np.ones(len(uu))
        wgt[1:-1:2], wgt[2:-1:2] = 4.0, 2.0
        length = float(np.sum(wgt * speed) * (uu[1] - uu[0]) / 3.0)
        g0, g1 = 1.0 / max(speed[0], 1e-6), 1.0 / max(speed[-1], 1e-6)
        slope = h / length
        reparam.append((g0, (3.0 * slope - 2.0 * g0 - g1) / length,
                        (g0 + g1 - 2.0 * slope) / (length * length)))
        arcs.append(length)
    s = np.concatenate([[0.0], np.cumsum(arcs)])
    d = _monotone_slopes(t, s, n0, n1)
    timing = []
    for i in range(len(t) - 1):
        h = t[i + 1] - t[i]
        slope = (s[i + 1] - s[i]) / h
        timing.append((float(d[i]), float((3.0 * slope - 2.0 * d[i] - d[i + 1]) / h),
                       float((d[i] + d[i + 1] - 2.0 * slope) / (h * h))))
    return TimedReference(times=tuple(float(x) for x in t), points=p, seqs=tuple(seq),
                          lengths=tuple(float(x) for x in s), timing=tuple(timing),
                          reparam=tuple(tuple(float(x) for x in r) for r in reparam),
                          geometry=geometry,
                          start_velocity=(float(v0[0]), float(v0[1]), float(v0[2])),
                          end_velocity=(float(v1[0]), float(v1[1]), float(v1[2])))


def timed_waypoints(schedule: Schedule) -> list:
    """The schedule's NAV_WAYPOINTs with a finite time, in mission order."""
    return [w for w in schedule.waypoints if w.command == CMD_NAV_WAYPOINT and math.isfinite(w.t)]


def reference_from_schedule(schedule: Schedule, frame: LocalFrame,
                            start_velocity: Sequence[float] | None = None) -> TimedReference | None:
    """The timed reference of a mission, or None when it has fewer than two timed waypoints."""
    wps = timed_waypoints(schedule)
    if len(wps) < 2:
        return None
    pts = np.array([frame.to_local(w.lat, w.lon, w.alt_amsl) for w in wps])
    try:
        return fit_reference([w.t for w in wps], pts, [w.seq for w in wps], start_velocity)
    except ValueError:
        return None
