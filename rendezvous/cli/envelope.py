"""The `rendezvous envelope` verb (and `rendezvous bench envelope`): an airframe's limits from its
JSBSim flight model.

    rendezvous envelope AIRFRAME [--out FILE] [--altitude M] [--speeds V ...] [--lateral A ...]
                        [--planning-speed V] [--rate HZ] [--settle S] [--window S]
                        [--no-trim-check] [--no-plot] [--quiet]

AIRFRAME is a JSBSim aircraft shipped with the jsbsim package (J3Cub, c172p, ...) or one of ours
as configs/aircraft/NAME/NAME.xml. Measures (rendezvous.sim.envelope) the level trim band at --altitude (m
above sea level, default 500; the SITL flies a scenario at its origin's altitude + h, so the paper
configs at h = 500 m over an origin at 488 m fly at 988 m), the bank limit, the sustained
energy-rate table at full throttle and idle over the --speeds grid (m/s; default round speeds
inside the trim band) and the --lateral grid (|u2| m/s^2, default 0 5), and climb and sink at the
planning speed. Prints the TOML snippet for a scenario's [limits] (speed, flight_path_angle,
accel_min/accel_max and the [limits.energy_rate] table; rendezvous.workflows.envelope.merge_limits puts it
into
a scenario file), or with --out writes it to FILE together with FILE.json (every measurement and
its conditions) and FILE.png (the table and the bank limit). Progress on stderr.
Bad input (unknown airframe, speeds outside the trim band) is one line and exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from rendezvous.cli.args import nonnegative, positive


def _add_measurement_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--altitude", type=nonnegative, default=500.0, metavar="M",
                   help="altitude of the measurements, m above sea level (default 500; a scenario "
                        "flies at its origin's altitude + h)")
    p.add_argument("--speeds", type=positive, nargs="+", default=None, metavar="V",
                   help="airspeed grid of the energy-rate table, m/s (default: round speeds inside "
                        "the level trim band, 20 25 30 35 40 for the J3Cub)")
    p.add_argument("--lateral", type=nonnegative, nargs="+", default=[0.0, 5.0], metavar="A",
                   help="|lateral acceleration| grid, m/s^2 (default 0 5: wings level and a "
                        "coordinated 27 deg turn); the largest is the suggested |u2| limit")
    p.add_argument("--planning-speed", type=positive, default=None, metavar="V",
                   help="airspeed of the climb and sink figures (default: the middle grid speed)")
    p.add_argument("--rate", type=positive, default=50.0, metavar="HZ",
                   help="JSBSim integration rate (default 50 Hz, as the SITL)")
    p.add_argument("--settle", type=positive, default=20.0, metavar="S",
                   help="seconds after the throttle step before the measuring window (default 20)")
    p.add_argument("--window", type=positive, default=20.0, metavar="S",
                   help="length of the measuring window, s (default 20)")
    p.add_argument("--no-trim-check", action="store_true",
                   help="skip the steady-state check of each cell by trim (faster for airframes whose "
                        "failed trims are slow, c172p say)")


def register(sub: Any, bench: Any) -> None:
    p = sub.add_parser("envelope", help="an airframe's speed band, energy-rate table, bank limit, climb "
                                        "and sink, measured on its JSBSim model")
    p.add_argument("airframe", metavar="AIRFRAME",
                   help="JSBSim aircraft name (J3Cub, c172p, ...) or ours under configs/aircraft/")
    p.add_argument("--out", type=Path, default=None, metavar="FILE",
                   help="write the TOML snippet to FILE, plus FILE.json and FILE.png (default: print "
                        "the snippet to stdout)")
    _add_measurement_options(p)
    p.add_argument("--no-plot", action="store_true", help="with --out, do not write FILE.png")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=cmd_envelope)

    b = bench.add_parser("envelope", help="wall time of the J3Cub envelope (target: 30 s)")
    b.add_argument("airframe", nargs="?", default="J3Cub", metavar="AIRFRAME")
    b.add_argument("--out", type=Path, default=None, metavar="DIR", help="also write DIR/bench_envelope.json")
    _add_measurement_options(b)
    b.set_defaults(func=cmd_bench_envelope)


def _measure(args: argparse.Namespace, quiet: bool):  # noqa: ANN202 - an Envelope
    from rendezvous.infra.progress import Progress
    from rendezvous.sim.envelope import measure_envelope

    progress = Progress("envelope", quiet=quiet)
    return measure_envelope(args.airframe, altitude=args.altitude,
                            speeds=tuple(args.speeds) if args.speeds else None,
                            lateral=tuple(args.lateral), planning_speed=args.planning_speed,
                            rate=args.rate, settle=args.settle, window=args.window,
                            trim_check=not args.no_trim_check, progress=progress)


def cmd_envelope(args: argparse.Namespace) -> int:
    from rendezvous.infra.errors import InputError

    if args.out is not None:
        if args.out.suffix.lower() in (".json", ".png"):
            raise InputError(None, "--out", f"expected the TOML file name (FILE.json and FILE.png are "
                                            f"written next to it), got {args.out}")
        if args.out.is_dir():
            raise InputError(None, "--out", f"expected a file name, got the directory {args.out}")
        from rendezvous.infra.output import check_output_file

        for path in (args.out, args.out.with_suffix(".json"), args.out.with_suffix(".png")):
            check_output_file(path, "envelope file")  # before measuring
    env = _measure(args, args.quiet)
    from rendezvous.workflows.envelope import envelope_toml, write_envelope

    if args.out is None:
        sys.stdout.write(envelope_toml(env))
        return 0
    written = write_envelope(env, args.out, picture=not args.no_plot)
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


TARGET_SECONDS = 30.0


def cmd_bench_envelope(args: argparse.Namespace) -> int:
    from rendezvous.infra.output import write_json

    env = _measure(args, quiet=True)
    runs = sum(len(c.attempts) for c in env.cells)
    ok = env.wall_seconds <= TARGET_SECONDS
    print(f"envelope benchmark: {env.airframe} at {env.altitude:g} m, {len(env.speeds)} speeds x "
          f"{len(env.lateral)} lateral values x full/idle")
    print(f"  {runs} flights, {env.trims} trims, {env.simulated_seconds:.0f} s simulated")
    verdict = "met" if ok else "MISSED"
    print(f"  wall time {env.wall_seconds:6.2f} s  (target <= {TARGET_SECONDS:g} s: {verdict}), "
          f"simulated / wall {env.simulated_seconds / max(env.wall_seconds, 1e-9):.0f}x")
    print("timings are wall time on a shared 2-core machine: noisy upper bounds")
    if args.out is not None:
        path = Path(args.out) / "bench_envelope.json"
        write_json(path, {"airframe": env.airframe, "altitude_m": env.altitude, "speeds": list(env.speeds),
                          "lateral": list(env.lateral), "flights": runs, "trims": env.trims,
                          "simulated_s": env.simulated_seconds, "wall_s": env.wall_seconds,
                          "target_s": TARGET_SECONDS})
        print(f"wrote {path}")
    return 0
