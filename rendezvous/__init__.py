"""rendezvous: formation rendezvous planning for fixed-wing UAVs, from scenario to flown report.

    import rendezvous as rz
    scenario = rz.load_scenario(rz.config_path("paper-v-j3cub.toml"))
    plan = rz.plan(scenario)                      # a Plan: trajectories, status, objective
    missions = rz.build_missions(plan)            # UAV id -> TimedMission (MAVLink items)
    rz.write_missions(plan, missions, "out/missions", "qgc")
    result = rz.fly(scenario, "out/flight", plan=plan)   # SITL closed loop, report.json
    report = rz.Report.from_json(result.report)          # report.json as a typed object
    print(result.passed, report.arrival_spread_s)

Names are imported on first use, so `import rendezvous` stays light.
"""

from __future__ import annotations

import importlib
from typing import Any

# public name -> module that defines it
_EXPORTS = {
    "Scenario": "rendezvous.planner.scenario",
    "load_scenario": "rendezvous.planner.scenario",
    "config_path": "rendezvous.infra.resources",
    "InputError": "rendezvous.infra.errors",
    "PlanOptions": "rendezvous.planner.hierarchy",
    "Plan": "rendezvous.planner.plan_io",
    "PlanInfo": "rendezvous.planner.plan_info",
    "Attempt": "rendezvous.planner.plan_info",
    "FineCheckSummary": "rendezvous.planner.plan_info",
    "PlanStatus": "rendezvous.planner.status",
    "Trajectory": "rendezvous.planner.plan_io",
    "load_plan": "rendezvous.planner.plan_io",
    "save_plan": "rendezvous.planner.plan_io",
    "plan": "rendezvous.api",
    "MissionOptions": "rendezvous.mav.missions.build",
    "TimedMission": "rendezvous.mav.missions.build",
    "build_missions": "rendezvous.mav.missions.build",
    "write_missions": "rendezvous.workflows.export",
    "export_plan": "rendezvous.workflows.export",
    "upload": "rendezvous.api",
    "VehicleReport": "rendezvous.mav.gcs.upload",
    "FlyOptions": "rendezvous.workflows.fly",
    "FlyResult": "rendezvous.workflows.fly",
    "fly": "rendezvous.workflows.fly",
    "FlightLog": "rendezvous.sim.flightlog",
    "Report": "rendezvous.sim.report",
    "flight_report": "rendezvous.sim.report",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'rendezvous' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
