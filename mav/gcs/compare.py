"""Is the mission a vehicle holds the one we uploaded? Comparison with the autopilots' rounding.

Autopilots store what they receive in their own formats: params as float32 (all of them),
ArduPilot altitudes in centimetres, waypoint radii as whole metres (one byte), and it
overwrites item 0 with its home position; some report the integer frame (GLOBAL_INT) as the
float one (GLOBAL) or back. `compare_missions` returns the differences that matter, as
readable lines (empty: equal), under the tolerances of `Tolerance.for_autopilot(name)`.
The `current` flag is not compared (vehicles move it as they fly). Where an autopilot stores an
item in a form of its own (ArduPlane: whole-metre radii, frame 0 for DO items ...), the item read
back is compared with that form too (`rendezvous.mav.gcs.storage`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rendezvous.mav.dialect import autopilot as autopilot_named
from rendezvous.mav.gcs.storage import stored_item
from rendezvous.mav.missions.items import MissionItem
from rendezvous.mav.wire import FRAME_EQUIVALENT, GLOBAL_FRAMES, f32


@dataclass(frozen=True)
class Tolerance:
    param_abs: float = 0.0  # on top of float32 rounding
    param_rel: float = 1e-6
    z_abs: float = 1e-3  # m
    xy_units: int = 1  # deg * 1e7 (1 = 1.1 cm)
    skip_home: bool = False  # ignore item 0 of the mission type

    @classmethod
    def for_autopilot(cls, autopilot: str) -> Tolerance:
        if autopilot_named(autopilot).home_at_seq0:  # ArduPilot: cm altitudes, whole-metre radii
            return cls(param_abs=0.5, z_abs=0.01, xy_units=1, skip_home=True)
        return cls()


def _close(a: float, b: float, tol: Tolerance) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    a, b = f32(a), f32(b)
    return abs(a - b) <= tol.param_abs + tol.param_rel * max(1.0, abs(a), abs(b))


def _item_diffs(a: MissionItem, b: MissionItem, tol: Tolerance, where: str) -> list[str]:
    out: list[str] = []
    if a.command != b.command:
        return [f"{where}: command {b.command}, uploaded {a.command}"]
    if FRAME_EQUIVALENT.get(a.frame, a.frame) != FRAME_EQUIVALENT.get(b.frame, b.frame):
        out.append(f"{where}: frame {b.frame}, uploaded {a.frame}")
    if a.autocontinue != b.autocontinue:
        out.append(f"{where}: autocontinue {b.autocontinue}, uploaded {a.autocontinue}")
    if a.mission_type != b.mission_type:
        out.append(f"{where}: mission_type {b.mission_type}, uploaded {a.mission_type}")
    for k in range(1, 5):
        pa, pb = getattr(a, f"param{k}"), getattr(b, f"param{k}")
        if not _close(pa, pb, tol):
            out.append(f"{where}: param{k} {pb!r}, uploaded {pa!r}")
    if a.frame in GLOBAL_FRAMES:
        if abs(a.x - b.x) > tol.xy_units or abs(a.y - b.y) > tol.xy_units:
            out.append(f"{where}: position ({b.x}, {b.y}) deg*1e7, uploaded ({a.x}, {a.y})")
    elif a.x != b.x or a.y != b.y:
        out.append(f"{where}: x/y ({b.x}, {b.y}), uploaded ({a.x}, {a.y})")
    za, zb = f32(a.z), f32(b.z)
    if not (math.isnan(za) and math.isnan(zb)) and not abs(za - zb) <= tol.z_abs + 1e-6 * abs(za):
        out.append(f"{where}: z {zb!r}, uploaded {za!r}")
    return out


def compare_missions(sent: list[MissionItem], got: list[MissionItem], autopilot: str = "generic",
                     tolerance: Tolerance | None = None, limit: int = 10) -> list[str]:
    """Differences between the uploaded and the downloaded items (at most `limit` lines).

    An item read back equal to the one uploaded, or to the form the autopilot stores it in
    (`rendezvous.mav.gcs.storage.stored_item`), is equal."""
    tol = tolerance or Tolerance.for_autopilot(autopilot)
    out: list[str] = []
    if len(sent) != len(got):
        out.append(f"{len(got)} items on the vehicle, {len(sent)} uploaded")
        return out
    for i, (a, b) in enumerate(zip(sent, got, strict=True)):
        if i == 0 and tol.skip_home and a.mission_type == 0:
            continue
        where = f"item {i}"
        if b.seq != i:
            out.append(f"{where}: seq {b.seq}")
        diffs = _item_diffs(a, b, tol, where)
        stored = stored_item(a, autopilot) if diffs else None
        if stored is not None and stored != a:
            as_stored = _item_diffs(stored, b, tol, where)
            diffs = [d.replace(", uploaded ", f", expected as {autopilot} stores it ") for d in as_stored]
        out.extend(diffs)
        if len(out) >= limit:
            out.append("...")
            break
    return out[: limit + 1]
