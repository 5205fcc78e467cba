"""Plan integrity: a plan file re-checked against its own scenario before anything leaves the
machine (export, upload, fly).

A plan.json is a file: it can be edited, damaged or made for another fleet. `plan_faults(plan)`
trusts nothing in it but the scenario and the controls: the dynamics are re-integrated on the
fine grid from the scenario's initial states with the planned controls, and what that flight
does is checked against every constraint the planner promised (separation with its planning
margin, obstacle clearance with its margin, the formation at the rendezvous time inside the zone,
state, control and energy-rate bounds), and so are the plan's own nodes (they must follow from the
controls) and the assignment (one trajectory per UAV, each rendezvous point once). Each fault names
the UAV, the time and the constraint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from rendezvous.planner.fine_check import BOUND_TOLERANCE, ENERGY_TOLERANCE, fine_check
from rendezvous.planner.plan_io import Plan, limit_violations
from rendezvous.planner.separation import required_separation

NODE_TOLERANCE = 2.0  # m: planned nodes against the re-integrated flight (the planner's own check)
NODE_SPEED_TOLERANCE = 0.2  # m/s
NODE_ANGLE_TOLERANCE = 0.5  # deg
FORMATION_TOLERANCE = 3.0  # m at the rendezvous time
TOLERANCE = 0.05  # m on separation, clearance and the zone
START_TOLERANCE = {"position": 1.0, "speed": 0.1, "angle": math.radians(0.5)}


@dataclass(frozen=True)
class Fault:
    """One broken promise of a plan."""

    constraint: str  # "start", "dynamics", "separation", "obstacle", "formation", "zone", "bounds",
    # "energy_rate", "assignment", "time_grid"
    message: str  # names the UAV(s), the time and the figures
    uav: int | None = None
    t: float | None = None

    def __str__(self) -> str:
        return self.message


def plan_faults(plan: Plan) -> list[Fault]:
    """Every fault of `plan` against its scenario, most basic first (empty: the plan is sound)."""
    s = plan.scenario
    faults = _structure_faults(plan)
    if faults:
        return faults  # nothing below can be computed on a plan of the wrong shape
    order = [s.uav_index(tr.id) for tr in plan.trajectories]
    trs = [plan.trajectories[order.index(i)] for i in range(s.n)]  # scenario order
    faults += _start_faults(plan, trs)
    faults += [Fault("bounds", v) for v in limit_violations(plan)]
    states = np.array([tr.states for tr in trs])
    controls = np.array([tr.controls for tr in trs])
    # integrate from the scenario's initial states: the plan's own first node is not trusted
    states0 = states.copy()
    states0[:, 0] = np.array([u.state for u in s.uavs])
    points = tuple(tr.point - 1 for tr in trs)
    fc = fine_check(s, points, states0, controls)
    t, x = fc.t, fc.states
    node_idx = np.searchsorted(t, trs[0].t - 1e-9)
    dx = x[:, node_idx] - states  # (N, K+1, 6)
    dx[..., 4] = np.remainder(dx[..., 4] + math.pi, 2 * math.pi) - math.pi
    off = np.linalg.norm(dx[..., :3], axis=-1)
    for what, value, unit, limit in (("position", off, "m", NODE_TOLERANCE),
                                     ("speed", np.abs(dx[..., 3]), "m/s", NODE_SPEED_TOLERANCE),
                                     ("course", np.degrees(np.abs(dx[..., 4])), "deg", NODE_ANGLE_TOLERANCE),
                                     ("flight-path angle", np.degrees(np.abs(dx[..., 5])), "deg",
                                      NODE_ANGLE_TOLERANCE)):
        i, k = np.unravel_index(np.argmax(value), value.shape)
        if value[i, k] > limit:
            when = float(t[node_idx[k]])
            faults.append(Fault("dynamics", f"UAV {trs[i].id}: the planned states do not follow from the "
                                            f"planned controls: {what} {value[i, k]:.1f} {unit} off at "
                                            f"t = {when:.1f} s", trs[i].id, when))
            break
    faults += _flight_faults(plan, trs, points, t, x, fc)
    return faults


def _structure_faults(plan: Plan) -> list[Fault]:
    s = plan.scenario
    ids = [tr.id for tr in plan.trajectories]
    if sorted(ids) != sorted(u.id for u in s.uavs):
        return [Fault("assignment", f"expected one trajectory per UAV of the scenario "
                                    f"{sorted(u.id for u in s.uavs)}, got UAVs {ids}")]
    points = sorted(tr.point for tr in plan.trajectories)
    if points != list(range(1, s.n + 1)):
        return [Fault("assignment", f"each rendezvous point 1..{s.n} must be given once, got {points}")]
    want = np.linspace(0.0, s.rendezvous_time, s.intervals + 1)
    for tr in plan.trajectories:
        if tr.t.shape != want.shape or tr.states.shape != (len(want), 6) \
                or tr.controls.shape != (len(want), 3) or np.max(np.abs(tr.t - want)) > 1e-6:
            return [Fault("time_grid", f"UAV {tr.id}: expected {len(want)} nodes from 0 to "
                                       f"{s.rendezvous_time:g} s (intervals = {s.intervals})", tr.id)]
        if not (np.all(np.isfinite(tr.states)) and np.all(np.isfinite(tr.controls))):
            return [Fault("time_grid", f"UAV {tr.id}: the trajectory holds non-finite numbers", tr.id)]
    return []


def start_offset(s0: np.ndarray, want: np.ndarray) -> float | None:
    """The distance (m) between a trajectory's first state `s0` and the UAV's initial state `want`
    when they differ by more than `START_TOLERANCE` in position, speed, course or flight-path
    angle; None when they agree."""
    dist = float(np.linalg.norm(s0[:3] - want[:3]))
    dchi = abs(math.remainder(s0[4] - want[4], 2 * math.pi))
    if (dist > START_TOLERANCE["position"] or abs(s0[3] - want[3]) > START_TOLERANCE["speed"]
            or dchi > START_TOLERANCE["angle"] or abs(s0[5] - want[5]) > START_TOLERANCE["angle"]):
        return dist
    return None


def _start_faults(plan: Plan, trs: list) -> list[Fault]:
    out = []
    for u, tr in zip(plan.scenario.uavs, trs, strict=True):
        s0, want = tr.states[0], u.state
        dist = start_offset(s0, want)
        if dist is not None:
            out.append(Fault("start", f"UAV {u.id}: the trajectory starts {dist:.1f} m from the UAV's "
                                      f"initial state in the scenario (speed {s0[3]:.2f} vs {want[3]:.2f} "
                                      f"m/s, course {math.degrees(s0[4]):.1f} vs "
                                      f"{math.degrees(want[4]):.1f} deg) at t = 0 s", u.id, 0.0))
    return out


def _flight_faults(plan: Plan, trs: list, points: tuple[int, ...], t: np.ndarray, x: np.ndarray,
                   fc: object) -> list[Fault]:
    s = plan.scenario
    ids = [tr.id for tr in trs]
    out = []
    if s.n >= 2:
        ii, jj = np.triu_indices(s.n, 1)
        d = np.linalg.norm(x[ii, :, :3] - x[jj, :, :3], axis=-1)
        need = required_separation(s, points)[ii, jj]
        short = need[:, None] - d
        p, m = np.unravel_index(np.argmax(short), short.shape)
        if short[p, m] > TOLERANCE:
            out.append(Fault("separation", f"UAVs {ids[ii[p]]} and {ids[jj[p]]} are {d[p, m]:.1f} m apart "
                                           f"at t = {t[m]:.1f} s; the plan keeps {need[p]:.1f} m "
                                           f"(separation {s.separation:g} m + margin)",
                            ids[ii[p]], float(t[m])))
    margin = s.limits.obstacle_margin
    for o, ob in enumerate(s.obstacles):
        clr = np.linalg.norm(x[:, :, :2] - np.array(ob.center), axis=-1) - ob.radius
        i, m = np.unravel_index(np.argmin(clr), clr.shape)
        if clr[i, m] < margin - TOLERANCE:
            where = f"{-clr[i, m]:.1f} m inside" if clr[i, m] < 0 else f"{clr[i, m]:.1f} m from the edge of"
            out.append(Fault("obstacle", f"UAV {ids[i]} flies {where} obstacle {o + 1} at t = {t[m]:.1f} s "
                                         f"(margin {margin:g} m)", ids[i], float(t[m])))
    offs = s.formation.offsets[list(points)]
    end = x[:, -1, :3]
    ref = np.mean(end[:, :2] - offs[:, :2], axis=0)
    err = np.linalg.norm(end - np.column_stack([ref + offs[:, :2], s.final.altitude + offs[:, 2]]), axis=-1)
    i = int(np.argmax(err))
    if err[i] > FORMATION_TOLERANCE:
        out.append(Fault("formation", f"UAV {ids[i]} is {err[i]:.1f} m from its place in the formation "
                                      f"(point {points[i] + 1}) at t = {t[-1]:.1f} s", ids[i], float(t[-1])))
    zone = float(np.max(np.linalg.norm(ref + s.formation.offsets[:, :2] - np.array(s.zone.center), axis=-1))
                 - s.zone.radius)
    if zone > TOLERANCE:
        out.append(Fault("zone", f"the formation ends {zone:.1f} m outside the rendezvous zone at "
                                 f"t = {t[-1]:.1f} s", None, float(t[-1])))
    lim = s.limits
    for key, col, (lo, hi) in (("altitude", 2, lim.altitude),
                               ("speed", 3, lim.planning_speed_band(x[:, 0, 3], t)),
                               ("flight_path_angle", 5, lim.flight_path_angle)):
        lo, hi = np.broadcast_to(lo, x.shape[:2]), np.broadcast_to(hi, x.shape[:2])
        over = np.maximum(lo - x[..., col], x[..., col] - hi)
        i, m = np.unravel_index(np.argmax(over), over.shape)
        if over[i, m] > BOUND_TOLERANCE[key]:
            out.append(Fault("bounds", f"UAV {ids[i]}: {key} {x[i, m, col]:.4g} is outside "
                                       f"[{lo[i, m]:.4g}, {hi[i, m]:.4g}] at t = {t[m]:.1f} s", ids[i],
                             float(t[m])))
    e = getattr(fc, "energy_over", None)
    if e is not None:
        i, m = np.unravel_index(np.argmax(e), e.shape)
        if e[i, m] > ENERGY_TOLERANCE:
            out.append(Fault("energy_rate", f"UAV {ids[i]}: energy rate {e[i, m]:.3f} m/s^2 outside "
                                            f"limits.energy_rate at t = {t[m]:.1f} s", ids[i], float(t[m])))
    return out
