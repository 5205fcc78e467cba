"""Planning with its files: the plan with the iteration table on stderr, its summary, plan.json and
plan.png, and the assignment's table and JSON record."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def assignment_table(scenario: Any, assignment: Any) -> str:
    lines = [f"{'UAV':>4} {'point':>5} {'Dubins length (m)':>18} {'word':>5} {'radius (m)':>10}"]
    for i, (u, j) in enumerate(zip(scenario.uavs, assignment.points, strict=True)):
        p = assignment.costs.path(i, j)
        lines.append(f"{u.id:>4} {j + 1:>5} {p.length:>18.1f} {p.word:>5} {p.radius:>10.1f}")
    lines.append(f"total Dubins length {assignment.total_length:.1f} m ({assignment.solver})")
    return "\n".join(lines)


def assignment_json(scenario: Any, assignment: Any, seconds: float) -> dict[str, Any]:
    paths = []
    for i, (u, j) in enumerate(zip(scenario.uavs, assignment.points, strict=True)):
        p = assignment.costs.path(i, j)
        paths.append({"uav": u.id, "point": j + 1, "length": p.length, "word": p.word,
                      "segments": list(p.segments), "radius": p.radius,
                      "start": list(p.start), "goal": list(p.goal)})
    return {
        "format": "rendezvous.assignment/1",
        "scenario": scenario.name,
        "solver": assignment.solver,
        "assignment": assignment.pairs(scenario),
        "total_length": assignment.total_length,
        "cost_matrix": assignment.costs.lengths,
        "uav_ids": [u.id for u in scenario.uavs],
        "paths": paths,
        "time_s": seconds,
    }


def plan_summary(plan: Any) -> str:
    s = plan.scenario
    fc = plan.info.fine_check
    lines = [f"{s.name}: {plan.status}",
             "assignment: " + ", ".join(f"UAV {a['uav']} -> P{a['point']}" for a in plan.assignment),
             f"objective ({plan.info.objective_kind or 'l2'}): {plan.objective:.3f}",
             f"iterations: {len(plan.iterations)}  time: {plan.timing.get('total_s', 0.0):.3f} s "
             f"(assignment {plan.timing.get('assignment_s', 0.0) * 1e3:.1f} ms, "
             f"convex solver {plan.timing.get('solver_s', 0.0):.3f} s)"]
    if fc is not None:
        clr = fc.min_clearance_m
        clr_txt = "no obstacles" if clr is None else f"{clr:.2f} m"
        lines.append(f"on the fine grid ({fc.dt:g} s): min separation "
                     f"{fc.min_separation_m:.2f} m (R = {s.separation:g} m, planned with "
                     f"{s.planning_separation:g} m), min obstacle clearance {clr_txt}, formation "
                     f"error {fc.formation_error_m:.3f} m")
    for d in plan.info.diagnosis or ():
        lines.append(f"  {d}")
    return "\n".join(lines)


def run_plan(scenario: Any, options: Any, quiet: bool = False) -> Any:
    """Plan with the iteration table on stderr; the `plan` verb and `fly` use it."""
    import sys

    from rendezvous.planner.hierarchy import plan
    from rendezvous.planner.scp import TABLE_HEADER, format_row

    state = {"header": False}

    def log(row: dict[str, Any]) -> None:
        if quiet:
            return
        if not state["header"]:
            print(TABLE_HEADER, file=sys.stderr)
            state["header"] = True
        print(format_row(row), file=sys.stderr, flush=True)

    def say(text: str) -> None:
        if not quiet:
            print(text, file=sys.stderr, flush=True)

    return plan(scenario, options, log=log, say=say)


def write_plan_outputs(plan: Any, out: Path) -> None:
    import numpy as np

    from rendezvous.planner.fine_check import fine_check
    from rendezvous.planner.plan_io import save_plan
    from rendezvous.plots.plan import plot_plan

    out.mkdir(parents=True, exist_ok=True)
    save_plan(plan, out / "plan.json")
    check = plan.check
    if check is None:  # a plan read from a file: re-integrate it for the picture
        S = np.array([tr.states for tr in plan.trajectories])
        U = np.array([tr.controls for tr in plan.trajectories])
        check = fine_check(plan.scenario, tuple(tr.point - 1 for tr in plan.trajectories), S, U)
    plot_plan(plan, out / "plan.png", check)
