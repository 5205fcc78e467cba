"""The NLP baseline of the trajectory benchmark: problem P5 solved in one piece by CasADi + IPOPT.

This is the paper's own comparison (a typical NLP method on the same transcription and initial
guess as our SCP): states s = (x, y, h, V, chi, gamma) and controls u = (u1, u2, u3) at the K + 1
nodes of every UAV, the trapezoidal rule (17) on the dynamics (6), the initial states (18), control
and state bounds (19)-(20), obstacles (21) and 3D separation (22) on squared distances, the
formation terminal equalities (23) with the formation's location (X, Y) free, the zone (24), and,
beyond the paper's P5, what the scenario states and our planner keeps too: the planned wind in
the position dynamics, the obstacles grown by the tracking margin, each pair's planned
separation (`rendezvous.planner.separation.required_separation`), and the energy-rate limits
g sin(gamma) + u1 within the scenario's table at |u2| (bilinear, held outside the grid) at every
node; and the objective sum_i sum_k sqrt(||u_i(k)||^2 + eps) h (the paper's L2 norm smoothed, eps = 1e-4) or
the energy sum ||u||^2 h. The terminal course is held at the multiple of 2 pi the guess ends at.

The NLP is built once as a CasADi SX graph (exact sparse Jacobian and Hessian) in scaled variables
and handed to IPOPT with MUMPS. The result is checked independently in numpy: the trapezoidal
defects and every constraint of P5 in physical units. CasADi is the optional `bench` extra
(`pip install rendezvous[bench]`) and is imported inside `solve_nlp`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from rendezvous.planner.assignment import Assignment
from rendezvous.planner.dynamics import G
from rendezvous.planner.plan_io import Trajectory
from rendezvous.planner.scenario import Scenario
from rendezvous.planner.separation import required_separation

from rendezvous.infra.errors import InputError
from rendezvous.infra.progress import Progress

OBJECTIVES = ("l2", "energy")
SMOOTHING = 1e-4  # (m/s^2)^2 added under the square root of ||u||^2
POSITION_SCALE = 1000.0  # m: metres are solved as kilometres
STATE_SCALE = np.array([POSITION_SCALE, POSITION_SCALE, 100.0, 10.0, 1.0, 0.1])
STATE_NAMES = ("x", "y", "h", "V", "chi", "gamma")


@dataclass
class NLPResult:
    """What IPOPT returned for P5 and how well the returned point satisfies P5."""

    status: str  # IPOPT's return status, e.g. "Solve_Succeeded", "Maximum_Iterations_Exceeded"
    success: bool
    objective: float  # the chosen objective unsmoothed: sum ||u|| h (l2) or sum ||u||^2 h (energy)
    solve_time_s: float  # IPOPT's wall time (the NLP construction is build_time_s)
    iterations: int
    trajectories: list[Trajectory]  # same format as the initial guess
    max_defect: float  # largest |trapezoidal defect| of Eq. (17) over all states (m, m/s, rad)
    max_violation: float  # largest violation of (18)-(24) in physical units (m, m/s, rad, m/s^2)
    objective_kind: str = "l2"
    l2_cost: float = math.nan  # sum ||u|| h whatever the objective, comparable with the SCP's
    smoothed_objective: float = math.nan  # the value IPOPT minimized
    build_time_s: float = 0.0
    formation_reference: tuple[float, float] = (math.nan, math.nan)  # (X, Y): where point 1 ends
    defects: dict[str, float] = field(default_factory=dict)  # per state, max |defect|
    violations: dict[str, float] = field(default_factory=dict)  # per constraint group, max violation
    n_variables: int = 0
    n_constraints: int = 0

    @property
    def total_time_s(self) -> float:
        return self.build_time_s + self.solve_time_s

    def summary(self) -> dict[str, Any]:
        """The figures a benchmark table wants, as plain JSON values."""
        return {"status": self.status, "success": self.success, "objective_kind": self.objective_kind,
                "objective": self.objective, "l2_cost": self.l2_cost,
                "smoothed_objective": self.smoothed_objective, "iterations": self.iterations,
                "solve_time_s": self.solve_time_s, "build_time_s": self.build_time_s,
                "max_defect": self.max_defect, "max_violation": self.max_violation,
                "defects": self.defects, "violations": self.violations,
                "n_variables": self.n_variables, "n_constraints": self.n_constraints}


# ------------------------------------------------------------------------------------------------
# problem data in numpy (shared by the builder and the independent check)


@dataclass(frozen=True)
class _Data:
    n: int
    k: int
    h: float
    s0: np.ndarray  # (N, 6) initial states
    s_final: np.ndarray  # (N, 6) terminal states; columns 0, 1 are the offsets dx_j, dy_j
    offsets: np.ndarray  # (N, 2) dx, dy of every formation point (relative to point 1)
    u_lo: np.ndarray
    u_hi: np.ndarray
    s_lo: np.ndarray  # (6,) state bounds, +-inf where none
    s_hi: np.ndarray
    u_scale: np.ndarray
    obstacles: np.ndarray  # (M, 3) x, y, r
    separation: np.ndarray  # (N, N) planned separation of each pair (as the planner's)
    zone: tuple[float, float, float]  # cx, cy, r
    wind: np.ndarray  # (2,) north, east m/s
    energy: Any  # the scenario's EnergyRateLimits, or None


def _data(scenario: Scenario, assignment: Assignment, guess: list[Trajectory]) -> _Data:
    n, k = scenario.n, scenario.intervals
    if len(assignment.points) != n:
        raise InputError(None, "assignment", f"expected {n} points (one per UAV), got "
                                             f"{len(assignment.points)}")
    if len(guess) != n:
        raise InputError(None, "guess", f"expected {n} trajectories (one per UAV), got {len(guess)}")
    for i, (tr, u, j) in enumerate(zip(guess, scenario.uavs, assignment.points, strict=True)):
        if tr.states.shape != (k + 1, 6) or tr.controls.shape != (k + 1, 3):
            raise InputError(None, f"guess[{i}]", f"expected states ({k + 1}, 6) and controls "
                                                  f"({k + 1}, 3), got {tr.states.shape} and "
                                                  f"{tr.controls.shape}")
        if tr.id != u.id or tr.point != j + 1:
            raise InputError(None, f"guess[{i}]", f"expected UAV {u.id} to point {j + 1}, got UAV "
                                                  f"{tr.id} to point {tr.point}")
        if not (np.all(np.isfinite(tr.states)) and np.all(np.isfinite(tr.controls))):
            raise InputError(None, f"guess[{i}]", "expected finite states and controls")
    lim = scenario.limits
    offs = scenario.formation.offsets
    fin = scenario.final
    s_final = np.zeros((n, 6))
    for i, j in enumerate(assignment.points):
        chi_end = float(guess[i].states[-1, 4])
        turns = round((chi_end - fin.course) / (2.0 * math.pi))
        s_final[i] = [offs[j, 0], offs[j, 1], fin.altitude + offs[j, 2], fin.speed,
                      fin.course + 2.0 * math.pi * turns, fin.flight_path_angle]
    v_lo, v_hi = lim.planning_speed
    s_lo = np.array([lim.x[0], lim.y[0], lim.altitude[0], v_lo, -np.inf, lim.flight_path_angle[0]])
    s_hi = np.array([lim.x[1], lim.y[1], lim.altitude[1], v_hi, np.inf, lim.flight_path_angle[1]])
    u_lo, u_hi = lim.u_min, lim.u_max
    obstacles = np.array([[o.center[0], o.center[1], o.radius + lim.obstacle_margin]
                          for o in scenario.obstacles], dtype=float).reshape(-1, 3)
    return _Data(n=n, k=k, h=scenario.step, s0=np.array([u.state for u in scenario.uavs]),
                 s_final=s_final, offsets=offs[:, :2].copy(), u_lo=u_lo, u_hi=u_hi, s_lo=s_lo,
                 s_hi=s_hi, u_scale=np.maximum(np.abs(u_lo), np.abs(u_hi)), obstacles=obstacles,
                 separation=required_separation(scenario, tuple(assignment.points)),
                 zone=(scenario.zone.center[0], scenario.zone.center[1], scenario.zone.radius),
                 wind=np.asarray(scenario.wind, dtype=float), energy=lim.energy_rate)


def dynamics(s: np.ndarray, u: np.ndarray, wind: np.ndarray | None = None) -> np.ndarray:
    """Eq. (6) for states (..., 6) and controls (..., 3), numpy: x north, y east, chi from north;
    `wind` (north, east m/s) adds to the position rates."""
    v, chi, gam = s[..., 3], s[..., 4], s[..., 5]
    w = np.zeros(2) if wind is None else np.asarray(wind, dtype=float)
    return np.stack([v * np.cos(gam) * np.cos(chi) + w[0], v * np.cos(gam) * np.sin(chi) + w[1],
                     v * np.sin(gam), u[..., 0], u[..., 1] / (v * np.cos(gam)), u[..., 2] / v], axis=-1)


def trapezoidal_defects(states: np.ndarray, controls: np.ndarray, h: float,
                        wind: np.ndarray | None = None) -> np.ndarray:
    """Eq. (17) residuals s(k) - s(k-1) - h/2 (f(k) + f(k-1)), shape (K, 6)."""
    f = dynamics(states, controls, wind)
    return states[1:] - states[:-1] - 0.5 * h * (f[1:] + f[:-1])


def objective_value(controls: list[np.ndarray], h: float, kind: str = "l2", eps: float = 0.0) -> float:
    """sum_i sum_k sqrt(||u_i(k)||^2 + eps) h (l2) or sum ||u||^2 h (energy)."""
    sq = [np.sum(u * u, axis=1) for u in controls]
    if kind == "energy":
        return float(sum(q.sum() for q in sq) * h)
    return float(sum(np.sqrt(q + eps).sum() for q in sq) * h)


def check(scenario: Scenario, assignment: Assignment, trajectories: list[Trajectory],
          reference: tuple[float, float], guess: list[Trajectory] | None = None
          ) -> tuple[dict[str, float], dict[str, float]]:
    """Per-state max |defect| of (17) and per-group max violation of (18)-(24), physical units.

    `reference` is the formation location (X, Y) of point 1; `guess` fixes the terminal course's
    multiple of 2 pi (the trajectories themselves when omitted).
    """
    d = _data(scenario, assignment, guess if guess is not None else trajectories)
    S = np.array([tr.states for tr in trajectories])  # (N, K+1, 6)
    U = np.array([tr.controls for tr in trajectories])
    defect = np.abs(np.array([trapezoidal_defects(S[i], U[i], d.h, d.wind) for i in range(d.n)]))
    defects = {name: float(defect[..., c].max()) for c, name in enumerate(STATE_NAMES)}

    def worst(v: np.ndarray) -> float:
        return float(max(0.0, np.max(v))) if v.size else 0.0

    X, Y = reference
    term = S[:, -1].copy()
    target = d.s_final.copy()
    target[:, 0] += X
    target[:, 1] += Y
    with np.errstate(invalid="ignore"):
        viol = {
            "initial": worst(np.abs(S[:, 0] - d.s0)),
            "controls": worst(np.maximum(d.u_lo - U, U - d.u_hi)),
            "states": worst(np.maximum(d.s_lo - S, S - d.s_hi)),
            "terminal": worst(np.abs(term - target)),
        }
    cx, cy, rz = d.zone
    pts = d.offsets + np.array([X, Y])
    viol["zone"] = worst(np.hypot(pts[:, 0] - cx, pts[:, 1] - cy) - rz)
    if len(d.obstacles):
        dist = np.hypot(S[:, :, None, 0] - d.obstacles[:, 0], S[:, :, None, 1] - d.obstacles[:, 1])
        viol["obstacles"] = worst(d.obstacles[:, 2] - dist)
    else:
        viol["obstacles"] = 0.0
    if d.n >= 2:
        ii, jj = np.triu_indices(d.n, 1)
        sep = np.linalg.norm(S[ii, :, :3] - S[jj, :, :3], axis=-1)
        viol["separation"] = worst(d.separation[ii, jj][:, None] - sep)
    else:
        viol["separation"] = 0.0
    if d.energy is not None:
        e = G * np.sin(S[..., 5]) + U[..., 0]
        emin, emax = d.energy.bounds(S[..., 3], np.abs(U[..., 1]))
        viol["energy_rate"] = worst(np.maximum(e - emax, emin - e))
    return defects, viol


# ------------------------------------------------------------------------------------------------
# the NLP


def _import_casadi() -> Any:
    try:
        import casadi
    except ImportError:
        raise InputError(None, "casadi", "the NLP baseline needs CasADi, which is not installed: "
                                         "pip install rendezvous[bench]") from None
    return casadi


def _build(ca: Any, d: _Data, kind: str) -> tuple[dict[str, Any], np.ndarray, np.ndarray,
                                                  np.ndarray, np.ndarray]:
    """The NLP {x, f, g} in scaled variables and the constraint bounds lbg, ubg, with the slices."""
    n, k, h = d.n, d.k, d.h
    ss = ca.DM(STATE_SCALE)
    us = ca.DM(d.u_scale)
    zs = [ca.SX.sym(f"s{i}", 6, k + 1) for i in range(n)]
    zu = [ca.SX.sym(f"u{i}", 3, k + 1) for i in range(n)]
    zr = ca.SX.sym("ref", 2)  # formation location (X, Y) in km
    S = [ca.repmat(ss, 1, k + 1) * z for z in zs]  # physical
    U = [ca.repmat(us, 1, k + 1) * z for z in zu]
    ref = POSITION_SCALE * zr
    g: list[Any] = []
    lbg: list[np.ndarray] = []
    ubg: list[np.ndarray] = []

    def add(expr: Any, lo: float, hi: float) -> None:
        expr = ca.vec(expr)
        g.append(expr)
        lbg.append(np.full(expr.numel(), lo))
        ubg.append(np.full(expr.numel(), hi))

    cost = 0
    for i in range(n):
        s, u = S[i], U[i]
        v, chi, gam = s[3, :], s[4, :], s[5, :]
        vc = v * ca.cos(gam)
        f = ca.vertcat(vc * ca.cos(chi) + float(d.wind[0]), vc * ca.sin(chi) + float(d.wind[1]),
                       v * ca.sin(gam), u[0, :], u[1, :] / vc, u[2, :] / v)
        defect = s[:, 1:] - s[:, :-1] - 0.5 * h * (f[:, 1:] + f[:, :-1])
        add(defect / ca.repmat(ss, 1, k), 0.0, 0.0)  # (17), scaled per state
        # (23): terminal position on the free formation; h, V, chi, gamma are fixed by bounds
        add((s[0:2, k] - ref - ca.DM(d.s_final[i, :2])) / POSITION_SCALE, 0.0, 0.0)
        for ox, oy, r in d.obstacles:  # (21) on squared distances, node 0 is fixed
            dx, dy = s[0, 1:] - ox, s[1, 1:] - oy
            add((dx * dx + dy * dy - r * r) / POSITION_SCALE ** 2, 0.0, np.inf)
        if d.energy is not None:  # the energy-rate limits at every node
            e = G * ca.sin(gam) + u[0, :]
            lat = ca.sqrt(u[1, :] * u[1, :] + 1e-6)
            add(e - _table(ca, d.energy.speed, d.energy.lateral, d.energy.maximum, v, lat), -np.inf, 0.0)
            add(e - _table(ca, d.energy.speed, d.energy.lateral, d.energy.minimum, v, lat), 0.0, np.inf)
        sq = ca.sum1(u * u)
        cost += ca.sum2(sq if kind == "energy" else ca.sqrt(sq + SMOOTHING)) * h
    for i in range(n):  # (22) in 3D between every pair at every free node
        for j in range(i + 1, n):
            dp = S[i][0:3, 1:] - S[j][0:3, 1:]
            add(ca.sum1(dp * dp) / POSITION_SCALE ** 2, (d.separation[i, j] / POSITION_SCALE) ** 2, np.inf)
    cx, cy, rz = d.zone
    for dx, dy in d.offsets:  # (24) for every formation point
        px, py = ref[0] + dx - cx, ref[1] + dy - cy
        add((px * px + py * py) / POSITION_SCALE ** 2, -np.inf, (rz / POSITION_SCALE) ** 2)
    x = ca.vertcat(*[ca.vec(z) for z in zs], *[ca.vec(z) for z in zu], zr)
    # variable bounds (scaled): (18) initial states, (20) state bounds, fixed terminal h V chi gamma,
    # (19) control bounds
    lbs = np.repeat((d.s_lo / STATE_SCALE)[None, :], k + 1, axis=0)
    ubs = np.repeat((d.s_hi / STATE_SCALE)[None, :], k + 1, axis=0)
    lbx_s, ubx_s = [], []
    for i in range(n):
        lo, hi = lbs.copy(), ubs.copy()
        lo[0] = hi[0] = d.s0[i] / STATE_SCALE
        lo[k, 2:] = hi[k, 2:] = d.s_final[i, 2:] / STATE_SCALE[2:]
        lbx_s.append(lo.ravel())  # column-major vec of a (6, K+1) matrix = node by node
        ubx_s.append(hi.ravel())
    lbu = np.tile(d.u_lo / d.u_scale, (k + 1) * n)
    ubu = np.tile(d.u_hi / d.u_scale, (k + 1) * n)
    lbx = np.concatenate([*lbx_s, lbu, [-np.inf, -np.inf]])
    ubx = np.concatenate([*ubx_s, ubu, [np.inf, np.inf]])
    nlp = {"x": x, "f": cost, "g": ca.vertcat(*g)}
    return nlp, lbx, ubx, np.concatenate(lbg), np.concatenate(ubg)


def _hats(ca: Any, grid: tuple[float, ...], x: Any) -> list[Any]:
    """The weights of linear interpolation on `grid` at x (tent functions summing to 1, the end
    ones 1 beyond the grid: held constant outside)."""
    m = len(grid)
    if m == 1:
        return [1]
    out = []
    for j in range(m):
        left = (x - grid[j - 1]) / (grid[j] - grid[j - 1]) if j > 0 else None
        right = (grid[j + 1] - x) / (grid[j + 1] - grid[j]) if j < m - 1 else None
        if left is None:
            out.append(ca.fmin(1, ca.fmax(0, right)))
        elif right is None:
            out.append(ca.fmin(1, ca.fmax(0, left)))
        else:
            out.append(ca.fmax(0, ca.fmin(left, right)))
    return out


def _table(ca: Any, speed: tuple[float, ...], lateral: tuple[float, ...], table: np.ndarray,
           v: Any, lat: Any) -> Any:
    """`EnergyRateLimits`' bilinear table (rows |lateral|, columns speed) as a CasADi expression."""
    hv, hl = _hats(ca, speed, v), _hats(ca, lateral, lat)
    return sum(float(table[i, j]) * hl[i] * hv[j] for i in range(len(lateral)) for j in range(len(speed)))


def _initial_point(d: _Data, guess: list[Trajectory], lbx: np.ndarray, ubx: np.ndarray) -> np.ndarray:
    zs = [(tr.states / STATE_SCALE).ravel() for tr in guess]
    zu = [(tr.controls / d.u_scale).ravel() for tr in guess]
    ref = np.mean([tr.states[-1, :2] - d.s_final[i, :2] for i, tr in enumerate(guess)], axis=0)
    x0 = np.concatenate([*zs, *zu, ref / POSITION_SCALE])
    return np.clip(x0, lbx, ubx)


def _unpack(d: _Data, xopt: np.ndarray, guess: list[Trajectory]
            ) -> tuple[list[Trajectory], tuple[float, float]]:
    n, k1 = d.n, d.k + 1
    ns = 6 * k1
    out = []
    for i, tr in enumerate(guess):
        states = xopt[i * ns:(i + 1) * ns].reshape(k1, 6) * STATE_SCALE
        base = n * ns + i * 3 * k1
        controls = xopt[base:base + 3 * k1].reshape(k1, 3) * d.u_scale
        out.append(Trajectory(id=tr.id, point=tr.point, t=np.array(tr.t, dtype=float).copy(),
                              states=states, controls=controls))
    ref = xopt[-2:] * POSITION_SCALE
    return out, (float(ref[0]), float(ref[1]))


def _progress_callback(ca: Any, nx: int, ng: int, progress: Progress) -> Any:
    """An IPOPT iteration callback that reports the iteration and objective on `progress`."""

    class _Report(ca.Callback):
        def __init__(self) -> None:
            ca.Callback.__init__(self)
            self.count = 0
            self.construct("nlp_progress", {})

        def get_n_in(self) -> int:
            return ca.nlpsol_n_out()

        def get_n_out(self) -> int:
            return 1

        def get_name_in(self, i: int) -> str:
            return ca.nlpsol_out(i)

        def get_name_out(self, i: int) -> str:
            return "ret"

        def get_sparsity_in(self, i: int) -> Any:
            name = ca.nlpsol_out(i)
            if name == "f":
                return ca.Sparsity.scalar()
            if name in ("x", "lam_x"):
                return ca.Sparsity.dense(nx)
            if name in ("g", "lam_g"):
                return ca.Sparsity.dense(ng)
            return ca.Sparsity(0, 0)

        def eval(self, arg: list[Any]) -> list[Any]:
            self.count += 1
            progress.update(f"IPOPT iteration {self.count}, objective {float(arg[1]):.2f}")
            return [0]

    return _Report()


def solve_nlp(scenario: Scenario, assignment: Assignment, guess: list[Trajectory],
              objective: str = "l2", max_iter: int = 3000, tol: float = 1e-6, verbose: bool = False,
              progress: Progress | None = None, ipopt_options: dict[str, Any] | None = None
              ) -> NLPResult:
    """Solve P5 for `scenario` with `assignment` as one NLP (IPOPT, MUMPS) from `guess`.

    `guess` is `rendezvous.planner.guess.initial_guess(scenario, assignment, kind)`. `progress`, when given,
    shows the IPOPT iteration count while it runs; `ipopt_options` adds or overrides IPOPT options
    (without the "ipopt." prefix, e.g. {"mumps_pivot_order": 5}). Raises `InputError` when CasADi
    is missing or the arguments are inconsistent.
    """
    if objective not in OBJECTIVES:
        raise InputError(None, "--objective", f"expected one of {', '.join(OBJECTIVES)}, got "
                                              f"{objective!r}")
    if max_iter < 1 or not tol > 0.0:
        raise InputError(None, "max_iter/tol", f"expected max_iter >= 1 and tol > 0, got {max_iter} "
                                               f"and {tol}")
    d = _data(scenario, assignment, guess)
    ca = _import_casadi()
    t0 = time.perf_counter()
    nlp, lbx, ubx, lbg, ubg = _build(ca, d, objective)
    opts: dict[str, Any] = {
        "ipopt.linear_solver": "mumps", "ipopt.max_iter": int(max_iter), "ipopt.tol": float(tol),
        "ipopt.print_level": 5 if verbose else 0, "ipopt.sb": "yes", "print_time": bool(verbose),
    }
    for key, value in (ipopt_options or {}).items():
        opts[f"ipopt.{key}"] = value
    callback = None
    if progress is not None:
        callback = _progress_callback(ca, int(lbx.size), int(lbg.size), progress)
        opts["iteration_callback"] = callback
    solver = ca.nlpsol("p5", "ipopt", nlp, opts)
    x0 = _initial_point(d, guess, lbx, ubx)
    build = time.perf_counter() - t0
    t1 = time.perf_counter()
    sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    solve = time.perf_counter() - t1
    stats = solver.stats()
    if progress is not None:
        progress.done(f"IPOPT {stats.get('return_status')} after {stats.get('iter_count')} iterations")
    xopt = np.asarray(sol["x"]).ravel()
    trajectories, ref = _unpack(d, xopt, guess)
    defects, violations = check(scenario, assignment, trajectories, ref, guess)
    controls = [tr.controls for tr in trajectories]
    return NLPResult(
        status=str(stats.get("return_status", "unknown")), success=bool(stats.get("success", False)),
        objective=objective_value(controls, d.h, objective), solve_time_s=solve,
        iterations=int(stats.get("iter_count", -1)), trajectories=trajectories,
        max_defect=max(defects.values()), max_violation=max(violations.values()),
        objective_kind=objective, l2_cost=objective_value(controls, d.h, "l2"),
        smoothed_objective=float(sol["f"]), build_time_s=build, formation_reference=ref,
        defects=defects, violations=violations, n_variables=int(lbx.size),
        n_constraints=int(lbg.size))
