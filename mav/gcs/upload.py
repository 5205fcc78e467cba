"""Upload every UAV's mission in parallel, verify each by download, and start them together.

`upload_all(jobs, ...)` runs one thread per vehicle, on the pymavlink client
(`rendezvous.mav.gcs.protocol`) or
MAVSDK (`rendezvous.mav.gcs.mavsdk_backend`); vehicles that share a connection share one link. For each
vehicle: discovery by HEARTBEAT (`discovery_timeout`), the autopilot decided (vehicles file, else
the caller's choice, else the HEARTBEAT's autopilot field), the mission built for it by the job's
`build(autopilot)` (with `facts`: `build(VehicleFacts)`, which carries an ArduPilot vehicle's
AIRSPEED_MIN..MAX read from its parameters, `rendezvous.mav.gcs.params`), then for the fence (when
asked) and the mission: upload, download, compare
with the autopilot's rounding (`rendezvous.mav.gcs.compare`). A transfer that times out is tried again (up to
`attempts` times: the vehicle keeps its previous list meanwhile) while the vehicle's HEARTBEAT is
still heard; a refusal, or a vehicle gone silent, ends it at once.

With `start`: each vehicle is armed if its HEARTBEAT says it is not (retried while the
autopilot refuses), its current item set to the first mission item (1 on ArduPilot, whose item 0
is home), and then waits at a gate. When every vehicle has arrived at the gate, all threads are
released at the same moment and each sends its start at once: MAV_CMD_MISSION_START (generic,
PX4) or DO_SET_MODE AUTO (ArduPilot); MAVSDK's `start_mission()` with --backend mavsdk. Each
report has when its start went out and when the vehicle acknowledged, from the release. If any
vehicle failed before the gate, none is started: a formation rendezvous needs all of them.

A job with `switch_to` hands a new mission to a vehicle already flying one: once the new mission
is verified (the vehicle flies its old one meanwhile: the old list stays until the new one is
complete) its current item is set at once (`set_current`: MAV_CMD_DO_SET_MISSION_CURRENT, else
the MISSION_SET_CURRENT message), without a mode change. A vehicle flying AUTO carries on with a
new mission from its current item *number*, which in the new mission is another point: the
switch is what puts it on the right one. MAV_CMD_MISSION_START cannot do it on ArduPlane, which
refuses one that names a first item (DENIED) and otherwise only enters AUTO.

Progress of every vehicle is shown on one line (`rendezvous.infra.progress.Progress`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from rendezvous.mav.dialect import autopilot as autopilot_named
from rendezvous.mav.gcs.compare import compare_missions
from rendezvous.mav.gcs.params import read_airspeed_band
from rendezvous.mav.gcs.position import ExpectedStart
from rendezvous.mav.gcs.transfer import CommandError, MissionTimeout, TransferTiming, VerifyError
from rendezvous.mav.gcs.vehicles import Vehicle
from rendezvous.mav.missions.airspeed import AirspeedBand
from rendezvous.mav.missions.items import MISSION_TYPE_FENCE, MISSION_TYPE_MISSION, MissionItem
from rendezvous.mav.wire import command_result_name, mission_type_name

BACKENDS = ("pymavlink", "mavsdk")
SILENT_AFTER = 2.5  # s without a HEARTBEAT: a timed-out transfer is not tried again ...
SILENT_GRACE = 1.5  # ... unless one comes before it has been this much longer (a lossy link drops
# a few in a row)


@dataclass
class Missions:
    """What one vehicle gets."""

    mission: list[MissionItem]
    fence: list[MissionItem] | None = None


@dataclass(frozen=True)
class VehicleFacts:
    """What the uploader learnt about a vehicle before building its mission."""

    autopilot: str
    airspeed_band: AirspeedBand | None = None  # ArduPlane's AIRSPEED_MIN..MAX, read from its parameters


@dataclass
class UploadJob:
    vehicle: Vehicle
    build: Callable[[Any], Missions]  # autopilot name (or VehicleFacts with facts=True) -> the items
    facts: bool = False  # read the vehicle's airspeed band (ArduPilot, pymavlink) and pass VehicleFacts
    expected: ExpectedStart | None = None  # where the vehicle must be before upload and start
    # a flying vehicle's item to switch to once the new mission is verified (the hand-over of a new
    # mission in flight: DO_SET_MISSION_CURRENT, which ArduPlane and our SITL obey in AUTO at once;
    # ArduPlane refuses a MISSION_START with a first item); not with `start`. A callable is asked
    # for the item once the mission is verified (the item still ahead at that moment; None: no
    # switch needed)
    switch_to: int | Callable[[], int | None] | None = None


@dataclass
class VehicleReport:
    uav: int
    label: str
    ok: bool = False
    stage: str = "waiting"  # connect, build, fence, upload, verify, arm, start, done
    error: str = ""
    autopilot: str = ""
    items: int = 0
    fence_items: int = 0
    attempts: int = 0
    restarts: int = 0  # transfers the vehicle gave up and the client started again
    connect_s: float = 0.0
    upload_s: float = 0.0
    verify_s: float = 0.0
    verified: bool = False  # the mission (and fence) read back equal
    held_back: bool = False  # verified and ready, not started because another vehicle failed
    armed_by_us: bool = False
    started: bool = False
    start_result: int | None = None
    start_sent_s: float | None = None  # after the release of the start gate
    start_ack_s: float | None = None
    progress: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def total_s(self) -> float:
        return self.connect_s + self.upload_s + self.verify_s


class StartGate:
    """Releases every vehicle that arrived ready at one moment, once all vehicles have arrived."""

    def __init__(self, parties: int, release_at: float | None = None) -> None:
        self.parties = parties
        self.release_at = release_at  # time.monotonic() not to release before
        self._cond = threading.Condition()
        self._arrived = 0
        self._failed: list[str] = []
        self.released_at: float | None = None

    def arrive(self, ready: bool, label: str = "", timeout: float | None = None) -> float | None:
        """Arrive (ready or failed); returns the release time when all are ready, else None."""
        with self._cond:
            self._arrived += 1
            if not ready:
                self._failed.append(label)
            if self._arrived >= self.parties:
                if self.release_at is not None and not self._failed:
                    time.sleep(max(0.0, self.release_at - time.monotonic()))
                self.released_at = time.monotonic()
                self._cond.notify_all()
            else:
                self._cond.wait_for(lambda: self._arrived >= self.parties, timeout)
            if not ready or self._failed or self.released_at is None:
                return None
            return self.released_at

    @property
    def failed(self) -> list[str]:
        return list(self._failed)


def upload_verified(session: Any, items: list[MissionItem], mission_type: int, autopilot: str,
                    attempts: int, report: VehicleReport) -> None:
    """Upload, download, compare; again on a timeout or a difference, up to `attempts` times."""
    last: Exception | None = None
    name = mission_type_name(mission_type)
    for attempt in range(1, attempts + 1):
        report.attempts += 1

        def show(done: int, total: int, what: str = "upload", attempt: int = attempt) -> None:
            report.progress = f"{what} {name} {done}/{total}" + (f" (try {attempt})" if attempt > 1 else "")

        try:
            report.stage = "upload" if mission_type == MISSION_TYPE_MISSION else "fence"
            t0 = time.monotonic()
            stats = session.upload(items, mission_type, progress=show)
            t1 = time.monotonic()
            report.restarts += int(getattr(stats, "restarts", 0) or 0)
            for key in ("resends", "sent_ahead", "cancelled"):
                report.extra[key] = report.extra.get(key, 0) + int(getattr(stats, key, 0) or 0)
            report.upload_s += t1 - t0
            report.stage = "verify"
            got = session.download(mission_type, progress=lambda d, t: show(d, t, "verify"))
            report.verify_s += time.monotonic() - t1
        except MissionTimeout as exc:
            last = exc
            heard = _heard(session, grace=attempt < attempts)  # no wait before the last error
            if heard is None or heard > SILENT_AFTER:
                quiet = "never" if heard is None else f"{heard:.1f} s ago"
                raise MissionTimeout(f"{exc}; the vehicle has gone silent (last HEARTBEAT {quiet}), "
                                     "not trying again") from None
            continue
        diffs = compare_missions(items, got, autopilot)
        if not diffs:
            return
        last = VerifyError(f"{report.label}: the {name} read back differs from the one uploaded: "
                           + "; ".join(diffs[:3]), diffs)
    assert last is not None
    raise last


def _heard(session: Any, grace: bool = True) -> float | None:
    """Seconds since the vehicle's last HEARTBEAT (None: never heard). With `grace`, one that has
    been quiet more than `SILENT_AFTER` s, but not yet `SILENT_AFTER + SILENT_GRACE`, is waited
    for until then (a lossy link drops a few in a row): at most `SILENT_GRACE` s."""
    if not hasattr(session, "last_heard"):
        return 0.0
    heard = session.last_heard()
    while grace and heard is not None and SILENT_AFTER < heard <= SILENT_AFTER + SILENT_GRACE:
        time.sleep(0.05)
        heard = session.last_heard()
    return heard


def _open_links(jobs: list[UploadJob], backend: str, signing: Any) -> dict[str, Any]:
    links: dict[str, Any] = {}
    for job in jobs:
        key = job.vehicle.link.key
        if key in links:
            continue
        if backend == "mavsdk":
            from rendezvous.mav.gcs.mavsdk_backend import MavsdkLink

            links[key] = MavsdkLink(job.vehicle.link)
        else:
            from rendezvous.mav.gcs.protocol import MavlinkLink

            links[key] = MavlinkLink(job.vehicle.link, signing=signing)
    return links


def _session(link: Any, vehicle: Vehicle, backend: str, timing: TransferTiming | None) -> Any:
    if backend == "mavsdk":
        from rendezvous.mav.gcs.mavsdk_backend import MavsdkSession

        return MavsdkSession(link, vehicle.system_id, vehicle.label)
    from rendezvous.mav.gcs.protocol import PymavlinkSession

    return PymavlinkSession(link, vehicle.system_id, vehicle.component_id, vehicle.label, timing)


def _first_item(autopilot: str, items: list[MissionItem]) -> int:
    return 1 if autopilot_named(autopilot).home_at_seq0 and len(items) > 1 else 0


def _check_position(session: Any, job: UploadJob, when: str) -> None:
    """PositionError unless the vehicle reports a position within its UAV's planned start."""
    assert job.expected is not None
    fix = session.position()
    if fix is None:
        raise PositionError(f"UAV {job.vehicle.uav}: {job.vehicle.label} sends no position "
                            f"(GLOBAL_POSITION_INT) {when}: nothing is uploaded or started blind")
    wrong = job.expected.mismatch(fix)
    if wrong is not None:
        raise PositionError(f"UAV {job.vehicle.uav}: {job.vehicle.label} {wrong} ({when})")


class PositionError(RuntimeError):
    """A vehicle is not where its UAV's plan starts: it would be given another UAV's mission."""


def _run_vehicle(job: UploadJob, session: Any, report: VehicleReport, *, autopilot: str | None, fence: bool,
                 start: bool, gate: StartGate | None, discovery_timeout: float, arm_timeout: float,
                 attempts: int, checked: StartGate | None = None) -> None:
    at_gate = False
    arrived = False  # at the `checked` gate (every vehicle where its plan starts) before any upload
    try:
        report.stage = "connect"
        t0 = time.monotonic()
        info = session.connect(discovery_timeout)
        report.connect_s = time.monotonic() - t0
        ap = job.vehicle.autopilot or autopilot or info.autopilot_name
        report.autopilot = ap
        if job.expected is not None:
            report.stage = "position"
            _check_position(session, job, "before the upload")
        if checked is not None:
            arrived = True
            if checked.arrive(True, report.label) is None:
                report.stage = "position"
                report.error = ("not uploaded: " + ", ".join(checked.failed) + " failed before the upload"
                                if checked.failed else "not uploaded: the other vehicles did not answer")
                report.progress = "not uploaded"
                if gate is not None:
                    at_gate = True
                    gate.arrive(False, report.label)
                return
        report.stage = "build"
        if job.facts:
            band = None
            if ap == "ardupilot" and hasattr(session, "channel"):
                band = read_airspeed_band(session.channel)
                report.extra["airspeed_band"] = None if band is None else [band.minimum, band.maximum]
            missions = job.build(VehicleFacts(ap, band))
        else:
            missions = job.build(ap)
        report.items = len(missions.mission)
        if fence and missions.fence:
            report.fence_items = len(missions.fence)
            upload_verified(session, missions.fence, MISSION_TYPE_FENCE, ap, attempts, report)
        upload_verified(session, missions.mission, MISSION_TYPE_MISSION, ap, attempts, report)
        report.verified = True
        report.progress = "verified"
        if job.switch_to is not None:
            report.stage = "switch"
            t_sw = time.monotonic()
            seq = job.switch_to() if callable(job.switch_to) else job.switch_to
            report.extra["switched_to"] = seq
            if seq is not None:
                session.set_current(seq)
                report.extra["switched_at"] = t_sw
                report.extra["switch_ack_s"] = time.monotonic() - t_sw
                report.progress = f"switched to item {seq}"
        if not start:
            report.stage = "done"
            report.ok = True
            return
        if job.expected is not None:  # before arming: a vehicle in the wrong place is not armed
            report.stage = "position"
            _check_position(session, job, "before the start")
        report.stage = "arm"
        if not session.is_armed():
            session.arm(arm_timeout)
            report.armed_by_us = True
        report.stage = "start"
        session.set_current(_first_item(ap, missions.mission))
        report.progress = "ready to start"
        at_gate = True
        assert gate is not None
        released = gate.arrive(True, report.label)
        if released is None:
            report.held_back = True
            report.error = ("not started: " + ", ".join(gate.failed) + " failed") if gate.failed else \
                "not started: the start gate timed out"
            report.progress = "not started"
            return
        report.extra["released_at"] = released
        report.start_sent_s = time.monotonic() - released
        result = session.start(ap)
        report.start_ack_s = time.monotonic() - released
        report.start_result = result
        if result != 0:
            raise CommandError(f"{report.label}: start refused: {command_result_name(result)}", 0, result)
        report.started = True
        report.stage = "done"
        report.progress = "started"
        report.ok = True
    except Exception as exc:  # reported per vehicle; the others go on
        report.error = str(exc) or type(exc).__name__
        report.progress = f"failed ({report.stage})"
        if checked is not None and not arrived:
            checked.arrive(False, report.label)
        if gate is not None and not at_gate:
            gate.arrive(False, report.label)
    finally:
        if gate is not None and not at_gate and not report.error:
            gate.arrive(False, report.label)


def upload_all(jobs: list[UploadJob], *, backend: str = "pymavlink", autopilot: str | None = None,
               fence: bool = False, start: bool = False, discovery_timeout: float = 10.0,
               arm_timeout: float = 30.0, signing: Any = None, timing: TransferTiming | None = None,
               attempts: int = 3, progress: Any = None, start_at: float | None = None,
               links: dict[str, Any] | None = None) -> list[VehicleReport]:
    """Upload (and verify, and optionally start) every job in parallel; one report per job.

    start_at: with `start`, the gate is not released before this `time.monotonic()` (a start
    planned for a given instant); links: open links (by `Link.key`) to use, left open."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}")
    if start and any(j.switch_to is not None for j in jobs):
        raise ValueError("an upload either starts the missions together or switches flying vehicles "
                         "to an item (switch_to), not both")
    if backend == "mavsdk" and signing is not None:
        raise ValueError("MAVSDK has no MAVLink2 signing: use the pymavlink backend with a signing key")
    reports = [VehicleReport(uav=j.vehicle.uav, label=j.vehicle.label) for j in jobs]
    own = links is None
    links = _open_links(jobs, backend, signing) if links is None else links
    gate = StartGate(len(jobs), start_at) if start else None
    # every vehicle's position is checked before any of them is given a mission
    checked = StartGate(len(jobs)) if any(j.expected is not None for j in jobs) else None
    sessions: list[Any] = []
    threads = []
    try:
        for job, report in zip(jobs, reports, strict=True):
            session = _session(links[job.vehicle.link.key], job.vehicle, backend, timing)
            sessions.append(session)
            t = threading.Thread(target=_run_vehicle, args=(job, session, report),
                                 kwargs=dict(autopilot=autopilot, fence=fence, start=start, gate=gate,
                                             discovery_timeout=discovery_timeout, arm_timeout=arm_timeout,
                                             attempts=attempts, checked=checked),
                                 name=f"upload UAV {job.vehicle.uav}", daemon=True)
            threads.append(t)
        for t in threads:
            t.start()
        while any(t.is_alive() for t in threads):
            if progress is not None:
                progress.update(" | ".join(f"UAV {r.uav} {r.progress or r.stage}" for r in reports))
            for t in threads:
                t.join(timeout=0.1)
                if t.is_alive():
                    break
    finally:
        for s in sessions:
            try:
                s.close()
            except Exception:
                pass
        if own:
            for link in links.values():
                link.close()
    if progress is not None:
        ok = sum(r.ok for r in reports)
        progress.done(f"{ok} of {len(reports)} vehicles " + ("started" if start else "verified"))
    return reports
