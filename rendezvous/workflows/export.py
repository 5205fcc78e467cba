"""Exporting a plan: check it, build each UAV's timed mission and write one file per UAV (with an
optional picture) into a folder, all or nothing."""

from __future__ import annotations

import os
import shutil
import uuid
from dataclasses import asdict
from pathlib import Path
from typing import Any

from rendezvous.infra.errors import PlanError
from rendezvous.mav.missions.formats import FORMATS, MissionFile, mission_file_text


def load_exportable_plan(path: str | Path, force: bool = False) -> Any:
    """`load_plan` (a folder means its plan.json) and `check_exportable`, as the verbs need."""
    from rendezvous.planner.plan_io import load_plan

    p = Path(path)
    p = p / "plan.json" if p.is_dir() else p
    plan = load_plan(p)
    check_exportable(plan, force, p)
    return plan


def check_exportable(plan: Any, force: bool = False, source: str | Path | None = None) -> None:
    """Refuse a plan that is not converged (unless `force`) or whose trajectories break the limits."""
    from rendezvous.planner.plan_io import limit_violations

    src = source or "plan"
    if not plan.converged and not force:
        raise PlanError(src, "status", f"the plan is not converged (status {plan.status!r}); "
                                       "use --force to export it anyway")
    bad = limit_violations(plan)
    if bad:
        more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
        raise PlanError(src, "uavs", f"the trajectory breaks the limits: {bad[0]}{more}")


def export_plan(plan: Any, out_dir: str | Path, fmt: str = "qgc", autopilot: str = "ardupilot", *,
                altitude: str = "relative", fence: bool = False, fence_zone: bool = False,
                max_error: float | None = None, force: bool = False, options: Any = None,
                plot: bool = False, source: str | Path | None = None) -> list[Path]:
    """Write one mission file per UAV (`uav{id}.plan` / `.waypoints` / `.mission.json`) into
    `out_dir` and return their paths.

    fmt: "qgc" | "wpl" | "json"; autopilot: "ardupilot" | "px4" | "generic"; altitude: "relative"
    (above home = scenario origin) | "amsl"; fence: obstacles as exclusion circles (.plan and
    .json; WPL has no fence), fence_zone: also the zone as an inclusion circle; max_error: metres of
    cross-track error allowed to drop nodes (None: every node); options: a `MissionOptions` for the
    other knobs; plot: also write `missions.png`; source: the plan's file name for messages. The
    plan must be converged unless `force` and within its limits (`PlanError` otherwise). Files are
    written into a temporary folder and moved into place, so a failure leaves no partial set.
    """
    from dataclasses import replace

    from rendezvous.mav.missions.build import MissionOptions, build_missions

    if fmt not in FORMATS:
        raise ValueError(f"unknown format {fmt!r}; expected one of {tuple(FORMATS)}")
    check_exportable(plan, force, source)
    opts = replace(options or MissionOptions(), autopilot=autopilot, altitude=altitude,
                   max_error=max_error)
    missions = build_missions(plan, opts)
    return write_missions(plan, missions, out_dir, fmt, fence=fence, fence_zone=fence_zone, plot=plot)


def write_missions(plan: Any, missions: dict[int, Any], out_dir: str | Path, fmt: str, *,
                   fence: bool = False, fence_zone: bool = False, plot: bool = False) -> list[Path]:
    """Write already built missions (UAV id -> `TimedMission`) of `plan`, as `export_plan` does."""
    from rendezvous.mav.missions.fence import fence_items

    fence_list = fence_items(plan.scenario, fence_zone) if (fence or fence_zone) else []
    out = Path(out_dir)
    parent = out if out.is_dir() else out.parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = parent / f".export-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()  # mode from the umask, unlike mkdtemp's 0700
    names = []
    try:
        for uav, tm in missions.items():
            mf = MissionFile(items=tm.items, home=tm.home, autopilot=tm.autopilot, fence=fence_list,
                             planned=[asdict(w) for w in tm.planned],
                             metadata={**tm.metadata(), "scenario": plan.scenario.name,
                                       "status": plan.status})
            name = f"uav{uav}{FORMATS[fmt]}"
            (tmp / name).write_text(mission_file_text(mf, fmt, plan.scenario.final.speed),
                                    encoding="utf-8")
            names.append(name)
        if plot:
            from rendezvous.plots.mission import plot_missions

            plot_missions(plan, missions, tmp / "missions.png")
            names.append("missions.png")
        if not out.exists():
            os.replace(tmp, out)
        else:
            for name in names:
                os.replace(tmp / name, out / name)
            tmp.rmdir()
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return [out / n for n in names]
