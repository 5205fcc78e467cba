"""Exporting a plan: check it, build each UAV's timed mission and write one file per UAV (with an
optional picture) into a folder, all or nothing, with a manifest of what was written
(`.rendezvous-export.json`) so that a later export removes only its own stale files."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import uuid
from dataclasses import asdict
from pathlib import Path
from typing import Any

from rendezvous.infra.errors import PlanError
from rendezvous.infra.output import OutputError, check_output_dir
from rendezvous.mav.missions.formats import (
    MISSION_SUFFIXES,
    MissionFile,
    mission_file_text,
    mission_format,
)


def load_exportable_plan(path: str | Path, force: bool = False) -> Any:
    """`load_plan` (a folder means its plan.json) and `check_exportable`, as the verbs need: with
    `force`, the reasons it would have been refused are printed on stderr."""
    from rendezvous.planner.plan_io import load_plan

    p = Path(path)
    p = p / "plan.json" if p.is_dir() else p
    plan = load_plan(p)
    for reason in check_exportable(plan, force, p):
        print(f"rendezvous: warning: {p}: {reason} (--force: used anyway)", file=sys.stderr)
    return plan


def check_exportable(plan: Any, force: bool = False, source: str | Path | None = None) -> list[str]:
    """Refuse a plan that is not converged or that fails its integrity re-check against its own
    scenario (`rendezvous.planner.integrity.plan_faults`: dynamics re-integrated, separation,
    obstacles, zone, formation, bounds, start states): `PlanError` naming the first fault (UAV,
    time, constraint). With `force` nothing is refused: the reasons are returned, for the caller to
    say."""
    from rendezvous.planner.integrity import plan_faults

    src = source or "plan"
    reasons = []
    if not plan.converged:
        reasons.append(f"status: the plan is not converged (status {plan.status!r})")
    faults = plan_faults(plan)
    if faults:
        more = f" (and {len(faults) - 1} more)" if len(faults) > 1 else ""
        what = ("the trajectory breaks the limits" if faults[0].constraint == "bounds" else
                f"the plan fails its check against its scenario ({faults[0].constraint})")
        reasons.append(f"uavs: {what}: {faults[0]}{more}")
    if reasons and not force:
        key, _, message = reasons[0].partition(": ")
        raise PlanError(src, key, message + "; use --force to export it anyway")
    return reasons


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
    written into a temporary folder and moved into place, so a failure leaves no partial set;
    the folder is checked first (`OutputError`), and ends up holding exactly this plan's missions
    (see `write_missions`).
    """
    from dataclasses import replace

    from rendezvous.mav.missions.build import MissionOptions, build_missions

    mission_format(fmt)  # ValueError naming the formats
    check_output_dir(out_dir, "export folder")
    check_exportable(plan, force, source)  # with force, its reasons are the caller's to say
    opts = replace(options or MissionOptions(), autopilot=autopilot, altitude=altitude,
                   max_error=max_error)
    missions = build_missions(plan, opts)
    return write_missions(plan, missions, out_dir, fmt, fence=fence, fence_zone=fence_zone, plot=plot)


MANIFEST = ".rendezvous-export.json"  # what the last export wrote into its folder
MANIFEST_FORMAT = "rendezvous.export/1"


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def read_manifest(folder: str | Path) -> dict[str, str]:
    """File name -> SHA-256 of the files the last export into `folder` wrote (empty: none known)."""
    try:
        data = json.loads((Path(folder) / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    files = data.get("files") if isinstance(data, dict) and data.get("format") == MANIFEST_FORMAT else None
    if not isinstance(files, dict):
        return {}
    return {str(k): str(v) for k, v in files.items() if isinstance(k, str) and "/" not in k and k != MANIFEST}


def write_missions(plan: Any, missions: dict[int, Any], out_dir: str | Path, fmt: str, *,
                   fence: bool = False, fence_zone: bool = False, plot: bool = False,
                   notes: list[str] | None = None) -> list[Path]:
    """Write already built missions (UAV id -> `TimedMission`) of `plan`, as `export_plan` does.

    The folder ends up holding exactly this plan's missions: files an earlier export wrote (listed
    in its manifest, `MANIFEST`) that this one does not write are removed if they are unchanged;
    any other file is left alone, and `notes` gets a line for each one that looks like a mission
    file, and for each earlier mission the user changed. Errors writing are `OutputError`.
    """
    from rendezvous.mav.missions.fence import fence_items

    writer = mission_format(fmt)
    out = check_output_dir(out_dir, "export folder")
    fence_list = fence_items(plan.scenario, fence_zone) if (fence or fence_zone) else []
    parent = out if out.is_dir() else out.parent
    tmp = parent / f".export-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    names: list[str] = []
    try:
        try:
            parent.mkdir(parents=True, exist_ok=True)
            tmp.mkdir()  # mode from the umask, unlike mkdtemp's 0700
            for uav, tm in missions.items():
                mf = MissionFile(items=tm.items, home=tm.home, autopilot=tm.autopilot, fence=fence_list,
                                 planned=[asdict(w) for w in tm.planned],
                                 metadata={**tm.metadata(), "scenario": plan.scenario.name,
                                           "status": plan.status})
                name = f"uav{uav}{writer.suffix}"
                (tmp / name).write_text(mission_file_text(mf, fmt, plan.scenario.final.speed),
                                        encoding="utf-8")
                names.append(name)
            if plot:
                from rendezvous.plots.mission import plot_missions

                plot_missions(plan, missions, tmp / "missions.png")
                names.append("missions.png")
            written = {n: _digest(tmp / n) for n in names}
            (tmp / MANIFEST).write_text(json.dumps({"format": MANIFEST_FORMAT, "files": written},
                                                   indent=1) + "\n", encoding="utf-8")
            install_missions(tmp, out, notes)
        except OSError as exc:
            raise OutputError(out, None, f"cannot write the missions: {exc.strerror or exc}") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return [out / n for n in names]


def install_missions(tmp: Path, out: Path, notes: list[str] | None = None) -> None:
    """Move a finished missions folder `tmp` (with its manifest) to `out`: renamed into place when
    `out` does not exist, else merged into it, the files of an earlier export that this one did
    not write removed if unchanged (`_remove_stale`), and nothing else touched."""
    if not out.exists():
        os.replace(tmp, out)
        return
    names = sorted(read_manifest(tmp))
    earlier = read_manifest(out)
    for name in names:
        os.replace(tmp / name, out / name)
    os.replace(tmp / MANIFEST, out / MANIFEST)
    shutil.rmtree(tmp, ignore_errors=True)
    _remove_stale(out, earlier, set(names), notes)


def _remove_stale(out: Path, earlier: dict[str, str], now: set[str], notes: list[str] | None) -> None:
    """Remove what an earlier export wrote and this one did not, if unchanged; note the rest."""
    said: list[str] = []
    for name, digest in sorted(earlier.items()):
        path = out / name
        if name in now or not path.is_file():
            continue
        if _digest(path) == digest:
            path.unlink()
        else:
            said.append(f"note: {path} was written by an earlier export and changed since: left as is")
    suffixes = MISSION_SUFFIXES
    for path in sorted(out.iterdir()):
        name = path.name
        if name in now or name in earlier or not path.is_file():
            continue
        if name.startswith("uav") and name.endswith(suffixes):
            said.append(f"note: {path} is not a mission of this plan and was not written by export: "
                        "left as is")
    if notes is not None:
        notes.extend(said)
