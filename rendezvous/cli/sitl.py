"""The `rendezvous sitl` verb (and `rendezvous bench sitl`): the scenario's UAVs as SITL vehicles.

    rendezvous sitl SCENARIO.toml [--base-port 14560] [--speed 1] [--vehicles FILE]
                    [--hold] [--duration S] [--wind N E] [--turbulence S]
                    [--autopilot ardupilot|px4|generic] [--log FILE.csv]
                    [--backend jsbsim|arduplane|px4] [--px4 PATH]
                    [--gcs udp:HOST:PORT ...]
    rendezvous sitl SCENARIO.toml --backend arduplane [--arduplane PATH] [--speed X] [--vehicles FILE]
                    (real ArduPlane SITL aircraft: `rendezvous.cli.sitl_arduplane`)

Starts the fleet (one JSBSim aircraft per UAV, trimmed at its initial state, each behind its own
MAVLink endpoint: vehicle k on UDP 127.0.0.1:(base port + k - 1), system id = UAV id), prints
each vehicle's connection string, writes the matching vehicles file (rendezvous.mav.gcs.vehicles format, for
`rendezvous upload`) and runs in real time times --speed (0: as fast as possible) until Ctrl-C
or --duration simulated seconds. With --hold the clock stays at t = 0 until every vehicle has
been started. --log writes the flight log (flight.csv columns) and a picture of it when it stops.
--gcs udp:127.0.0.1:14550 (repeatable) streams every vehicle to a ground station listening there,
as ArduPilot SITL's --out does: one QGroundControl / MAVProxy link shows the whole fleet.
Bad input (scenario, a port in use) is one line and exit status 2.
--backend px4 runs one PX4 SITL per UAV instead (rendezvous.cli.sitl_px4).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from rendezvous.cli.args import nonnegative, number
from rendezvous.mav.missions.items import AUTOPILOTS

PORT = number(1024, 65535, what="a UDP port in 1024..65535", integer=True)


def register(sub: Any, bench: Any) -> None:
    p = sub.add_parser("sitl", help="run the scenario's UAVs as SITL vehicles (JSBSim + MAVLink)")
    p.add_argument("scenario", type=Path, metavar="SCENARIO.toml")
    p.add_argument("--base-port", type=PORT, default=14560, metavar="PORT",
                   help="UDP port of the first vehicle; vehicle k listens on PORT + k - 1 (default 14560)")
    p.add_argument("--speed", type=nonnegative, default=1.0, metavar="X",
                   help="real-time factor (default 1; 0 = as fast as possible)")
    p.add_argument("--vehicles", type=Path, default=Path("sitl-vehicles.toml"), metavar="FILE",
                   help="vehicles file to write for `rendezvous upload` (default sitl-vehicles.toml)")
    p.add_argument("--hold", action="store_true",
                   help="keep the clock at t = 0 until every vehicle has been started")
    p.add_argument("--duration", type=nonnegative, default=None, metavar="S",
                   help="stop after S simulated seconds (default: run until Ctrl-C)")
    p.add_argument("--wind", type=float, nargs=2, default=None, metavar=("N", "E"),
                   help="wind north/east in m/s (default: the scenario's [sim] wind)")
    p.add_argument("--turbulence", type=nonnegative, default=None, metavar="S",
                   help="MIL-spec severity 0..7 (default: the scenario's [sim] turbulence)")
    p.add_argument("--autopilot", choices=AUTOPILOTS, default="ardupilot",
                   help="what the vehicles announce (default ardupilot: ArduPlane modes)")
    p.add_argument("--log", type=Path, default=None, metavar="FILE.csv",
                   help="write the flight log (flight.csv columns) and a picture (FILE.png) when it stops")
    p.add_argument("--backend", choices=("jsbsim", "arduplane", "px4"), default="jsbsim",
                   help="jsbsim: our JSBSim aircraft (default); arduplane: real ArduPlane SITL aircraft, "
                        "each holding in a loiter at its start (--speed is their speed-up); px4: one PX4 "
                        "SITL (SIH airplane) per UAV")
    p.add_argument("--arduplane", type=Path, default=None, metavar="PATH",
                   help="the ArduPlane SITL binary (default: $RENDEZVOUS_ARDUPLANE)")
    p.add_argument("--px4", default=None, metavar="PATH",
                   help="with --backend px4: a PX4 px4_sitl_default build folder or a .tgz of it "
                        "(default: $RENDEZVOUS_PX4)")
    p.add_argument("--gcs", action="append", default=[], metavar="udp:HOST:PORT",
                   help="stream every vehicle to a ground station listening on UDP HOST:PORT "
                        "(repeatable; e.g. udp:127.0.0.1:14550 for QGroundControl)")
    p.set_defaults(func=cmd_sitl)

    b = bench.add_parser("sitl", help="real-time factor of 7 aircraft flying 80 s with MAVLink serviced")
    b.add_argument("--scenario", type=Path, default=None, metavar="SCENARIO.toml",
                   help="default: configs/paper-v-j3cub.toml")
    b.add_argument("--seconds", type=nonnegative, default=80.0, metavar="S")
    b.add_argument("--out", type=Path, default=None, metavar="DIR", help="also write DIR/bench_sitl.json")
    b.set_defaults(func=cmd_bench_sitl)

    a = bench.add_parser("arduplane", help="ArduPlane SITL aircraft through fly --live, supervisor off "
                                           "and on, calm and in an unknown wind")
    a.add_argument("--scenario", type=Path, default=None, metavar="SCENARIO.toml",
                   help="default: configs/paper-v-arduplane.toml")
    a.add_argument("--arduplane", type=Path, default=None, metavar="PATH",
                   help="default: $RENDEZVOUS_ARDUPLANE")
    a.add_argument("--uavs", type=int, default=None, metavar="N", help="only the first N UAVs")
    a.add_argument("--wind", type=float, nargs=2, action="append", default=None, metavar=("N", "E"),
                   help="wind cases (repeatable; default 0 0 and 5 0)")
    a.add_argument("--speed", type=nonnegative, default=4.0, metavar="X",
                   help="ArduPlane speed-up (default 4)")
    a.add_argument("--lead", type=nonnegative, default=150.0, metavar="S",
                   help="seconds of vehicle time from reading the states to the start (default 150)")
    a.add_argument("--replan", action="store_true",
                   help="also fly each wind with the supervisor and in-flight replanning "
                        "(fly --live --replan)")
    a.add_argument("--out", type=Path, default=Path("out/bench-arduplane"), metavar="DIR")
    a.set_defaults(func=cmd_bench_arduplane)


def cmd_sitl(args: argparse.Namespace) -> int:
    import time

    if args.backend == "arduplane":
        from rendezvous.cli.sitl_arduplane import cmd_sitl_arduplane

        return cmd_sitl_arduplane(args)

    from rendezvous.infra.errors import InputError
    from rendezvous.infra.progress import Progress
    from rendezvous.planner.scenario import load_scenario
    from rendezvous.sim.fleet import Fleet, FleetOptions

    scenario = load_scenario(args.scenario)
    if getattr(args, "backend", "jsbsim") == "px4":
        from rendezvous.cli.sitl_px4 import run_px4_fleet

        return run_px4_fleet(args, scenario)
    if args.turbulence is not None and args.turbulence > 7:
        raise InputError(None, "--turbulence", f"expected a severity 0..7, got {args.turbulence:g}")
    last = args.base_port + scenario.n - 1
    if last > 65535:
        raise InputError(None, "--base-port", f"{scenario.n} vehicles from port {args.base_port} "
                                              f"need ports up to {last} (> 65535)")
    gcs = tuple(gcs_output(text) for text in args.gcs)
    options = FleetOptions(base_port=args.base_port, speed=args.speed or None, hold=args.hold,
                           duration=args.duration, autopilot=args.autopilot,
                           wind=tuple(args.wind) if args.wind else None, turbulence=args.turbulence,
                           gcs=gcs)
    try:
        fleet = Fleet(scenario, options)
    except OSError as exc:
        raise InputError(None, "--base-port", f"cannot listen on UDP 127.0.0.1 ports "
                                              f"{args.base_port}..{last}: {exc.strerror or exc}") from None
    stopped_by = "duration"
    try:
        print(f"SITL fleet of {scenario.name}: {scenario.n} x {scenario.sim.airframe} at "
              f"{scenario.sim.rate:g} Hz, "
              + ("as fast as possible" if options.speed is None else f"{options.speed:g} x real time")
              + (", clock held at t = 0 until every vehicle is started" if args.hold else ""))
        for (uav, connection, system_id), ep in zip(fleet.connections, fleet.endpoints, strict=True):
            print(f"  UAV {uav}: {connection}  (MAVSDK {ep.mavsdk_url}, system id {system_id})")
        for host, port in gcs:
            print(f"  streaming every vehicle to the ground station on udp:{host}:{port}")
        fleet.write_vehicles(args.vehicles)
        print(f"wrote {args.vehicles}; Ctrl-C stops")
        progress = Progress("sitl")
        last_report = [0.0]

        def report(f: Fleet) -> None:
            now = time.monotonic()
            if now - last_report[0] < 5.0:
                return
            last_report[0] = now
            modes = " ".join(f"{v.uav_id}:{v.mode}" for v in f.vehicles)
            progress.update(f"t = {f.t:6.1f} s  {modes}", force=True)

        if args.hold:
            while fleet.holding:
                fleet.hold(max_wall=5.0)
                if fleet.holding:
                    started = sum(v.started for v in fleet.vehicles)
                    progress.update(f"holding at t = 0: {started}/{scenario.n} vehicles started",
                                    force=True)
        fleet.run(progress=report, check_every=50)
        progress.done()
    except KeyboardInterrupt:
        stopped_by = "Ctrl-C"
    finally:
        fleet.close()
    print(f"stopped ({stopped_by}) at t = {fleet.t:.1f} s")
    if args.log is not None:
        from rendezvous.plots.sitl import plot_flight

        log = fleet.flight_log()
        log.write_csv(args.log)
        picture = args.log.with_suffix(".png")
        plot_flight(log, scenario, picture)
        print(f"wrote {args.log} and {picture}")
    return 0


def gcs_output(text: str) -> tuple[str, int]:
    """(host, port) of a --gcs ground station: udp:HOST:PORT or udpout:HOST:PORT (we send there)."""
    from rendezvous.infra.errors import InputError
    from rendezvous.mav.links import LinkError, parse_link

    form = "expected udp:HOST:PORT (a ground station listening there), e.g. udp:127.0.0.1:14550"
    if not text.startswith(("udp:", "udpout:")):
        raise InputError(None, "--gcs", f"{text!r}: {form}")
    try:
        link = parse_link("udpout:" + text.split(":", 1)[1], None, "--gcs")
    except LinkError:
        raise InputError(None, "--gcs", f"{text!r}: {form}") from None
    return link.host, link.port


def cmd_bench_arduplane(args: argparse.Namespace) -> int:
    from rendezvous.bench.arduplane import run

    return run(args.scenario, args.arduplane, args.uavs, args.wind, args.speed, args.lead, args.out,
               args.replan)


def cmd_bench_sitl(args: argparse.Namespace) -> int:
    from rendezvous.bench.sitl import run

    return run(args.scenario, args.seconds, args.out)
