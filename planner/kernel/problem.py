"""The problem data of P5 for one scenario and one assignment, in the arrays the kernel uses.

Built once (`problem_data`) and never changed: node times, initial states, the UAV pairs and
the separation each must keep, the obstacles grown by the tracking margin, the state and control
bounds, the energy-rate model, and the terminal targets (with each UAV's course turns).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from rendezvous.planner.scenario import EnergyRateLimits, Scenario
from rendezvous.planner.separation import required_separation


@dataclass(frozen=True, eq=False)
class ProblemData:
    scenario: Scenario
    points: tuple[int, ...]  # points[i]: 0-based rendezvous point of UAV i
    N: int  # UAVs
    K: int  # intervals
    h: float  # s per interval
    t: np.ndarray  # (K+1,) node times
    wind: np.ndarray | None  # (2,) m/s, None without wind
    s0: np.ndarray  # (N, 6) initial states
    pairs: np.ndarray  # (P, 2) UAV index pairs i < j
    pair_need: np.ndarray  # (P,) planned separation of each pair
    pair_end_dir: np.ndarray  # (P, 3) unit vector of each pair's formation offset (i minus j):
    # their relative position at the rendezvous, fixed by the formation
    pair_end_dist: np.ndarray  # (P,) the pair's distance there
    obs_center: np.ndarray  # (O, 2)
    obs_radius: np.ndarray  # (O,) radius grown by the scenario's tracking margin
    energy: EnergyRateLimits | None  # the energy-rate band, None without one
    du: np.ndarray  # (3,) control scale: the larger control bound of each component
    state_lo: np.ndarray  # (6,) state bounds at nodes 1..K (course unbounded); (N, K, 6) with a
    # speed band per UAV and node (limits.speed_headroom_ramp)
    state_hi: np.ndarray
    course_turns: np.ndarray  # (N,) multiple of 2 pi each terminal course is held at

    @property
    def K1(self) -> int:
        return self.K + 1

    @property
    def n_obs(self) -> int:
        return len(self.obs_radius)

    @property
    def terminal_targets(self) -> np.ndarray:
        """Terminal (h, V, chi, gamma) of each UAV (N, 4), chi at its multiple of 2 pi."""
        s = self.scenario
        out = np.zeros((self.N, 4))
        for i, j in enumerate(self.points):
            out[i] = (s.final.altitude + s.formation.offsets[j, 2], s.final.speed,
                      s.final.course + 2.0 * np.pi * self.course_turns[i], s.final.flight_path_angle)
        return out


def problem_data(scenario: Scenario, points: tuple[int, ...],
                 course_turns: np.ndarray | None = None) -> ProblemData:
    """The arrays of P5 for `scenario` with UAV i going to point `points[i]`."""
    s = scenario
    points = tuple(points)
    n = s.n
    pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n)],
                     dtype=np.int64).reshape(-1, 2)
    sep = required_separation(s, points)
    offs = np.asarray(s.formation.offsets, dtype=float)[list(points)]  # (N, 3)
    end_rel = offs[pairs[:, 0]] - offs[pairs[:, 1]]
    end_dist = np.linalg.norm(end_rel, axis=-1)
    lim = s.limits
    lo_v, hi_v = lim.planning_speed
    state_lo = np.array([lim.x[0], lim.y[0], lim.altitude[0], lo_v, -np.inf, lim.flight_path_angle[0]])
    state_hi = np.array([lim.x[1], lim.y[1], lim.altitude[1], hi_v, np.inf, lim.flight_path_angle[1]])
    t = np.linspace(0.0, s.rendezvous_time, s.intervals + 1)
    if lim.speed_headroom_ramp > 0.0:  # the speed band of each UAV at each node 1..K
        v_lo, v_hi = lim.planning_speed_band(np.array([u.state[3] for u in s.uavs]), t[1:])
        state_lo = np.broadcast_to(state_lo, (n, s.intervals, 6)).copy()
        state_hi = np.broadcast_to(state_hi, (n, s.intervals, 6)).copy()
        state_lo[..., 3], state_hi[..., 3] = v_lo, v_hi
    return ProblemData(
        scenario=s, points=points, N=n, K=s.intervals, h=s.step,
        t=t,
        wind=np.array(s.wind, dtype=float) if any(s.wind) else None,
        s0=np.array([u.state for u in s.uavs]),
        pairs=pairs, pair_need=sep[pairs[:, 0], pairs[:, 1]],
        pair_end_dir=end_rel / np.maximum(end_dist, 1e-9)[:, None], pair_end_dist=end_dist,
        obs_center=np.array([o.center for o in s.obstacles], dtype=float).reshape(-1, 2),
        # every obstacle grows by the scenario's tracking margin
        obs_radius=np.array([o.radius for o in s.obstacles], dtype=float) + lim.obstacle_margin,
        energy=lim.energy_rate,
        du=np.maximum(np.abs(lim.u_min), np.abs(lim.u_max)),
        state_lo=state_lo, state_hi=state_hi,
        course_turns=(np.zeros(n) if course_turns is None else np.asarray(course_turns, dtype=float)),
    )
