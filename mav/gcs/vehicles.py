"""The vehicles file: which connection and MAVLink system id each UAV of the scenario is reached on.

```toml
[[vehicles]]
uav = 1                                  # UAV id in the scenario
connection = "udpout:127.0.0.1:14560"    # pymavlink-style (rendezvous.mav.links); MAVSDK gets it translated
system_id = 1
# optional:
component_id = 1                         # the autopilot's component (default 1)
baud = 57600                             # serial links only
autopilot = "ardupilot"                  # ardupilot | px4 | generic (default: --autopilot / detected)
name = "left wing"
```

Several vehicles may share one connection (same string): they must then have different system
ids. The reader is strict like the scenario reader: unknown keys are rejected, every error names
the file and the dotted key. `vehicles_toml` / `save_vehicles` write the same format (the SITL
fleet writes the file that matches its endpoints).
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from rendezvous.mav.links import Link, LinkError, parse_link
from rendezvous.mav.missions.items import AUTOPILOTS

from rendezvous.infra.errors import InputError, ScenarioError
from rendezvous.infra.output import write_text_atomic
from rendezvous.infra.tomlreader import TableReader


class VehiclesError(InputError):
    """A vehicles file is unreadable, misspelt or inconsistent."""


@dataclass(frozen=True)
class Vehicle:
    uav: int
    connection: str  # as written in the file
    link: Link
    system_id: int
    component_id: int = 1
    autopilot: str | None = None
    name: str | None = None

    @property
    def label(self) -> str:
        """How messages name this vehicle: `UAV 3 (system 3 on udpout:127.0.0.1:14562)`."""
        extra = f" {self.name!r}" if self.name else ""
        return f"UAV {self.uav}{extra} (system {self.system_id} on {self.connection})"


def _vehicle(r: TableReader) -> Vehicle:
    uav = r.integer("uav", minimum=0)
    connection = r.string("connection")
    baud = r.integer("baud", None) if r.has("baud") else None
    try:
        link = parse_link(connection, r.source, r.key("connection"), baud=baud)
    except LinkError as exc:
        raise VehiclesError(exc.source, exc.key, exc.message) from None
    if baud is not None and link.kind != "serial":
        raise VehiclesError(r.source, r.key("baud"), f"only serial links have a baud rate ({connection!r} "
                                                     "is a network link)")
    system_id = r.integer("system_id", minimum=1, maximum=255)
    component_id = r.integer("component_id", 1, minimum=1, maximum=255)
    autopilot = r.string("autopilot", None, choices=AUTOPILOTS) if r.has("autopilot") else None
    name = r.string("name", None) if r.has("name") else None
    return Vehicle(uav=uav, connection=connection, link=link, system_id=system_id,
                   component_id=component_id, autopilot=autopilot, name=name)


def vehicles_from_dict(data: dict, source: str | Path = "<vehicles>") -> list[Vehicle]:
    """Validate a parsed vehicles TOML document."""
    try:
        root = TableReader(data, source)
        tables = root.array_of_tables("vehicles")
        vehicles = []
        for t in tables:
            vehicles.append(_vehicle(t))
            t.finish()
        root.finish()
    except ScenarioError as exc:
        raise VehiclesError(exc.source, exc.key, exc.message) from None
    if not vehicles:
        raise VehiclesError(source, "vehicles", "no vehicles: expected at least one [[vehicles]] table")
    seen_uav: dict[int, int] = {}
    seen_sys: dict[tuple[str, int], int] = {}
    for i, v in enumerate(vehicles):
        if v.uav in seen_uav:
            raise VehiclesError(source, f"vehicles[{i}].uav", f"UAV {v.uav} is already given in "
                                                              f"vehicles[{seen_uav[v.uav]}]")
        seen_uav[v.uav] = i
        k = (v.link.key, v.system_id)
        if k in seen_sys:
            raise VehiclesError(source, f"vehicles[{i}].system_id",
                                f"system {v.system_id} on {v.connection} is already vehicles[{seen_sys[k]}]: "
                                "vehicles sharing a connection need different system ids")
        seen_sys[k] = i
    return vehicles


def load_vehicles(path: str | Path) -> list[Vehicle]:
    """Read and validate a vehicles file; errors name the file and the key."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8").removeprefix("\ufeff")
    except FileNotFoundError:
        raise VehiclesError(path, None, "no such file") from None
    except UnicodeDecodeError:
        raise VehiclesError(path, None, "expected a UTF-8 text file (TOML)") from None
    except OSError as exc:
        raise VehiclesError(path, None, f"cannot read: {exc.strerror or exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise VehiclesError(path, None, f"not valid TOML: {exc}") from None
    return vehicles_from_dict(data, path)


def find_vehicle(vehicles: Iterable[Vehicle], uav: int) -> Vehicle | None:
    for v in vehicles:
        if v.uav == uav:
            return v
    return None


def _toml_str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def vehicles_toml(vehicles: Iterable[Vehicle | tuple[int, str, int]], comment: str | None = None) -> str:
    """The vehicles file for these vehicles (`Vehicle`s or `(uav, connection, system_id)` tuples)."""
    lines = []
    if comment:
        lines += [f"# {line}" for line in comment.splitlines()]
        lines.append("")
    for v in vehicles:
        if isinstance(v, tuple):
            uav, connection, system_id = v
            v = Vehicle(uav=uav, connection=connection, link=parse_link(connection), system_id=system_id)
        lines.append("[[vehicles]]")
        lines.append(f"uav = {v.uav}")
        lines.append(f"connection = {_toml_str(v.connection)}")
        lines.append(f"system_id = {v.system_id}")
        if v.component_id != 1:
            lines.append(f"component_id = {v.component_id}")
        if v.link.kind == "serial":
            lines.append(f"baud = {v.link.baud}")
        if v.autopilot:
            lines.append(f"autopilot = {_toml_str(v.autopilot)}")
        if v.name:
            lines.append(f"name = {_toml_str(v.name)}")
        lines.append("")
    return "\n".join(lines)


def save_vehicles(path: str | Path, vehicles: Iterable[Vehicle | tuple[int, str, int]],
                  comment: str | None = None) -> None:
    """Write a vehicles file atomically."""
    write_text_atomic(path, vehicles_toml(vehicles, comment))
