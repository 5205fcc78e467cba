"""The `rendezvous upload` and `rendezvous download` verbs, and `rendezvous bench upload`.

    rendezvous upload DIR/plan.json --vehicles vehicles.toml [--backend pymavlink|mavsdk]
                      [--autopilot ardupilot|px4|generic] [--fence] [--fence-zone] [--start] [--uav ID ...]
                      [--timeout S] [--signing-key-file F | --signing-key-env VAR]
                      [--altitude relative|amsl] [--max-error M] [--force]
    rendezvous download (--vehicles vehicles.toml --uav ID | --connection STR --system-id N)
                        --format qgc|wpl|json --out FILE [--fence] [--backend ...] [--timeout S]
                        [--autopilot ...] [--signing-key-file F | --signing-key-env VAR]

`upload` builds every UAV's timed mission from the plan (`rendezvous.mav.missions.build`; the autopilot
from the
vehicles file, else --autopilot, else the vehicle's HEARTBEAT), uploads them all in parallel,
verifies each by download, optionally starts them together (`rendezvous.mav.gcs.upload`), prints one line per
vehicle and exits 1 naming each vehicle that failed and why (0 when all succeeded). The vehicles
file may name a subset of the plan's UAVs (those missing are named and skipped; `--start` refuses
then, unless `--uav` chose the UAVs). An ArduPilot vehicle that reports AIRSPEED_MIN/MAX gets
ArduPlane's airspeed rules (EAS airspeeds inside its band, no ground-speed items; a plan outside
the band fails that vehicle at the build stage). `download`
writes what one vehicle holds (mission, and fence with --fence) with the export writers
(`rendezvous.mav.missions.formats`). Bad input (plan, vehicles file, key) is one line and exit status 2;
the signing
key is never printed.
"""

from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path
from typing import Any

from rendezvous.mav.missions.items import AUTOPILOTS

from rendezvous.cli.args import positive


def _signing_args(p: Any) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--signing-key-file", type=Path, metavar="F",
                   help="MAVLink2 signing key: 64 hex digits or a passphrase (SHA-256, as MAVProxy)")
    g.add_argument("--signing-key-env", metavar="VAR", help="the same, from an environment variable")


def register(sub: Any, bench: Any) -> None:
    p = sub.add_parser("upload", help="upload every UAV's mission over MAVLink, verify by download, start")
    p.add_argument("plan", type=Path, metavar="DIR/plan.json", help="a plan.json (or its folder)")
    p.add_argument("--vehicles", type=Path, required=True, metavar="vehicles.toml")
    p.add_argument("--backend", choices=("pymavlink", "mavsdk"), default="pymavlink")
    p.add_argument("--autopilot", choices=AUTOPILOTS, default=None,
                   help="mission flavour (default: the vehicles file's, else from the HEARTBEAT)")
    p.add_argument("--fence", action="store_true", help="also upload the obstacles as a geofence")
    p.add_argument("--fence-zone", action="store_true", help="with --fence: the zone as an inclusion circle")
    p.add_argument("--start", action="store_true", help="arm where needed and start all missions together")
    p.add_argument("--uav", type=int, nargs="+", default=None, metavar="ID",
                   help="only these UAVs of the plan (default: every UAV the vehicles file names)")
    p.add_argument("--timeout", type=positive, default=10.0, metavar="S",
                   help="discovery timeout per vehicle (default 10 s); transfers use the protocol's")
    p.add_argument("--arm-timeout", type=positive, default=30.0, metavar="S")
    p.add_argument("--altitude", choices=("relative", "amsl"), default="relative")
    p.add_argument("--max-error", type=positive, default=None, metavar="M",
                   help="drop nodes while the cross-track error stays within M metres")
    p.add_argument("--force", action="store_true", help="upload a plan that is not converged")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    _signing_args(p)
    p.set_defaults(func=cmd_upload)

    d = sub.add_parser("download", help="write the mission a vehicle holds to a file")
    d.add_argument("--vehicles", type=Path, metavar="vehicles.toml")
    d.add_argument("--uav", type=int, metavar="ID")
    d.add_argument("--connection", metavar="STR", help="instead of --vehicles: e.g. udpout:127.0.0.1:14560")
    d.add_argument("--system-id", type=int, metavar="N")
    d.add_argument("--component-id", type=int, default=1, metavar="N")
    d.add_argument("--format", choices=("qgc", "wpl", "json"), required=True)
    d.add_argument("--out", type=Path, required=True, metavar="FILE")
    d.add_argument("--fence", action="store_true", help="also download the geofence (qgc, json)")
    d.add_argument("--backend", choices=("pymavlink", "mavsdk"), default="pymavlink")
    d.add_argument("--autopilot", choices=AUTOPILOTS, default=None,
                   help="recorded in the file (default: from the HEARTBEAT)")
    d.add_argument("--timeout", type=positive, default=10.0, metavar="S")
    _signing_args(d)
    d.set_defaults(func=cmd_download)

    b = bench.add_parser("upload", help="upload + verify the 7 paper V missions in parallel: loopback "
                                        "(target < 2 s) and 20 %% loss (target < 10 s)")
    b.add_argument("--plan", type=Path, default=None, metavar="plan.json",
                   help="default: the Dubins guess plan of configs/paper-v.toml")
    b.add_argument("--scenario", type=Path, default=Path("configs/paper-v.toml"))
    b.add_argument("--autopilot", choices=AUTOPILOTS, default="ardupilot")
    b.add_argument("--loss", type=float, default=0.2)
    b.add_argument("--repeats", type=int, default=3)
    b.add_argument("--backends", nargs="+", choices=("pymavlink", "mavsdk"), default=["pymavlink"])
    b.add_argument("--out", type=Path, default=None, metavar="DIR")
    b.set_defaults(func=cmd_bench_upload)


def _signing(args: argparse.Namespace) -> Any:
    from rendezvous.mav.signing import load_signing_key

    return load_signing_key(args.signing_key_file, args.signing_key_env)


def report_table(reports: list[Any]) -> str:
    lines = [f"{'UAV':>4} {'autopilot':>9} {'items':>5} {'fence':>5} {'connect':>8} {'upload':>7} "
             f"{'verify':>7} {'start ack':>9}  result"]
    for r in reports:
        ack = f"{r.start_ack_s * 1e3:7.1f}ms" if r.start_ack_s is not None else f"{'-':>9}"
        if r.ok:
            result = "ok" + (" (armed)" if r.armed_by_us else "") + (" started" if r.started else "")
        elif r.held_back:
            result = "verified, not started"
        else:
            result = f"FAILED at {r.stage}"
        lines.append(f"{r.uav:>4} {r.autopilot or '?':>9} {r.items:>5} {r.fence_items:>5} "
                     f"{r.connect_s:7.2f}s {r.upload_s:6.2f}s {r.verify_s:6.2f}s {ack}  {result}")
    return "\n".join(lines)


def select_vehicles(plan: Any, vehicles: list[Any], source: Path, uavs: list[int] | None,
                    start: bool) -> list[tuple[int, Any]]:
    """(UAV id, vehicle) for every plan UAV to upload to: those of `uavs` (each must be in the plan
    and the vehicles file), else every plan UAV the file names. UAVs of the plan without a vehicle
    are named on stderr, and refused with `start` (a rendezvous needs every UAV) unless `uavs` chose."""
    from rendezvous.mav.gcs.vehicles import VehiclesError, find_vehicle

    ids = [t.id for t in plan.trajectories]
    if uavs is not None:
        out = []
        for uav in dict.fromkeys(uavs):
            if uav not in ids:
                raise VehiclesError(None, "--uav", f"UAV {uav} is not in the plan (UAVs in the plan: {ids})")
            v = find_vehicle(vehicles, uav)
            if v is None:
                raise VehiclesError(source, "vehicles", f"no vehicle for UAV {uav} given with --uav "
                                                        f"(UAVs in the file: {[x.uav for x in vehicles]})")
            out.append((uav, v))
        return out
    out = [(uav, v) for uav in ids if (v := find_vehicle(vehicles, uav)) is not None]
    missing = [uav for uav in ids if find_vehicle(vehicles, uav) is None]
    if missing and (start or not out):
        why = "--start needs a vehicle for every UAV of the plan (or choose some with --uav)" if start else \
            "none of the plan's UAVs has a vehicle"
        names = ", ".join(map(str, missing))
        raise VehiclesError(source, "vehicles", f"no vehicle for UAV {names} of the plan "
                                                f"(UAVs in the plan: {ids}): {why}")
    if missing:
        print(f"note: no vehicle for UAV {', '.join(map(str, missing))} of the plan: not uploaded",
              file=sys.stderr)
    extra = sorted(v.uav for v in vehicles if v.uav not in ids)
    if extra:
        print(f"note: vehicles for UAVs {extra} are not in the plan and get nothing", file=sys.stderr)
    return out


def cmd_upload(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from rendezvous.mav.gcs.upload import Missions, UploadJob, upload_all
    from rendezvous.mav.gcs.vehicles import VehiclesError, load_vehicles
    from rendezvous.mav.missions.build import MissionOptions, timed_mission
    from rendezvous.mav.missions.fence import fence_items

    from rendezvous.infra.errors import PlanError
    from rendezvous.infra.progress import Progress
    from rendezvous.workflows.export import load_exportable_plan

    path = args.plan / "plan.json" if args.plan.is_dir() else args.plan
    plan = load_exportable_plan(path, args.force)
    vehicles = load_vehicles(args.vehicles)
    signing = _signing(args)
    if signing is not None and args.backend == "mavsdk":
        raise VehiclesError(None, "--backend", "MAVSDK has no MAVLink2 signing: use --backend pymavlink "
                                               "with a signing key")
    base = MissionOptions(altitude=args.altitude, max_error=args.max_error)
    fence = fence_items(plan.scenario, args.fence_zone) if args.fence else None
    # build once with the requested flavour so that a plan the mission builder rejects fails here
    try:
        timed_mission(plan, plan.trajectories[0].id, replace(base, autopilot=args.autopilot or "generic"))
    except ValueError as exc:
        raise PlanError(path, "uavs", str(exc)) from None
    cache: dict[tuple[int, str, Any], Any] = {}
    lock = threading.Lock()

    def builder(uav: int) -> Any:
        def build(facts: Any) -> Missions:
            key = (uav, facts.autopilot, facts.airspeed_band)
            with lock:
                if key not in cache:
                    options = replace(base, autopilot=facts.autopilot, airspeed_band=facts.airspeed_band)
                    cache[key] = timed_mission(plan, uav, options).items
                return Missions(mission=cache[key], fence=fence)
        return build

    jobs = [UploadJob(vehicle=v, build=builder(uav), facts=True)
            for uav, v in select_vehicles(plan, vehicles, args.vehicles, args.uav, args.start)]
    progress = Progress("upload", quiet=args.quiet)
    reports = upload_all(jobs, backend=args.backend, autopilot=args.autopilot, fence=args.fence,
                         start=args.start, discovery_timeout=args.timeout, arm_timeout=args.arm_timeout,
                         signing=signing, progress=progress)
    print(report_table(reports))
    started = [r for r in reports if r.start_sent_s is not None]
    if started:
        sent = [r.start_sent_s for r in started]
        acks = [r.start_ack_s for r in started if r.start_ack_s is not None]
        print(f"start: released together; commands sent within {(max(sent) - min(sent)) * 1e3:.1f} ms of "
              f"each other, acknowledged {min(acks) * 1e3:.1f}-{max(acks) * 1e3:.1f} ms after the release"
              if acks else "start: no acknowledgement")
    failed = [r for r in reports if not r.ok and not r.held_back]
    held = [r for r in reports if r.held_back]
    for r in failed:
        print(f"rendezvous: UAV {r.uav} failed ({r.stage}): {r.error}", file=sys.stderr)
    if held:
        print("rendezvous: not started because of the failures above (missions uploaded and verified): "
              "UAV " + ", ".join(str(r.uav) for r in held), file=sys.stderr)
    if failed or held:
        started = " none started;" if args.start else ""
        print(f"rendezvous:{started} {len(failed)} of {len(reports)} vehicles failed: UAV "
              + ", ".join(str(r.uav) for r in failed), file=sys.stderr)
        return 1
    what = "uploaded, verified and started" if args.start else "uploaded and verified"
    print(f"{len(reports)} missions {what}")
    return 0


def _download_target(args: argparse.Namespace) -> Any:
    from rendezvous.mav.gcs.vehicles import Vehicle, VehiclesError, find_vehicle, load_vehicles
    from rendezvous.mav.links import LinkError, parse_link

    if args.connection is not None:
        if args.vehicles is not None:
            raise VehiclesError(None, "--connection", "give either --vehicles with --uav or --connection "
                                                      "with --system-id, not both")
        if args.system_id is None or not 1 <= args.system_id <= 255:
            raise VehiclesError(None, "--system-id", "expected a system id 1..255 with --connection")
        try:
            link = parse_link(args.connection, None, "--connection")
        except LinkError as exc:
            raise VehiclesError(exc.source, exc.key, exc.message) from None
        return Vehicle(uav=args.uav if args.uav is not None else args.system_id, connection=args.connection,
                       link=link, system_id=args.system_id, component_id=args.component_id)
    if args.vehicles is None or args.uav is None:
        raise VehiclesError(None, "--vehicles", "give --vehicles FILE --uav ID, or --connection STR "
                                                "--system-id N")
    vehicles = load_vehicles(args.vehicles)
    v = find_vehicle(vehicles, args.uav)
    if v is None:
        raise VehiclesError(args.vehicles, "vehicles", f"no vehicle for UAV {args.uav} "
                                                       f"(UAVs: {[x.uav for x in vehicles]})")
    return v


def cmd_download(args: argparse.Namespace) -> int:
    from rendezvous.mav.gcs.transfer import DiscoveryError, MissionTransferError
    from rendezvous.mav.gcs.vehicles import VehiclesError
    from rendezvous.mav.missions.formats import MissionFile, ardupilot_home, write_mission_file
    from rendezvous.mav.missions.items import MISSION_TYPE_FENCE

    vehicle = _download_target(args)
    signing = _signing(args)
    if signing is not None and args.backend == "mavsdk":
        raise VehiclesError(None, "--backend", "MAVSDK has no MAVLink2 signing: use --backend pymavlink")
    if args.fence and args.format == "wpl":
        print("note: a QGC WPL file has no place for a fence; it is not written", file=sys.stderr)
    try:
        if args.backend == "mavsdk":
            from rendezvous.mav.gcs.mavsdk_backend import MavsdkLink, MavsdkSession

            link: Any = MavsdkLink(vehicle.link)
            session: Any = MavsdkSession(link, vehicle.system_id, vehicle.label)
        else:
            from rendezvous.mav.gcs.protocol import MavlinkLink, PymavlinkSession

            link = MavlinkLink(vehicle.link, signing=signing)
            session = PymavlinkSession(link, vehicle.system_id, vehicle.component_id, vehicle.label)
        try:
            info = session.connect(args.timeout)
            autopilot = args.autopilot or vehicle.autopilot or info.autopilot_name
            fence = session.download(MISSION_TYPE_FENCE) if args.fence else []
            items = session.download()
            home = session.home() if hasattr(session, "home") else None
        finally:
            session.close()
            link.close()
    except (DiscoveryError, MissionTransferError, OSError) as exc:
        print(f"rendezvous: {exc}", file=sys.stderr)
        return 1
    if home is None and autopilot == "ardupilot":
        home = ardupilot_home(items)
    mf = MissionFile(items=items, home=home, autopilot=autopilot,
                     fence=fence if args.format != "wpl" else [],
                     metadata={"uav": vehicle.uav, "system_id": vehicle.system_id,
                               "downloaded_from": vehicle.connection})
    write_mission_file(args.out, mf, args.format)
    fence_text = f", {len(fence)} fence items" if args.fence else ""
    print(f"{vehicle.label}: {len(items)} mission items{fence_text} written to {args.out}")
    return 0


def cmd_bench_upload(args: argparse.Namespace) -> int:
    from rendezvous.bench.upload import run

    return run(plan_path=args.plan, scenario_path=args.scenario, autopilot=args.autopilot, loss=args.loss,
               repeats=args.repeats, backends=args.backends, out=args.out)
