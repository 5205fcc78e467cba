"""`rendezvous sitl SCENARIO --backend px4 [--px4 PATH]`: the scenario's UAVs as PX4 SITL aircraft.

One PX4 (fixed-wing SIH) per UAV (rendezvous.sim.px4: own folder, instance ports, system id =
UAV id), the vehicles file for `rendezvous upload` / `fly`, then every aircraft takes off and
goes to hold over its scenario start (rendezvous.sim.px4hold), with a status line per aircraft;
it runs until Ctrl-C or --duration wall-clock seconds and stops every PX4 it started. The PX4
runtime comes from --px4 or $RENDEZVOUS_PX4; a missing one is one line and exit status 2.
"""

from __future__ import annotations

import argparse
import math
import time
from typing import Any


def run_px4_fleet(args: argparse.Namespace, scenario: Any) -> int:
    from rendezvous.infra.errors import InputError
    from rendezvous.sim.px4 import Px4Error, Px4Fleet

    if args.wind is not None or args.turbulence is not None or args.log is not None or args.hold:
        raise InputError(None, "--backend", "--wind, --turbulence, --log and --hold apply to the JSBSim "
                                            "backend only (PX4's SIH has its own physics)")
    fleet = Px4Fleet(scenario, args.px4, speed=args.speed or 1.0)
    started = time.monotonic()
    stopped_by = "duration"
    try:
        try:
            fleet.start()
        except Px4Error as exc:
            print(f"rendezvous: {exc}")
            return 1
        print(f"PX4 SITL fleet of {scenario.name}: {scenario.n} x PX4 SIH airplane (airframe 10041), "
              f"{args.speed or 1.0:g} x real time, from {fleet.runtime}")
        for (uav, connection, system_id), inst in zip(fleet.connections, fleet.instances.values(),
                                                      strict=True):
            print(f"  UAV {uav}: {connection}  (PX4 instance {inst.ports.instance}, system id {system_id}, "
                  f"folder {inst.workdir})")
        fleet.write_vehicles(args.vehicles)
        print(f"wrote {args.vehicles}; taking off towards the starts; Ctrl-C stops")

        def report(states: list[Any]) -> None:
            print(f"t = {time.monotonic() - started:6.1f} s")
            for s in states:
                print("  " + s.line())

        limit = 300.0 if args.duration is None else max(0.0, args.duration - (time.monotonic() - started))
        states = fleet.takeoff_and_hold(timeout=limit, progress=report)
        report(states)
        holding = sum(s.holding for s in states)
        print(f"{holding} of {len(states)} aircraft holding over their starts")
        while args.duration is None or time.monotonic() - started < args.duration:
            left = math.inf if args.duration is None else args.duration - (time.monotonic() - started)
            time.sleep(max(0.0, min(30.0, left)))
            if left > 30.0:
                report(fleet_states(fleet))
    except KeyboardInterrupt:
        stopped_by = "Ctrl-C"
    finally:
        fleet.close()
    print(f"stopped ({stopped_by}) after {time.monotonic() - started:.1f} s; every PX4 stopped")
    return 0


def fleet_states(fleet: Any) -> list[Any]:
    from rendezvous.sim.px4hold import hold_state

    return [hold_state(c, fleet.scenario, uav) for uav, c in fleet.controls.items()]
