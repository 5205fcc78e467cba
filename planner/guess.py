"""Initial guesses for the trajectory optimization, as nominal states and controls at the nodes.

"dubins" (the paper's): horizontal positions along each UAV's assigned Dubins path at a constant
arc-length rate over the rendezvous time, altitude linearly interpolated from the initial to the
final altitude; course follows the path (unwrapped, so its end value picks the multiple of 2 pi
that the terminal course is held at). "straight": a straight line from the initial position to
the assigned point placed at the zone centre.
"""

from __future__ import annotations

import numpy as np
from rendezvous.planner.assignment import Assignment
from rendezvous.planner.plan_info import PlanInfo
from rendezvous.planner.plan_io import Plan, Trajectory
from rendezvous.planner.scenario import Scenario
from rendezvous.planner.status import PlanStatus

GUESSES = ("dubins", "straight")


def _finish(scenario: Scenario, i: int, t: np.ndarray, xy: np.ndarray, chi: np.ndarray,
            h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """States and controls at the node times from sampled positions, course and altitude.

    The nominal speed and flight-path angle blend from the initial to the final state, so the
    guess meets the initial (18) and terminal (23) conditions exactly; controls follow from it.
    """
    uav = scenario.uavs[i]
    fin = scenario.final
    w = t / scenario.rendezvous_time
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


def initial_guess(scenario: Scenario, assignment: Assignment, kind: str = "dubins"
                  ) -> list[Trajectory]:
    if kind == "dubins":
        return dubins_guess(scenario, assignment)
    if kind == "straight":
        return straight_guess(scenario, assignment)
    raise ValueError(f"unknown initial guess {kind!r}; expected one of {GUESSES}")


def guess_plan(scenario: Scenario, assignment: Assignment, kind: str = "dubins") -> Plan:
    """The initial guess packaged as a (not converged) plan, for tools and tests."""
    trajectories = initial_guess(scenario, assignment, kind)
    h = scenario.step
    objective = float(sum(np.linalg.norm(tr.controls, axis=1).sum() * h for tr in trajectories))
    return Plan(scenario=scenario, status=PlanStatus.INITIAL_GUESS, objective=objective,
                trajectories=trajectories, info=PlanInfo(initial_guess=kind))
