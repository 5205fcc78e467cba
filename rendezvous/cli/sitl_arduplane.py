"""`rendezvous sitl SCENARIO --backend arduplane`: the scenario's UAVs as real ArduPlane SITL aircraft.

    rendezvous sitl SCENARIO.toml --backend arduplane [--arduplane PATH] [--speed X]
                    [--vehicles FILE] [--duration S] [--wind N E]

One ArduPlane SITL per UAV (`rendezvous.sim.arduplane_fleet`): own directory, SYSID = UAV id, home
at the scenario origin, the airspeed band from the scenario's limits, `--speed` its speed-up
(default 1); each takes off and loiters at its scenario start position and altitude. When all
hold there the vehicles file is written (SERIAL0 of every aircraft, for `rendezvous upload` and
`rendezvous fly --live`); it runs until Ctrl-C (or SIGTERM, or --duration simulated seconds) and
then stops every process it started. The binary: --arduplane, else $RENDEZVOUS_ARDUPLANE.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from types import FrameType

from rendezvous.infra.errors import InputError


def _check_args(args: argparse.Namespace) -> None:
    if args.hold:
        raise InputError(None, "--hold", "not with --backend arduplane (its aircraft fly: they hold in a "
                                         "loiter at their start)")
    if args.log is not None:
        raise InputError(None, "--log", "not with --backend arduplane (record with `rendezvous fly --live`)")
    if args.turbulence:
        raise InputError(None, "--turbulence", "not with --backend arduplane")
    if args.autopilot != "ardupilot":
        raise InputError(None, "--autopilot", "ArduPlane SITL is an ArduPilot autopilot")
    if not args.speed > 0:
        raise InputError(None, "--speed", "--backend arduplane needs a speed-up > 0")


def _sigterm(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def cmd_sitl_arduplane(args: argparse.Namespace) -> int:
    from rendezvous.infra.progress import Progress
    from rendezvous.planner.scenario import load_scenario
    from rendezvous.sim.arduplane import ENV, ArduPlaneError, find_arduplane, why_no_arduplane
    from rendezvous.sim.arduplane_fleet import ArduPlaneFleet, ArduPlaneFleetOptions, describe

    _check_args(args)
    scenario = load_scenario(args.scenario)
    binary = find_arduplane(args.arduplane)
    if binary is None:
        if args.arduplane is not None:
            raise InputError(None, "--arduplane", f"{args.arduplane}: no such file (expected an ArduPlane "
                                                  "SITL binary)")
        raise InputError(None, "--arduplane", f"no ArduPlane SITL binary: {why_no_arduplane()}; give "
                                              f"--arduplane PATH or set {ENV}")
    wind = tuple(args.wind) if args.wind else scenario.flight_wind
    options = ArduPlaneFleetOptions(binary=binary, speedup=args.speed, wind=(float(wind[0]), float(wind[1])))
    previous = signal.signal(signal.SIGTERM, _sigterm)
    previous_int = signal.signal(signal.SIGINT, _sigterm)  # also when started with SIGINT ignored
    fleet = ArduPlaneFleet(scenario, options)
    stopped_by = "duration"
    t0 = time.monotonic()
    try:
        fleet.start()
        print(f"ArduPlane SITL fleet of {scenario.name}: {scenario.n} aircraft at {args.speed:g} x real "
              f"time, wind {wind[0]:g} N {wind[1]:g} E m/s ({binary})")
        print("\n".join(describe(fleet)))
        progress = Progress("sitl")
        fleet.wait_holding(progress=lambda f: progress.update(f.status_line()))
        progress.done(f"all {scenario.n} aircraft holding at their start after {time.monotonic() - t0:.0f} s")
        fleet.write_vehicles(args.vehicles)
        print(f"wrote {args.vehicles}; Ctrl-C stops")
        end = None if args.duration is None else time.monotonic() + args.duration / args.speed
        while end is None or time.monotonic() < end:
            dead = [a for a in fleet.aircraft if a.instance is not None and not a.instance.alive()]
            if dead:
                print(f"rendezvous: ArduPlane of UAV {dead[0].uav} exited: {dead[0].instance.output_tail()}",
                      file=sys.stderr)
                return 1
            time.sleep(0.5)
    except ArduPlaneError as exc:
        print(f"rendezvous: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        stopped_by = "Ctrl-C"
    finally:
        fleet.stop()
        signal.signal(signal.SIGTERM, previous)
        signal.signal(signal.SIGINT, previous_int)
    print(f"stopped ({stopped_by}) after {time.monotonic() - t0:.0f} s; every ArduPlane process ended")
    return 0
