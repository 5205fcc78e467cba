"""Mission files: writers and readers for QGroundControl `.plan`, `QGC WPL 110` (`.waypoints`) and
our JSON (`.mission.json`); `rendezvous.workflows.export` writes one file per UAV from a plan.

The writers take mission items (a `MissionFile`: items, home, autopilot, fence items, planned
times, metadata), not a plan, so that a mission downloaded from a vehicle is written the same way.
Every file is complete on its own:
- `.plan`: fileType "Plan", version 1; mission version 2 with firmwareType (3 ArduPilot, 12 PX4,
  0 generic), vehicleType 1 (fixed wing), cruiseSpeed, hoverSpeed, plannedHomePosition
  [lat, lon, alt AMSL], items as SimpleItem with their 7 params; geoFence version 2 with circles;
  rallyPoints version 2. As in QGroundControl, an ArduPilot mission's seq-0 home item is not in
  `items`: it is `plannedHomePosition`, and reading an ArduPilot .plan puts it back at seq 0
  (frame GLOBAL_INT, as MAVSDK's importer does).
- `.waypoints`: "QGC WPL 110", one tab-separated line per item (INDEX CURRENT FRAME COMMAND
  P1 P2 P3 P4 LAT LON ALT AUTOCONTINUE), lat/lon with exactly 7 decimals written from the
  integers (exact), params and altitude with full float precision. Line 0 is home, whatever the
  autopilot: QGroundControl reads the first item of a `QGC WPL 110` file as the planned home
  position and the rest as the mission. An ArduPilot mission's seq-0 item is its home already; a
  PX4 or generic mission gets a home line (NAV_WAYPOINT, MAV_FRAME_GLOBAL, home AMSL) before its
  items, which then carry seq + 1. Reading gives home from line 0 and, for a flavour without a
  home item (`autopilot` px4 / generic), the items after it renumbered from 0. No fence.
- `.mission.json` ("rendezvous.mission/1"): the MISSION_ITEM_INT fields of every item, the fence
  items, home, autopilot, and the planned time of each NAV item of the timed path.

Values are written so that reading back gives the same integers and float32 values. Readers
accept a UTF-8 byte order mark. The formats are classes behind one registry (`FORMAT_REGISTRY`,
`mission_format(name)`, `format_of(path)`): a new format is one class with its name, suffix,
writer and reader.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from rendezvous.mav.dialect import (
    AMSL_FRAMES,
    GLOBAL_FRAMES,
    MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
    MAV_CMD_NAV_LAST,
    MAV_TYPE_FIXED_WING,
    RELATIVE_FRAMES,
    autopilot_of,
)
from rendezvous.mav.dialect import autopilot as autopilot_named
from rendezvous.mav.missions.items import (
    CMD_DO_CHANGE_SPEED,
    CMD_NAV_WAYPOINT,
    FRAME_GLOBAL,
    FRAME_GLOBAL_INT,
    MISSION_TYPE_FENCE,
    MISSION_TYPE_MISSION,
    MissionItem,
)

from rendezvous.infra.errors import InputError, read_text

MISSION_FORMAT = "rendezvous.mission/1"
VEHICLE_FIXED_WING = MAV_TYPE_FIXED_WING
ITEM_FIELDS = tuple(f.name for f in fields(MissionItem))
WPL_HEADER = "QGC WPL 110"


class MissionFileError(InputError):
    """A mission file that cannot be read (format, field, value)."""


@dataclass
class MissionFile:
    items: list[MissionItem]  # mission items (mission_type 0) in seq order
    home: tuple[float, float, float] | None = None  # lat, lon (deg), alt AMSL (m)
    autopilot: str | None = None  # ardupilot | px4 | generic
    fence: list[MissionItem] = field(default_factory=list)  # mission_type 1
    planned: list[dict[str, Any]] = field(default_factory=list)  # {"seq", "t", "node", "kind"}
    metadata: dict[str, Any] = field(default_factory=dict)
    source: str | None = None


# ------------------------------------------------------------------------------------------------
# QGroundControl .plan


def _e7_text(v: int) -> str:
    sign = "-" if v < 0 else ""
    a = abs(int(v))
    return f"{sign}{a // 10**7}.{a % 10**7:07d}"


def _deg(value: int) -> float:
    """Integer deg * 1e7 -> the shortest decimal with 7 places (reads back to the same integer)."""
    return round(value / 1e7, 7)


def _coord(value: int, frame: int) -> float:
    return _deg(value) if frame in GLOBAL_FRAMES else float(value)


def _qgc_item(it: MissionItem, jump_id: int) -> dict[str, Any]:
    out: dict[str, Any] = {
        "autoContinue": bool(it.autocontinue), "command": it.command, "doJumpId": jump_id,
        "frame": it.frame,
        "params": [it.param1, it.param2, it.param3, it.param4, _coord(it.x, it.frame),
                   _coord(it.y, it.frame), it.z],
        "type": "SimpleItem",
    }
    if it.frame in GLOBAL_FRAMES:
        out["Altitude"] = it.z
        out["AltitudeMode"] = 1 if it.frame in RELATIVE_FRAMES else 2
        out["AMSLAltAboveTerrain"] = None
    return out


def _home_item(home: tuple[float, float, float]) -> MissionItem:
    return MissionItem(seq=0, frame=FRAME_GLOBAL_INT, command=CMD_NAV_WAYPOINT,
                       x=round(home[0] * 1e7), y=round(home[1] * 1e7), z=float(_f32(home[2])))


def _f32(v: float) -> float:
    return float(np.float32(v))


def default_cruise_speed(items: Sequence[MissionItem]) -> float:
    """The median speed of the DO_CHANGE_SPEED items (15 m/s when there are none)."""
    speeds = sorted(it.param2 for it in items if it.command == CMD_DO_CHANGE_SPEED and it.param2 > 0)
    return float(speeds[len(speeds) // 2]) if speeds else 15.0


def qgc_plan_dict(mf: MissionFile, cruise_speed: float | None = None, hover_speed: float = 5.0
                  ) -> dict[str, Any]:
    """The .plan JSON object of a mission file."""
    flavour = autopilot_named(mf.autopilot)
    items = list(mf.items)
    home = mf.home
    if flavour.home_at_seq0 and items and items[0].seq == 0:
        # the home slot is plannedHomePosition (what a vehicle holds there is its home)
        home = (items[0].lat, items[0].lon, float(items[0].z))
        items = items[1:]
    if home is None:  # plannedHomePosition is required: a downloaded mission without HOME_POSITION
        home = _guess_home(items)
    circles = []
    for it in mf.fence:
        if it.command in (MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION):
            circles.append({"circle": {"center": [_deg(it.x), _deg(it.y)], "radius": it.param1},
                            "inclusion": it.command == MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, "version": 1})
    return {
        "fileType": "Plan",
        "geoFence": {"circles": circles, "polygons": [], "version": 2},
        "groundStation": "rendezvous",
        "mission": {
            "cruiseSpeed": cruise_speed if cruise_speed is not None else default_cruise_speed(items),
            "firmwareType": flavour.firmware_type,
            "hoverSpeed": hover_speed,
            "items": [_qgc_item(it, n + 1) for n, it in enumerate(items)],
            "plannedHomePosition": [home[0], home[1], home[2]],
            "vehicleType": VEHICLE_FIXED_WING,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


def _need(obj: Any, key: str, kind: type | tuple[type, ...], source: str, where: str) -> Any:
    if not isinstance(obj, dict) or key not in obj:
        raise MissionFileError(source, f"{where}{key}", "missing")
    v = obj[key]
    if not isinstance(v, kind) or (isinstance(v, bool) and kind is not bool):
        raise MissionFileError(source, f"{where}{key}", f"expected {getattr(kind, '__name__', kind)}, "
                                                        f"got {type(v).__name__}")
    return v


def read_mission_text(path: str | Path) -> str:
    """A mission file's text (UTF-8, a leading byte order mark dropped), or `MissionFileError`."""
    return read_text(path, MissionFileError).removeprefix("\ufeff")


def _load_json(path: Path) -> Any:
    text = read_mission_text(path)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise MissionFileError(path, None, f"not valid JSON: {exc}") from None


def _num(v: Any, source: str, key: str) -> float:
    if v is None:
        return math.nan
    if not isinstance(v, (int, float)) or isinstance(v, bool):
        raise MissionFileError(source, key, f"expected a number, got {type(v).__name__}")
    return float(v)


def _int_coord(v: float, frame: int) -> int:
    if not math.isfinite(v):
        return 0
    return round(v * 1e7) if frame in GLOBAL_FRAMES else int(v)


def read_qgc_plan(path: str | Path) -> MissionFile:
    """A QGroundControl .plan (SimpleItems; ArduPilot's home restored at seq 0)."""
    p = Path(path)
    src = str(p)
    data = _load_json(p)
    if not isinstance(data, dict) or data.get("fileType") != "Plan":
        raise MissionFileError(src, "fileType", f"expected 'Plan', got {data.get('fileType')!r}"
                               if isinstance(data, dict) else "expected a JSON object")
    if data.get("version") != 1:
        raise MissionFileError(src, "version", f"expected 1, got {data.get('version')!r}")
    mission = _need(data, "mission", dict, src, "")
    if mission.get("version") != 2:
        raise MissionFileError(src, "mission.version", f"expected 2, got {mission.get('version')!r}")
    firmware = mission.get("firmwareType", 0)
    flavour = autopilot_of(firmware if isinstance(firmware, int) else 0)
    raw_home = mission.get("plannedHomePosition")
    home = None
    if raw_home is not None:
        if not (isinstance(raw_home, list) and len(raw_home) == 3):
            raise MissionFileError(src, "mission.plannedHomePosition", "expected [lat, lon, alt]")
        home = tuple(_num(v, src, "mission.plannedHomePosition") for v in raw_home)
    items: list[MissionItem] = []
    for n, j in enumerate(_need(mission, "items", list, src, "mission.")):
        where = f"mission.items[{n}]."
        kind = j.get("type") if isinstance(j, dict) else None
        if kind != "SimpleItem":
            raise MissionFileError(src, f"{where}type", f"expected 'SimpleItem', got {kind!r}")
        params = _need(j, "params", list, src, where)
        if len(params) != 7:
            raise MissionFileError(src, f"{where}params", f"expected 7 values, got {len(params)}")
        pv = [_num(v, src, f"{where}params") for v in params]
        frame = int(_need(j, "frame", int, src, where))
        items.append(MissionItem(seq=len(items), frame=frame, command=int(_need(j, "command", int, src,
                                                                                   where)),
                                 autocontinue=int(bool(_need(j, "autoContinue", bool, src, where))),
                                 param1=pv[0], param2=pv[1], param3=pv[2], param4=pv[3],
                                 x=_int_coord(pv[4], frame), y=_int_coord(pv[5], frame),
                                 z=pv[6] if math.isfinite(pv[6]) else 0.0))
    if items:
        items[0] = MissionItem(**{**asdict(items[0]), "current": 1})
    if flavour.home_at_seq0 and home is not None:
        items = [_home_item(home)] + [it.with_seq(k + 1) for k, it in enumerate(items)]
    fence = []
    geo = data.get("geoFence", {})
    for n, c in enumerate(geo.get("circles", []) if isinstance(geo, dict) else []):
        where = f"geoFence.circles[{n}]"
        try:
            centre, radius = c["circle"]["center"], c["circle"]["radius"]
            lat, lon = float(centre[0]), float(centre[1])
        except (KeyError, TypeError, IndexError, ValueError):
            raise MissionFileError(src, where, "expected {circle: {center: [lat, lon], radius}, "
                                               "inclusion}") from None
        fence.append(MissionItem(seq=len(fence), frame=FRAME_GLOBAL,
                                 command=(MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION if c.get("inclusion")
                                          else MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION),
                                 current=1 if not fence else 0, autocontinue=0, param1=float(radius),
                                 x=round(lat * 1e7), y=round(lon * 1e7),
                                 mission_type=MISSION_TYPE_FENCE))
    return MissionFile(items=items, home=home, autopilot=flavour.name, fence=fence,
                       metadata={"cruiseSpeed": mission.get("cruiseSpeed")}, source=src)


# ------------------------------------------------------------------------------------------------
# QGC WPL 110


def _wpl_coord(v: int, frame: int) -> str:
    return _e7_text(v) if frame in GLOBAL_FRAMES else str(int(v))


def _wpl_line(it: MissionItem) -> str:
    return "\t".join([
        str(it.seq), str(it.current), str(it.frame), str(it.command),
        repr(float(it.param1)), repr(float(it.param2)), repr(float(it.param3)),
        repr(float(it.param4)), _wpl_coord(it.x, it.frame), _wpl_coord(it.y, it.frame),
        repr(float(it.z)), str(it.autocontinue)])


def home_line_item(home: tuple[float, float, float]) -> MissionItem:
    """The line-0 item of a WPL file for a flavour without a home item: home as a NAV_WAYPOINT in
    MAV_FRAME_GLOBAL (AMSL), as Mission Planner writes it."""
    return MissionItem(seq=0, frame=FRAME_GLOBAL, command=CMD_NAV_WAYPOINT, x=round(home[0] * 1e7),
                       y=round(home[1] * 1e7), z=_f32(home[2]))


def _guess_home(items: Sequence[MissionItem]) -> tuple[float, float, float]:
    """Home for a mission written without one: the first positional item, at its altitude when that
    is AMSL, else 0 m (QGroundControl shows it; nothing reads it back as the vehicle's home)."""
    for it in items:
        if it.command < MAV_CMD_NAV_LAST and it.frame in GLOBAL_FRAMES and (it.x or it.y):
            return it.lat, it.lon, float(it.z) if it.frame in AMSL_FRAMES else 0.0
    return 0.0, 0.0, 0.0


def wpl_lines(mf: MissionFile) -> list[MissionItem]:
    """The items of the WPL file of `mf`, line 0 (home) first (see the module docstring)."""
    items = list(mf.items)
    if autopilot_named(mf.autopilot).home_at_seq0 and items and items[0].seq == 0:
        return items
    home = mf.home if mf.home is not None else _guess_home(items)
    return [home_line_item(home)] + [it.with_seq(k + 1) for k, it in enumerate(items)]


def wpl_text(mf: MissionFile | Sequence[MissionItem]) -> str:
    """A QGC WPL 110 file: the header, then line 0 = home, then the mission items."""
    if not isinstance(mf, MissionFile):  # bare items: written as they are (line 0 must be home)
        mf = MissionFile(items=list(mf), autopilot="ardupilot")
    return "\n".join([WPL_HEADER] + [_wpl_line(it) for it in wpl_lines(mf)]) + "\n"


def ardupilot_home(items: Sequence[MissionItem]) -> tuple[float, float, float] | None:
    """Home from ArduPilot's convention: seq 0 a NAV_WAYPOINT in an AMSL frame followed directly by
    another NAV item (our timed missions put a DO_CHANGE_SPEED after their first waypoint)."""
    if (len(items) >= 2 and items[0].seq == 0 and items[0].command == CMD_NAV_WAYPOINT
            and items[0].frame in AMSL_FRAMES and items[1].command < MAV_CMD_NAV_LAST):
        return items[0].lat, items[0].lon, float(items[0].z)
    return None


def read_wpl(path: str | Path, home: tuple[float, float, float] | None = None,
             autopilot: str | None = None) -> MissionFile:
    """A QGC WPL 110 file. Home: the given one, else line 0 (QGroundControl's rule) when it is a
    NAV_WAYPOINT in an AMSL frame. Items: every line; with `autopilot` px4 or generic, the lines
    after line 0, renumbered from 0 (what such a vehicle holds)."""
    p = Path(path)
    src = str(p)
    lines = read_mission_text(p).splitlines()
    if not lines or lines[0].strip() != WPL_HEADER:
        raise MissionFileError(src, "line 1", f"expected the header {WPL_HEADER!r}")
    items = []
    for n, line in enumerate(lines[1:], start=2):
        if not line.strip() or line.startswith("#"):
            continue
        a = line.split()
        if len(a) != 12:
            raise MissionFileError(src, f"line {n}", f"expected 12 tab-separated fields, got {len(a)}")
        try:
            frame = int(a[2])
            items.append(MissionItem(seq=int(a[0]), current=int(a[1]), frame=frame, command=int(a[3]),
                                     param1=float(a[4]), param2=float(a[5]), param3=float(a[6]),
                                     param4=float(a[7]), x=_int_coord(float(a[8]), frame),
                                     y=_int_coord(float(a[9]), frame), z=float(a[10]),
                                     autocontinue=int(a[11])))
        except ValueError as exc:
            raise MissionFileError(src, f"line {n}", f"bad number ({exc})") from None
    items.sort(key=lambda it: it.seq)
    line0 = items[0] if items else None
    if home is None and line0 is not None and line0.command == CMD_NAV_WAYPOINT \
            and line0.frame in AMSL_FRAMES:
        home = (line0.lat, line0.lon, float(line0.z))
    if autopilot is not None:
        try:
            flavour = autopilot_named(autopilot)
        except ValueError as exc:
            raise MissionFileError(src, "autopilot", str(exc)) from None
        if not flavour.home_at_seq0 and items:
            items = [it.with_seq(k) for k, it in enumerate(items[1:])]
            if items and not any(it.current for it in items):
                items[0] = replace(items[0], current=1)
    return MissionFile(items=items, home=home, autopilot=autopilot, source=src)


# ------------------------------------------------------------------------------------------------
# .mission.json


def mission_json_dict(mf: MissionFile) -> dict[str, Any]:
    out: dict[str, Any] = {
        "format": MISSION_FORMAT,
        "autopilot": mf.autopilot,
        "home": None if mf.home is None else {"lat": mf.home[0], "lon": mf.home[1], "alt": mf.home[2]},
        "items": [asdict(it) for it in mf.items],
        "fence": [asdict(it) for it in mf.fence],
        "planned": list(mf.planned),
    }
    for k, v in mf.metadata.items():
        out.setdefault(k, v)
    return out


def _json_item(d: Any, src: str, where: str, mission_type: int) -> MissionItem:
    if not isinstance(d, dict):
        raise MissionFileError(src, where, "expected an object of MISSION_ITEM_INT fields")
    vals: dict[str, Any] = {}
    for name in ITEM_FIELDS:
        if name not in d:
            if name == "mission_type":
                vals[name] = mission_type
                continue
            raise MissionFileError(src, f"{where}.{name}", "missing")
        v = d[name]
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            raise MissionFileError(src, f"{where}.{name}", f"expected a number, got {type(v).__name__}")
        if name in ("seq", "frame", "command", "current", "autocontinue", "x", "y", "mission_type"):
            if float(v) != int(v):
                raise MissionFileError(src, f"{where}.{name}", f"expected an integer, got {v}")
            v = int(v)
        else:
            v = float(v)
        vals[name] = v
    return MissionItem(**vals)


def read_mission_json(path: str | Path) -> MissionFile:
    p = Path(path)
    src = str(p)
    data = _load_json(p)
    if not isinstance(data, dict) or data.get("format") != MISSION_FORMAT:
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise MissionFileError(src, "format", f"expected {MISSION_FORMAT!r}, got {got!r}")
    items = [_json_item(d, src, f"items[{n}]", MISSION_TYPE_MISSION)
             for n, d in enumerate(_need(data, "items", list, src, ""))]
    fence = [_json_item(d, src, f"fence[{n}]", MISSION_TYPE_FENCE)
             for n, d in enumerate(data.get("fence") or [])]
    home = None
    if data.get("home") is not None:
        h = _need(data, "home", dict, src, "")
        home = tuple(_num(_need(h, k, (int, float), src, "home."), src, f"home.{k}")
                     for k in ("lat", "lon", "alt"))
    known = {"format", "autopilot", "home", "items", "fence", "planned"}
    return MissionFile(items=sorted(items, key=lambda it: it.seq), home=home,
                       autopilot=data.get("autopilot"), fence=fence,
                       planned=list(data.get("planned") or []),
                       metadata={k: v for k, v in data.items() if k not in known}, source=src)


# ------------------------------------------------------------------------------------------------
# the registry of formats


class MissionFormat:
    """One mission file format: its name (`--format`), the suffix export writes, the suffixes it
    reads, whether it holds a fence, its writer and its reader."""

    name: str = ""
    suffix: str = ""
    reads: tuple[str, ...] = ()
    has_fence: bool = False
    description: str = ""

    def text(self, mf: MissionFile, cruise_speed: float | None = None) -> str:
        raise NotImplementedError

    def read(self, path: str | Path, home: tuple[float, float, float] | None = None,
             autopilot: str | None = None) -> MissionFile:
        raise NotImplementedError


class QgcPlanFormat(MissionFormat):
    name, suffix, reads, has_fence = "qgc", ".plan", (".plan",), True
    description = "QGroundControl .plan"

    def text(self, mf: MissionFile, cruise_speed: float | None = None) -> str:
        return json.dumps(qgc_plan_dict(mf, cruise_speed), indent=2) + "\n"

    def read(self, path: str | Path, home: tuple[float, float, float] | None = None,
             autopilot: str | None = None) -> MissionFile:
        return read_qgc_plan(path)


class WplFormat(MissionFormat):
    name, suffix, reads, has_fence = "wpl", ".waypoints", (".waypoints", ".txt", ".wpl"), False
    description = "QGC WPL 110 (.waypoints)"

    def text(self, mf: MissionFile, cruise_speed: float | None = None) -> str:
        return wpl_text(mf)

    def read(self, path: str | Path, home: tuple[float, float, float] | None = None,
             autopilot: str | None = None) -> MissionFile:
        return read_wpl(path, home, autopilot)


class MissionJsonFormat(MissionFormat):
    name, suffix, reads, has_fence = "json", ".mission.json", (".json",), True
    description = "rendezvous mission JSON"

    def text(self, mf: MissionFile, cruise_speed: float | None = None) -> str:
        return json.dumps(mission_json_dict(mf), indent=1) + "\n"

    def read(self, path: str | Path, home: tuple[float, float, float] | None = None,
             autopilot: str | None = None) -> MissionFile:
        return read_mission_json(path)


FORMAT_REGISTRY: dict[str, MissionFormat] = {f.name: f for f in (QgcPlanFormat(), WplFormat(),
                                                                  MissionJsonFormat())}
FORMATS = {name: f.suffix for name, f in FORMAT_REGISTRY.items()}  # name -> the suffix export writes
MISSION_SUFFIXES = tuple(f.suffix for f in FORMAT_REGISTRY.values())


def mission_format(name: str) -> MissionFormat:
    """The format called `name` (`ValueError` naming the choices otherwise)."""
    try:
        return FORMAT_REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown format {name!r}; expected one of {tuple(FORMAT_REGISTRY)}") from None


def format_of(path: str | Path) -> str:
    """The name of the format a file is read as, from its suffix."""
    name = Path(path).name.lower()
    for f in FORMAT_REGISTRY.values():
        if name.endswith(f.reads):
            return f.name
    known = ", ".join(f.suffix for f in FORMAT_REGISTRY.values())
    raise MissionFileError(path, None, f"unknown mission file type: expected {known}")


def mission_file_text(mf: MissionFile, fmt: str, cruise_speed: float | None = None) -> str:
    return mission_format(fmt).text(mf, cruise_speed)


def write_mission_file(path: str | Path, mf: MissionFile, fmt: str | None = None,
                       cruise_speed: float | None = None) -> Path:
    """Write `mf` as `fmt` (default: from the file name), atomically."""
    from rendezvous.infra.output import write_text_atomic

    p = Path(path)
    write_text_atomic(p, mission_file_text(mf, fmt or format_of(p), cruise_speed))
    return p


def read_mission_file(path: str | Path, home: tuple[float, float, float] | None = None,
                      autopilot: str | None = None) -> MissionFile:
    """Any registered format, by file name (`autopilot`: see `read_wpl`)."""
    return mission_format(format_of(path)).read(path, home, autopilot)
