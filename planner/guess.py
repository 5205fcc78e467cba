"""Initial guesses for the trajectory optimization, as nominal states and controls at the nodes.

"dubins" (the paper's): horizontal positions along each UAV's assigned Dubins path at a constant
arc-length rate over the rendezvous time, altitude linearly interpolated from the initial to the
final altitude; course follows the path (unwrapped, so its end value picks the multiple of 2 pi
that the terminal course is held at). "straight": a straight line from the initial position to
the assigned point placed at the zone centre.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from rendezvous.planner.assignment import Assignment
from rendezvous.planner.dubins import DubinsPath, shortest, shortest_path
from rendezvous.planner.plan_info import PlanInfo
from rendezvous.planner.plan_io import Plan, Trajectory
from rendezvous.planner.scenario import Scenario
from rendezvous.planner.status import PlanStatus

GUESSES = ("dubins", "straight", "timed")
BAND_MARGIN = 0.1  # of the planning speed band kept clear of either limit by the timed cruise
RAMP_FRACTION = 0.5  # of the weakest tangential acceleration limit the timed ramps use
MAX_RADIUS_FACTOR = 6.0  # the timed guess stretches a path by radius up to this times r_i
STRETCH_MARGIN = 0.1  # of the band above the minimum speed that sets the stretched length
RADIUS_ROUNDS = 6  # grid refinements (33 points each) of the stretched radius
CRUISE_ROUNDS = 7  # grid refinements (33 points each) of the timed cruise speed
MAX_LOOPS = 0  # loops the timed guess may add at the start (0: measured costlier than the SCP's own)


def _finish(scenario: Scenario, i: int, t: np.ndarray, xy: np.ndarray, chi: np.ndarray,
            h: np.ndarray, speed: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """States and controls at the node times from sampled positions, course and altitude.

    The nominal speed and flight-path angle blend from the initial to the final state, so the
    guess meets the initial (18) and terminal (23) conditions exactly; controls follow from it.
    """
    uav = scenario.uavs[i]
    fin = scenario.final
    w = t / scenario.rendezvous_time
    if speed is None:
        speed = uav.speed + (fin.speed - uav.speed) * w
    ground = np.hypot(*np.gradient(xy, t, axis=0).T)
    gamma = np.arctan2(np.gradient(h, t), np.maximum(ground, 1e-3))
    glo, ghi = scenario.limits.flight_path_angle
    gamma = np.clip(gamma, glo, ghi)
    gamma[0], gamma[-1] = uav.flight_path_angle, fin.flight_path_angle
    u = np.column_stack([np.gradient(speed, t), speed * np.cos(gamma) * np.gradient(chi, t),
                         speed * np.gradient(gamma, t)])
    u = np.clip(u, scenario.limits.u_min, scenario.limits.u_max)
    states = np.column_stack([xy[:, 0], xy[:, 1], h, speed, chi, gamma])
    states[0] = uav.state  # the initial state is given
    return states, u


def dubins_guess(scenario: Scenario, assignment: Assignment) -> list[Trajectory]:
    k = scenario.intervals
    t = np.linspace(0.0, scenario.rendezvous_time, k + 1)
    out = []
    for i, (path, j) in enumerate(zip(assignment.paths, assignment.points, strict=True)):
        s = path.length * t / scenario.rendezvous_time
        pose = path.sample(s)
        h0 = scenario.uavs[i].position[2]
        h1 = scenario.final.altitude + scenario.formation.offsets[j, 2]
        h = h0 + (h1 - h0) * t / scenario.rendezvous_time
        states, u = _finish(scenario, i, t, pose[:, :2], pose[:, 2], h)
        out.append(Trajectory(id=scenario.uavs[i].id, point=j + 1, t=t, states=states, controls=u))
    return out


def straight_guess(scenario: Scenario, assignment: Assignment) -> list[Trajectory]:
    k = scenario.intervals
    t = np.linspace(0.0, scenario.rendezvous_time, k + 1)
    out = []
    for i, j in enumerate(assignment.points):
        u0 = scenario.uavs[i]
        goal = assignment.costs.goals[j]
        a = np.asarray(u0.position[:2])
        b = goal[:2]
        w = (t / scenario.rendezvous_time)[:, None]
        xy = a + (b - a) * w
        d = b - a
        course = np.arctan2(d[1], d[0]) if np.hypot(*d) > 1e-6 else u0.course
        # keep the course near the initial one (no artificial unwinding)
        course = u0.course + np.angle(np.exp(1j * (course - u0.course)))
        chi = np.full(k + 1, course)
        h0 = u0.position[2]
        h1 = scenario.final.altitude + scenario.formation.offsets[j, 2]
        h = h0 + (h1 - h0) * w[:, 0]
        states, u = _finish(scenario, i, t, xy, chi, h)
        out.append(Trajectory(id=u0.id, point=j + 1, t=t, states=states, controls=u))
    return out


def _profile(t: np.ndarray, v0: float, vc: float, vf: float, accel: float) -> np.ndarray:
    """Speed ramping from v0 to vc and from vc to vf at `accel` (faster when time is short)."""
    tf = float(t[-1])
    a = max(accel, (abs(vc - v0) + abs(vf - vc)) / tf * 1.0001)
    t1, t2 = abs(vc - v0) / a, abs(vf - vc) / a
    v = np.full_like(t, vc)
    up = t < t1
    v[up] = v0 + np.sign(vc - v0) * a * t[up]
    down = t > tf - t2
    v[down] = vf + np.sign(vc - vf) * a * (tf - t[down])
    return v


def _distance(t: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Cumulative integral of the speed (trapezoids)."""
    return np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])


def _covered(t: np.ndarray, v0: float, vc: np.ndarray, vf: float, accel: float) -> np.ndarray:
    """The distance the profile of each cruise speed in `vc` (M,) covers by t[-1] (`_profile`)."""
    tf = float(t[-1])
    a = np.maximum(accel, (np.abs(vc - v0) + np.abs(vf - vc)) / tf * 1.0001)[:, None]
    t1, t2 = np.abs(vc - v0)[:, None] / a, np.abs(vf - vc)[:, None] / a
    v = np.where(t < t1, v0 + np.sign(vc - v0)[:, None] * a * t, vc[:, None])
    v = np.where(t > tf - t2, vf + np.sign(vc - vf)[:, None] * a * (tf - t), v)
    return np.sum(0.5 * (v[:, 1:] + v[:, :-1]) * np.diff(t), axis=1)


def _cruise_for(length: float, t: np.ndarray, v0: float, vf: float, accel: float,
                band: tuple[float, float]) -> float:
    """The cruise speed within `band` whose profile covers `length` (the nearest bound if none):
    the first of a grid of speeds that covers it, the grid refined around it."""
    lo, hi = band
    for _ in range(CRUISE_ROUNDS):
        grid = np.linspace(lo, hi, 33)
        covers = _covered(t, v0, grid, vf, accel) >= length
        k = int(np.argmax(covers)) if covers.any() else len(grid)
        lo, hi = (grid[k - 1] if k > 0 else lo), (grid[k] if k < len(grid) else hi)
    return 0.5 * (lo + hi)


def _with_loops(path: DubinsPath, loops: int) -> DubinsPath:
    seg = path.segments
    return replace(path, segments=(seg[0] + 2.0 * np.pi * loops * path.radius, seg[1], seg[2]))


def _stretched(start: np.ndarray, goal: np.ndarray, r0: float, r_min: float, need: float,
               most: float) -> DubinsPath:
    """A Dubins path from start to goal between `need` and `most` long when there is one: the
    smallest larger radius first, then (MAX_LOOPS > 0) whole loops at the start; else the path
    whose length is nearest that interval."""
    base = shortest_path(start, goal, r0)
    if base.length >= need:
        return base
    radii = r0 * np.geomspace(1.0, MAX_RADIUS_FACTOR, 48)
    lengths, _, _ = shortest(np.repeat(start[None], len(radii), 0), np.repeat(goal[None], len(radii), 0),
                             radii)
    fits = np.nonzero((lengths >= need) & (lengths <= most))[0]
    if fits.size:
        k = int(fits[0])
        best = shortest_path(start, goal, float(radii[k]))
        if k > 0 and lengths[k - 1] < need:  # the smallest radius that makes up the length
            lo, hi = float(radii[k - 1]), float(radii[k])
            for _ in range(RADIUS_ROUNDS):  # the first of a grid that does, the grid refined
                grid = np.linspace(lo, hi, 33)
                fit = shortest(np.repeat(start[None], len(grid), 0),
                               np.repeat(goal[None], len(grid), 0), grid)[0] >= need
                fit[-1] = True  # hi makes it up
                i = int(np.argmax(fit))
                lo, hi = float(grid[max(i - 1, 0)]), float(grid[i])
            cand = shortest_path(start, goal, hi)
            if need <= cand.length <= most:
                best = cand
        return best
    def gap(length: float) -> float:
        return max(need - length, length - most, 0.0)

    gaps = np.maximum(np.maximum(need - lengths, lengths - most), 0.0)
    k = int(np.argmin(gaps))  # the first radius nearest the interval, unless the base is as near
    candidates = [base if gap(base.length) <= gaps[k] else shortest_path(start, goal,
                                                                         float(radii[k]))]
    for loops in range(1, MAX_LOOPS + 1):
        looped = [_with_loops(shortest_path(start, goal, r), loops)
                  for r in np.linspace(r_min, MAX_RADIUS_FACTOR * r0, 40)]
        fitting = [p for p in looped if need <= p.length <= most]
        if fitting:
            return min(fitting, key=lambda p: p.length)
        candidates += looped
    return min(candidates, key=lambda p: gap(p.length))


def timed_guess(scenario: Scenario, assignment: Assignment) -> list[Trajectory]:
    """Time-consistent Dubins guesses (see the module docstring)."""
    s = scenario
    k = s.intervals
    tf = s.rendezvous_time
    t = np.linspace(0.0, tf, k + 1)
    tt = np.linspace(0.0, tf, 20 * k + 1)  # finer grid for the distance integral
    lim = s.limits
    vlo, vhi = lim.planning_speed
    m = BAND_MARGIN * (vhi - vlo)
    band = (vlo + m, vhi - m)
    accel = min(lim.accel_max[0], -lim.accel_min[0])
    if lim.energy_rate is not None:  # level flight at a typical point of the table
        accel = min(accel, float(np.median(lim.energy_rate.maximum)),
                    float(-np.median(lim.energy_rate.minimum)))
    accel = RAMP_FRACTION * max(accel, 1e-3)
    u2max = min(abs(lim.accel_min[1]), abs(lim.accel_max[1]))
    wind = np.array(s.wind, dtype=float)
    out = []
    for i, j in enumerate(assignment.points):
        u0 = s.uavs[i]
        goal = assignment.costs.goals[j].copy()
        goal[:2] -= wind * tf  # the air path ends upwind of the point; the drift brings it there
        start = np.array([u0.position[0], u0.position[1], u0.course])
        r0 = float(assignment.costs.radii[i])
        v0, vf = u0.speed, s.final.speed
        need = _distance(tt, _profile(tt, v0, vlo + STRETCH_MARGIN * (vhi - vlo), vf, accel))[-1]
        most = _distance(tt, _profile(tt, v0, band[1], vf, accel))[-1]
        r_min = max(v0, band[0], vf) ** 2 / max(u2max, 1e-6) * 1.05
        path = _stretched(start, goal, r0, r_min, need, most)
        vc = _cruise_for(path.length, tt, v0, vf, accel, (band[0], vhi))
        v = _profile(tt, v0, vc, vf, accel)
        dist = _distance(tt, v)
        dist *= path.length / dist[-1]  # exactly to the goal (a no-op unless the time is short)
        s_nodes = np.interp(t, tt, dist)
        pose = path.sample(s_nodes)
        xy = pose[:, :2] + wind[None, :] * t[:, None]
        h0 = u0.position[2]
        h1 = s.final.altitude + s.formation.offsets[j, 2]
        h = h0 + (h1 - h0) * t / tf
        # the speed that covers the path (outside the band only when no path fits the time)
        speed = np.clip(np.interp(t, tt, v) * (path.length / _distance(tt, v)[-1]), vlo, vhi)
        speed[0], speed[-1] = v0, vf
        states, u = _finish(s, i, t, xy, pose[:, 2], h, speed)
        out.append(Trajectory(id=u0.id, point=j + 1, t=t, states=states, controls=u))
    return out


def initial_guess(scenario: Scenario, assignment: Assignment, kind: str = "dubins"
                  ) -> list[Trajectory]:
    if kind == "dubins":
        return dubins_guess(scenario, assignment)
    if kind == "straight":
        return straight_guess(scenario, assignment)
    if kind == "timed":
        return timed_guess(scenario, assignment)
    raise ValueError(f"unknown initial guess {kind!r}; expected one of {GUESSES}")


def guess_plan(scenario: Scenario, assignment: Assignment, kind: str = "dubins") -> Plan:
    """The initial guess packaged as a (not converged) plan, for tools and tests."""
    trajectories = initial_guess(scenario, assignment, kind)
    h = scenario.step
    objective = float(sum(np.linalg.norm(tr.controls, axis=1).sum() * h for tr in trajectories))
    return Plan(scenario=scenario, status=PlanStatus.INITIAL_GUESS, objective=objective,
                trajectories=trajectories, info=PlanInfo(initial_guess=kind))
