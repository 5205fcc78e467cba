"""The `rendezvous upload` and `rendezvous download` verbs, and `rendezvous bench upload`.

    rendezvous upload DIR/plan.json --vehicles vehicles.toml [--backend pymavlink|mavsdk]
                      [--autopilot ardupilot|px4|generic] [--fence] [--fence-zone] [--start] [--uav ID ...]
                      [--timeout S] [--signing-key-file F | --signing-key-env VAR]
                      [--altitude relative|amsl] [--max-error M] [--force]
    rendezvous download (--vehicles vehicles.toml --uav ID | --connection STR --system-id N)
                        --format qgc|wpl|json --out FILE [--fence] [--backend ...] [--timeout S]
                        [--autopilot ...] [--signing-key-file F | --signing-key-env VAR]
    rendezvous check-mission FILE [--autopilot ardupilot|px4|generic] [--home LAT LON ALT]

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
(`rendezvous.mav.missions.formats`) and says what timing it carries (the schedule recovered from
the items: waypoint times and speeds). `check-mission` reads any QGC WPL 110, .plan or mission
JSON file and prints the same (exit 0; 1 when it carries no timing). Bad input (plan, vehicles
file, key, mission file) is one line and exit status 2; `download --out` is checked before any
work (an existing folder, a path under a file, no permission). The signing key is never printed.
"""

from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path
from typing import Any

from rendezvous.cli.args import positive
from rendezvous.mav.dialect import AUTOPILOTS
from rendezvous.mav.missions.formats import FORMAT_REGISTRY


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
    p.add_argument("--no-position-check", action="store_true",
                   help="do not check, before the upload and before --start, that each vehicle is at its "
                        "UAV's planned start ([verify] start_position / start_altitude / start_course): "
                        "for vehicles still on the ground")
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
    p.add_argument("--px4-landing", choices=("pattern", "param"), default=None,
                   help="PX4 vehicles: append a landing pattern, or set MIS_TKO_LAND_REQ = 0 (the operator's "
                        "choice); speed items clamped into the vehicle's FW_AIRSPD_MIN..MAX")
    _signing_args(p)
    p.set_defaults(func=cmd_upload)

    d = sub.add_parser("download", help="write the mission a vehicle holds to a file")
    d.add_argument("--vehicles", type=Path, metavar="vehicles.toml")
    d.add_argument("--uav", type=int, metavar="ID")
    d.add_argument("--connection", metavar="STR", help="instead of --vehicles: e.g. udpout:127.0.0.1:14560")
    d.add_argument("--system-id", type=int, metavar="N")
    d.add_argument("--component-id", type=int, default=1, metavar="N")
    d.add_argument("--format", choices=tuple(FORMAT_REGISTRY), required=True)
    d.add_argument("--out", type=Path, required=True, metavar="FILE")
    d.add_argument("--fence", action="store_true", help="also download the geofence (qgc, json)")
    d.add_argument("--backend", choices=("pymavlink", "mavsdk"), default="pymavlink")
    d.add_argument("--autopilot", choices=AUTOPILOTS, default=None,
                   help="recorded in the file (default: from the HEARTBEAT)")
    d.add_argument("--timeout", type=positive, default=10.0, metavar="S")
    _signing_args(d)
    d.set_defaults(func=cmd_download)

    c = sub.add_parser("check-mission", help="read a mission file (.plan, .waypoints, .mission.json) and "
                                              "show the timing it carries")
    c.add_argument("file", type=Path, metavar="FILE")
    c.add_argument("--autopilot", choices=AUTOPILOTS, default=None,
                   help="the flavour of a .waypoints file (px4, generic: line 0 is only home)")
    c.add_argument("--home", type=float, nargs=3, default=None, metavar=("LAT", "LON", "ALT"),
                   help="home (deg, deg, m AMSL) when the file has none")
    c.set_defaults(func=cmd_check_mission)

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
    b.add_argument("--vehicle-side", choices=("ours", "mavsdk"), default="ours",
                   help="the vehicles: our endpoints (default) or MAVSDK's MissionRawServer (target 15 s)")
    b.add_argument("--loss-only", action="store_true",
                   help="the lossy link drops datagrams only (no duplicates, no reordering)")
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
        if r.restarts:
            result += f" ({r.restarts} transfer restart{'s' if r.restarts > 1 else ''})"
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

    from rendezvous.infra.errors import PlanError
    from rendezvous.infra.progress import Progress
    from rendezvous.mav.gcs.upload import Missions, UploadJob, upload_all
    from rendezvous.mav.gcs.vehicles import VehiclesError, load_vehicles
    from rendezvous.mav.missions.build import MissionOptions, build_missions, timed_mission
    from rendezvous.mav.missions.fence import fence_items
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
    cache: dict[tuple[str, Any], Any] = {}  # (flavour, airspeed band) -> every UAV's missions
    lock = threading.Lock()
    px4 = _px4_rules(args, plan, vehicles, signing) if getattr(args, "px4_landing", None) else {}

    def builder(uav: int) -> Any:
        def build(facts: Any) -> Missions:
            key = (facts.autopilot, facts.airspeed_band)
            with lock:
                if key not in cache:  # the whole plan at once: --max-error keeps every margin
                    options = replace(base, autopilot=facts.autopilot, airspeed_band=facts.airspeed_band)
                    cache[key] = build_missions(plan, options)
            items = cache[key][uav].items
            if facts.autopilot == "px4" and uav in px4:
                items = px4[uav](items)
            return Missions(mission=items, fence=fence)
        return build

    from rendezvous.mav.gcs.position import ExpectedStart

    if args.no_position_check:
        print("note: --no-position-check: the vehicles' positions are not compared with their planned "
              "starts", file=sys.stderr)
    jobs = [UploadJob(vehicle=v, build=builder(uav), facts=True,
                      expected=None if args.no_position_check else ExpectedStart.for_uav(plan, uav))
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


def _px4_rules(args: argparse.Namespace, plan: Any, vehicles: list[Any], signing: Any) -> dict[int, Any]:
    """Per PX4 vehicle (autopilot px4 by --autopilot or the vehicles file): its parameters read,
    MIS_TKO_LAND_REQ set with --px4-landing param, and the mission adapter; notes printed."""
    from rendezvous.mav.gcs.px4params import read_px4_params, set_px4_param
    from rendezvous.mav.gcs.transfer import DiscoveryError
    from rendezvous.mav.missions.px4 import px4_mission

    rules: dict[int, Any] = {}
    for v in vehicles:
        if (args.autopilot or v.autopilot) != "px4" or v.uav not in {t.id for t in plan.trajectories}:
            continue
        try:
            params = read_px4_params(v, args.timeout, signing)
        except (DiscoveryError, OSError) as exc:
            print(f"rendezvous: {v.label}: cannot read its PX4 parameters: {exc}", file=sys.stderr)
            continue
        try:
            sample = px4_mission(timed_mission_items(plan, v.uav, args), params, args.px4_landing,
                                 plan.scenario.final.course)
        except ValueError as exc:
            print(f"rendezvous: {v.label}: {exc}", file=sys.stderr)
            continue
        for name, value in sample.param_changes.items():
            ok = set_px4_param(v, name, value, args.timeout, signing)
            print(f"UAV {v.uav}: set {name} = {value} on the vehicle" + ("" if ok else " (NOT confirmed)"))
        for note in sample.notes:
            print(f"UAV {v.uav}: {note}")

        def adapt(items: list[Any], params: Any = params) -> list[Any]:
            return px4_mission(items, params, args.px4_landing, plan.scenario.final.course).items

        rules[v.uav] = adapt
    return rules


def timed_mission_items(plan: Any, uav: int, args: argparse.Namespace) -> list[Any]:
    from rendezvous.mav.missions.build import MissionOptions, timed_mission

    options = MissionOptions(autopilot="px4", altitude=args.altitude, max_error=args.max_error)
    return timed_mission(plan, uav, options).items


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


def timing_lines(items: list[Any], home: Any, limit: int | None = None) -> list[str]:
    """What timing a mission carries: the recovered schedule (waypoint times, speeds), or why none."""
    from rendezvous.mav.missions.schedule import ScheduleError, recover_schedule

    try:
        sched = recover_schedule(items, home)
    except ScheduleError as exc:
        return [f"timing: none ({exc.message})"]
    wps = sched.waypoints
    speeds = [w.groundspeed for w in wps[1:]]
    head = (f"timing: {len(wps)} timed waypoints over {sched.duration:.2f} s ({sched.timing}"
            + (f", {min(speeds):.2f}-{max(speeds):.2f} m/s" if speeds else "") + ")")
    lines = [head, f"{'seq':>5} {'t (s)':>9} {'ground (m/s)':>12} {'air (m/s)':>9} {'lat':>12} "
                   f"{'lon':>12} {'alt AMSL (m)':>12}  command"]
    shown = wps if limit is None or len(wps) <= limit else wps[:limit]
    for w in shown:
        air = f"{w.airspeed:9.2f}" if w.airspeed is not None else f"{'-':>9}"
        lines.append(f"{w.seq:>5} {w.t:9.2f} {w.groundspeed:12.2f} {air} {w.lat:12.7f} {w.lon:12.7f} "
                     f"{w.alt_amsl:12.2f}  {command_label(w.command)}")
    if len(shown) < len(wps):
        lines.append(f"  ... {len(wps) - len(shown)} more")
    return lines


def command_label(command: int) -> str:
    from rendezvous.mav.wire import command_name

    return command_name(command).removeprefix("MAV_CMD_")


def cmd_check_mission(args: argparse.Namespace) -> int:
    """Read any mission file and say what it holds and what timing it carries (exit 1: none)."""
    from rendezvous.mav.missions.formats import format_of, mission_format, read_mission_file

    fmt = format_of(args.file)
    mf = read_mission_file(args.file, tuple(args.home) if args.home else None, args.autopilot)
    home = mf.home
    where = ("none" if home is None else f"{home[0]:.7f}, {home[1]:.7f}, {home[2]:.2f} m AMSL")
    print(f"{args.file}: {mission_format(fmt).description}, {len(mf.items)} mission items, "
          f"{len(mf.fence)} fence items, autopilot {mf.autopilot or 'not recorded'}, home {where}")
    lines = timing_lines(mf.items, home)
    print("\n".join(lines))
    return 1 if lines[0].startswith("timing: none") else 0


def cmd_download(args: argparse.Namespace) -> int:
    from rendezvous.infra.output import check_output_file
    from rendezvous.mav.gcs.transfer import DiscoveryError, MissionTransferError
    from rendezvous.mav.gcs.vehicles import VehiclesError
    from rendezvous.mav.missions.formats import (
        MissionFile,
        ardupilot_home,
        mission_format,
        write_mission_file,
    )
    from rendezvous.mav.missions.items import MISSION_TYPE_FENCE

    check_output_file(args.out, "download file")  # before any work
    vehicle = _download_target(args)
    signing = _signing(args)
    if signing is not None and args.backend == "mavsdk":
        raise VehiclesError(None, "--backend", "MAVSDK has no MAVLink2 signing: use --backend pymavlink")
    if args.fence and not mission_format(args.format).has_fence:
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
                     fence=fence if mission_format(args.format).has_fence else [],
                     metadata={"uav": vehicle.uav, "system_id": vehicle.system_id,
                               "downloaded_from": vehicle.connection})
    write_mission_file(args.out, mf, args.format)
    fence_text = f", {len(fence)} fence items" if args.fence else ""
    print(f"{vehicle.label}: {len(items)} mission items{fence_text} written to {args.out}")
    print("\n".join(timing_lines(items, home, limit=12)))
    return 0


def cmd_bench_upload(args: argparse.Namespace) -> int:
    from rendezvous.bench.upload import run

    return run(plan_path=args.plan, scenario_path=args.scenario, autopilot=args.autopilot, loss=args.loss,
               repeats=args.repeats, backends=args.backends, out=args.out, vehicle_side=args.vehicle_side,
               disorder=not args.loss_only)
