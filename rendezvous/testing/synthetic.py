"""Flyable synthetic trajectories in the planner's point-mass model, for tests and benchmarks.

Until converged plans exist for every case, the SITL is exercised on trajectories with the same
structure as a plan (`rendezvous.planner.plan_io.Trajectory`: nodes every `step` seconds, states x, y, h, V,
chi, gamma and controls u1, u2, u3) that an airframe can really fly: smooth random controls kept
inside a lateral-acceleration bound, a speed band, a climb limit and an energy-rate band
(g sin(gamma) + u1), integrated with RK4 at 0.05 s. Deterministic for a given seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rendezvous.planner.plan_info import PlanInfo
from rendezvous.planner.plan_io import Plan, Trajectory
from rendezvous.planner.scenario import Scenario

G = 9.80665


@dataclass(frozen=True)
class FlyableLimits:
    speed: tuple[float, float] = (23.0, 37.0)  # m/s
    lateral: float = 4.0  # |u2| m/s^2 (about 22 deg of bank)
    climb: float = 1.5  # |dh/dt| m/s
    energy_rate: tuple[float, float] = (-0.45, 0.6)  # g sin(gamma) + u1 (m/s^2)
    accel: float = 0.35  # |u1| m/s^2


def _smooth(rng: np.random.Generator, t: np.ndarray, n: int, period: tuple[float, float]) -> np.ndarray:
    """A sum of n random sinusoids, normalized to [-1, 1]."""
    out = np.zeros_like(t)
    for _ in range(n):
        w = 2.0 * math.pi / rng.uniform(*period)
        out += rng.uniform(0.5, 1.0) * np.sin(w * t + rng.uniform(0, 2 * math.pi))
    m = np.max(np.abs(out))
    return out / m if m > 0 else out


@dataclass(frozen=True)
class SyntheticFlight:
    trajectory: Trajectory  # the nodes, as in a plan
    fine_t: np.ndarray  # (M,) every 0.05 s
    fine_states: np.ndarray  # (M, 6)


def flyable_trajectory(uav_id: int, state0: np.ndarray, duration: float = 80.0, step: float = 2.0,
                       seed: int = 0, limits: FlyableLimits | None = None) -> SyntheticFlight:
    """A trajectory from `state0` (x, y, h, V, chi, gamma), nodes every `step` s."""
    lim = limits or FlyableLimits()
    rng = np.random.default_rng(seed)
    dt = 0.05
    n = int(round(duration / dt))
    tf = np.arange(n + 1) * dt
    lat_profile = lim.lateral * _smooth(rng, tf, 3, (25.0, 60.0))
    climb_profile = lim.climb * _smooth(rng, tf, 2, (30.0, 80.0))
    speed_profile = 0.5 * (lim.speed[0] + lim.speed[1]) + 0.35 * (lim.speed[1] - lim.speed[0]) \
        * _smooth(rng, tf, 2, (30.0, 70.0))
    s = np.array(state0, dtype=float)
    states = np.zeros((n + 1, 6))
    controls = np.zeros((n + 1, 3))

    def control(k: int, st: np.ndarray) -> np.ndarray:
        v, gam = st[3], st[5]
        u2 = lat_profile[k]
        # flight path toward the climb profile, acceleration toward the speed profile
        u3 = float(np.clip(0.5 * (math.asin(np.clip(climb_profile[k] / v, -0.2, 0.2)) - gam) * v,
                           -1.0, 1.0))
        u1 = float(np.clip(0.15 * (speed_profile[k] - v), -lim.accel, lim.accel))
        e = G * math.sin(gam) + u1  # keep the energy rate inside its band
        u1 += float(np.clip(e, *lim.energy_rate) - e)
        return np.array([u1, u2, u3])

    def f(st: np.ndarray, u: np.ndarray) -> np.ndarray:
        _, _, _, v, chi, gam = st
        return np.array([v * math.cos(gam) * math.cos(chi), v * math.cos(gam) * math.sin(chi),
                         v * math.sin(gam), u[0], u[1] / (v * math.cos(gam)), u[2] / v])

    for k in range(n + 1):
        u = control(k, s)
        states[k], controls[k] = s, u
        if k == n:
            break
        k1 = f(s, u)
        k2 = f(s + 0.5 * dt * k1, u)
        k3 = f(s + 0.5 * dt * k2, u)
        k4 = f(s + dt * k3, u)
        s = s + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    every = int(round(step / dt))
    idx = np.arange(0, n + 1, every)
    tr = Trajectory(id=uav_id, point=uav_id, t=tf[idx], states=states[idx], controls=controls[idx])
    return SyntheticFlight(tr, tf, states)


def synthetic_plan(scenario: Scenario, seed: int = 0, limits: FlyableLimits | None = None) -> Plan:
    """A plan-shaped set of flyable trajectories, one per UAV from its initial state, over the
    scenario's rendezvous time at its node spacing (status "synthetic": not a rendezvous)."""
    trajectories = []
    for i, u in enumerate(scenario.uavs):
        fl = flyable_trajectory(u.id, u.state, scenario.rendezvous_time, scenario.step,
                                seed + 7919 * i, limits)
        tr = fl.trajectory
        trajectories.append(Trajectory(id=u.id, point=i + 1, t=tr.t, states=tr.states,
                                       controls=tr.controls))
    return Plan(scenario=scenario, status="synthetic", objective=0.0, trajectories=trajectories,
                info=PlanInfo(other={"synthetic_seed": seed}))
