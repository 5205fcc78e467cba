"""`rendezvous bench upload`: upload and verify the 7 paper V missions in parallel against 7 of our
vehicle endpoints on loopback (target under 2 s), and again with every vehicle behind a lossy
relay dropping 20 % of the datagrams each way, duplicating 5 % and reordering 10 % (target
under 10 s). The targets are for our pymavlink client; `--backends mavsdk` adds MAVSDK's
MissionRaw for comparison (reported, not judged: its transfers run its own timeouts).

The time is the wall time of `rendezvous.mav.gcs.upload.upload_all` for all vehicles: discovery (HEARTBEAT),
upload, download and comparison; "transfer" is the slowest vehicle's upload + verify alone. Each
run uses fresh endpoints, and after it the missions the endpoints hold are compared with the
uploaded ones independently of the client's own check. Best and median of `repeats` runs.
Without --plan the plan is the Dubins initial guess of configs/paper-v.toml (same structure as
a converged plan: 41 nodes per UAV). Writes bench_upload.json and bench_upload.png with --out.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Any

from rendezvous.infra.output import write_json
from rendezvous.mav.dialect import autopilot as autopilot_named
from rendezvous.mav.gcs.compare import compare_missions
from rendezvous.mav.gcs.upload import Missions, UploadJob, upload_all
from rendezvous.mav.gcs.vehicles import Vehicle
from rendezvous.mav.links import parse_link
from rendezvous.testing.mavsdk_vehicles import MavsdkVehicles
from rendezvous.testing.relay import LossyRelay
from rendezvous.testing.standalone import StandaloneFleet

TARGETS = {"loopback": 2.0, "lossy": 10.0}
MAVSDK_TARGETS = {"loopback": 2.0, "lossy": 15.0}  # MissionRawServer vehicles (0.5 s re-requests)


def _plan(plan_path: Path | None, scenario_path: Path) -> tuple[Any, str]:
    if plan_path is not None:
        from rendezvous.planner.plan_io import load_plan

        plan = load_plan(plan_path)
        return plan, f"{plan_path} (status {plan.status})"
    from rendezvous.planner.assignment import assign
    from rendezvous.planner.guess import guess_plan
    from rendezvous.planner.scenario import load_scenario

    scenario = load_scenario(scenario_path)
    return guess_plan(scenario, assign(scenario)), f"Dubins guess plan of {scenario_path}"


def one_run_mavsdk_vehicles(missions: dict[int, list[Any]], autopilot: str, backend: str, loss: float,
                            seed: int, disorder: bool = True) -> dict:
    """The same run against MAVSDK's MissionRawServer vehicles (verified by download only)."""
    ids = list(missions)
    dup, reorder = (0.05, 0.1) if loss and disorder else (0.0, 0.0)
    with MavsdkVehicles.create(ids, loss=loss, duplicate=dup, reorder=reorder, seed=seed) as fleet:
        jobs = []
        for uav, conn in zip(ids, fleet.connections, strict=True):
            v = Vehicle(uav=uav, connection=conn, link=parse_link(conn), system_id=uav)
            jobs.append(UploadJob(vehicle=v, build=lambda ap, items=missions[uav]: Missions(mission=items)))
        t0 = time.perf_counter()
        reports = upload_all(jobs, backend=backend, autopilot=autopilot, discovery_timeout=10.0)
        wall = time.perf_counter() - t0
        relays = list(fleet.relays)
        dropped = sum(r.to_vehicle.dropped + r.to_ground.dropped for r in relays)
        forwarded = sum(r.to_vehicle.forwarded + r.to_ground.forwarded for r in relays)
    return _summary(reports, wall, all(r.verified for r in reports), dropped, forwarded)


def _summary(reports: list[Any], wall: float, held_ok: bool, dropped: int, forwarded: int) -> dict:
    return {"wall_s": wall, "ok": all(r.ok for r in reports) and held_ok,
            "errors": [r.error for r in reports if not r.ok],
            "transfer_s": max(r.upload_s + r.verify_s for r in reports),
            "connect_s": max(r.connect_s for r in reports),
            "attempts": sum(r.attempts for r in reports),
            "restarts": sum(r.restarts for r in reports),
            "vehicles": [{"uav": r.uav, "connect_s": r.connect_s, "upload_s": r.upload_s,
                          "verify_s": r.verify_s, "restarts": r.restarts, "ok": r.ok} for r in reports],
            "relay_dropped": dropped, "relay_forwarded": forwarded}


def one_run(missions: dict[int, list[Any]], autopilot: str, backend: str, loss: float, seed: int,
            disorder: bool = True) -> dict:
    ids = list(missions)
    fleet = StandaloneFleet.create(ids, autopilot=autopilot_named(autopilot).mav_autopilot, moving=False,
                                   max_seconds=120.0)
    relays: list[LossyRelay] = []
    try:
        fleet.start()
        if loss > 0:
            relays = [LossyRelay(("127.0.0.1", ep.port), loss=loss, duplicate=0.05 if disorder else 0.0,
                                 reorder=0.1 if disorder else 0.0,
                                 seed=seed * 100 + k, max_seconds=120.0).start()
                      for k, ep in enumerate(fleet.endpoints)]
        connections = [r.connection for r in relays] if relays else [ep.connection for ep in fleet.endpoints]
        jobs = []
        for uav, conn in zip(ids, connections, strict=True):
            v = Vehicle(uav=uav, connection=conn, link=parse_link(conn), system_id=uav)
            jobs.append(UploadJob(vehicle=v, build=lambda ap, items=missions[uav]: Missions(mission=items)))
        t0 = time.perf_counter()
        reports = upload_all(jobs, backend=backend, autopilot=autopilot, discovery_timeout=10.0)
        wall = time.perf_counter() - t0
        held_ok = all(not compare_missions(missions[uav], fleet.endpoint(uav).missions.items(), autopilot)
                      for uav in ids)
    finally:
        for r in relays:
            r.stop()
        fleet.stop()
    return _summary(reports, wall, held_ok, sum(r.to_vehicle.dropped + r.to_ground.dropped for r in relays),
                    sum(r.to_vehicle.forwarded + r.to_ground.forwarded for r in relays))


def _plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(rows), figsize=(5 * len(rows), 4), squeeze=False)
    for ax, row in zip(axes[0], rows, strict=True):
        best = row["best_run"]
        uavs = [v["uav"] for v in best["vehicles"]]
        c = [v["connect_s"] for v in best["vehicles"]]
        u = [v["upload_s"] for v in best["vehicles"]]
        d = [v["verify_s"] for v in best["vehicles"]]
        ax.bar(uavs, c, label="discovery")
        ax.bar(uavs, u, bottom=c, label="upload")
        ax.bar(uavs, d, bottom=[a + b for a, b in zip(c, u, strict=True)], label="verify (download)")
        ax.axhline(row["target_s"], color="r", ls="--", label=f"target {row['target_s']:g} s")
        ax.set_title(f"{row['backend']}, {row['condition']}: best {row['best_s']:.2f} s")
        ax.set_xlabel("UAV")
        ax.set_ylabel("s")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(plan_path: Path | None, scenario_path: Path, autopilot: str, loss: float, repeats: int,
        backends: list[str], out: Path | None, vehicle_side: str = "ours", disorder: bool = True) -> int:
    from rendezvous.mav.missions.build import build_mission

    plan, described = _plan(plan_path, scenario_path)
    missions = {tr.id: build_mission(plan, tr.id, autopilot=autopilot) for tr in plan.trajectories}
    counts = [len(m) for m in missions.values()]
    print(f"plan: {described}; {len(missions)} UAVs, {autopilot} missions of {min(counts)}-{max(counts)} "
          f"items ({sum(counts)} in all)")
    side = "MAVSDK MissionRawServer vehicles" if vehicle_side == "mavsdk" else "our vehicle endpoints"
    print(f"vehicles: {side}")
    print(f"{'backend':>9} {'condition':>13} {'best':>7} {'median':>7} {'worst':>7} {'transfer':>8} "
          f"{'discovery':>9} {'restarts':>8} {'target':>7}  result")
    rows = []
    failures = 0
    for backend in backends:
        for condition, p in (("loopback", 0.0), ("lossy", loss)):
            runner = one_run_mavsdk_vehicles if vehicle_side == "mavsdk" else one_run
            runs = [runner(missions, autopilot, backend, p, seed, disorder) for seed in range(repeats)]
            good = [r for r in runs if r["ok"]]
            walls = [r["wall_s"] for r in runs]
            best = min(runs, key=lambda r: (not r["ok"], r["wall_s"]))
            target = (MAVSDK_TARGETS if vehicle_side == "mavsdk" else TARGETS)[condition]
            passed = len(good) == len(runs) and best["wall_s"] < target
            counts_for_target = backend == "pymavlink"  # the targets are the upload client's
            failures += counts_for_target and not passed
            label = "loopback" if p == 0 else f"{p:.0%} loss"
            row = {"backend": backend, "condition": label, "loss": p, "target_s": target,
                   "best_s": best["wall_s"], "median_s": statistics.median(walls), "runs": runs,
                   "best_run": best, "all_ok": len(good) == len(runs), "passed": passed}
            rows.append(row)
            errors = "; ".join(e for r in runs for e in r["errors"])[:200]
            verdict = f"{'PASS' if passed else 'FAIL'} ({len(good)}/{len(runs)} runs verified)"
            if not counts_for_target:
                verdict = f"info ({len(good)}/{len(runs)} runs verified; MAVSDK's own retries)"
            restarts = sum(r["restarts"] for r in runs)
            print(f"{backend:>9} {label:>13} {best['wall_s']:6.2f}s {row['median_s']:6.2f}s "
                  f"{max(walls):6.2f}s {best['transfer_s']:7.2f}s {best['connect_s']:8.2f}s {restarts:>8} "
                  f"{target:6.1f}s  {verdict}{' ' + errors if errors else ''}")
    print(f"times: wall time of discovery + upload + download + compare for all {len(missions)} vehicles in "
          f"parallel, best of {repeats}; lossy: {loss:.0%} dropped each way"
          + (", 5 % duplicated, 10 % reordered (2-30 ms)" if disorder else " (no duplicates, no reordering)")
          + "; 2 cores shared with other work, so treat them as upper bounds")
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "bench_upload.json", {"plan": described, "autopilot": autopilot, "items": counts,
                                                "vehicle_side": vehicle_side, "rows": rows})
        _plot(rows, out / "bench_upload.png")
        print(f"wrote {out / 'bench_upload.json'} and {out / 'bench_upload.png'}")
    return 0 if failures == 0 else 1
