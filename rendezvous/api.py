"""The calls a script needs, over the typed stage objects: load a scenario, plan, build and write
missions, upload them, fly the closed loop, read its report. `import rendezvous` exposes them."""

from __future__ import annotations

import threading
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

from rendezvous.mav.gcs.position import ExpectedStart
from rendezvous.mav.gcs.upload import Missions, UploadJob, VehicleReport, upload_all
from rendezvous.mav.gcs.vehicles import VehiclesError, find_vehicle, load_vehicles
from rendezvous.mav.missions.build import MissionOptions, TimedMission, build_missions
from rendezvous.mav.missions.fence import fence_items
from rendezvous.planner.hierarchy import PlanOptions
from rendezvous.planner.plan_io import Plan
from rendezvous.planner.scenario import Scenario
from rendezvous.workflows.export import check_exportable
from rendezvous.workflows.plan import run_plan


def plan(scenario: Scenario, options: PlanOptions | None = None, *, quiet: bool = True) -> Plan:
    """Assignment, SCP trajectories and the fine-grid check of `scenario` (the `plan` verb's work;
    `quiet=False` prints the iteration table on stderr). Check `plan.converged` before flying."""
    return run_plan(scenario, options or PlanOptions(), quiet=quiet)


def upload(plan: Plan, vehicles: str | Path, *, missions: Mapping[int, TimedMission] | None = None,
           fence: bool = False, start: bool = False, backend: str = "pymavlink",
           autopilot: str | None = None, options: MissionOptions | None = None,
           position_check: bool = True, force: bool = False,
           **upload_options: Any) -> list[VehicleReport]:
    """Upload each UAV's mission of `plan` to its vehicle in the vehicles file, verify each by
    download and, with `start`, start them together (the `upload` verb's work). The plan must pass
    its integrity check (`force`: used anyway); every vehicle must report a position at its UAV's
    planned start before anything is uploaded (`position_check=False` for vehicles on the ground).
    `missions`: already built missions (otherwise built for the autopilot each vehicle announces,
    or `autopilot`). Further keywords go to `rendezvous.mav.gcs.upload.upload_all`."""
    check_exportable(plan, force)
    fleet = load_vehicles(vehicles)
    fence_list = fence_items(plan.scenario) if fence else None
    base = options or MissionOptions()
    built: dict[str, Mapping[int, TimedMission]] = {}
    lock = threading.Lock()

    def job(uav: int) -> UploadJob:
        def build(flavour: str) -> Missions:
            with lock:
                if missions is None and flavour not in built:
                    built[flavour] = build_missions(plan, replace(base, autopilot=flavour))
            chosen = missions if missions is not None else built[flavour]
            return Missions(mission=list(chosen[uav].items), fence=fence_list)

        vehicle = find_vehicle(fleet, uav)
        if vehicle is None:
            raise VehiclesError(vehicles, "vehicles", f"no vehicle for UAV {uav} of the plan")
        return UploadJob(vehicle=vehicle, build=build,
                         expected=ExpectedStart.for_uav(plan, uav) if position_check else None)

    jobs = [job(tr.id) for tr in plan.trajectories]
    return upload_all(jobs, backend=backend, autopilot=autopilot, fence=fence, start=start, **upload_options)
