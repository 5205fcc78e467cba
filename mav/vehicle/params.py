"""The vehicle side of the MAVLink parameter protocol, as a transport-agnostic state machine.

A `ParameterTable` holds named parameters (`Param`: value, MAV_PARAM_TYPE, range, read-only) in a
fixed order (their index); `on_set(name, value)` tells the owner a value changed, so each
parameter acts on what it names. `ParameterServer` answers the protocol through a `send(msg)`
callback, like `rendezvous.mav.vehicle.mission_server.MissionServer`:

- PARAM_REQUEST_LIST -> every PARAM_VALUE in index order, `burst` per `tick(now)` (ArduPilot
  streams its list too; a client re-requests what it missed by index);
- PARAM_REQUEST_READ (by name, or by index when param_index >= 0) -> that PARAM_VALUE; an unknown
  name or index is not answered (as ArduPilot does);
- PARAM_SET -> the value is stored when it is inside the range and the parameter is writable, and
  PARAM_VALUE with the value now held is sent either way (a refused set reads back unchanged, which
  is how a ground station sees the refusal); `on_reject(text)` gets the reason (the endpoint sends it
  as STATUSTEXT). Integer types are rounded; a parameter may list the only values it takes.

Values travel as floats (ArduPilot's convention, `MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST`),
not byte-wise.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rendezvous.mav.links import mavlink_module

INTEGER_TYPES = frozenset({mavlink2.MAV_PARAM_TYPE_UINT8, mavlink2.MAV_PARAM_TYPE_INT8,
                           mavlink2.MAV_PARAM_TYPE_UINT16, mavlink2.MAV_PARAM_TYPE_INT16,
                           mavlink2.MAV_PARAM_TYPE_UINT32, mavlink2.MAV_PARAM_TYPE_INT32})
HANDLED = frozenset({"PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"})


@dataclass
class Param:
    name: str  # at most 16 characters
    value: float
    type: int = mavlink2.MAV_PARAM_TYPE_REAL32
    lo: float = -math.inf
    hi: float = math.inf
    read_only: bool = False
    doc: str = ""  # what the vehicle does with it
    values: tuple[float, ...] = ()  # the only values accepted (empty: any in lo..hi)


SetHook = Callable[[str, float], None]


class ParameterTable:
    """Named parameters in index order (see the module docstring)."""

    def __init__(self, params: list[Param], on_set: SetHook | None = None) -> None:
        self._params = list(params)
        self._index = {p.name: i for i, p in enumerate(self._params)}
        if len(self._index) != len(self._params):
            raise ValueError("parameter names must be unique")
        for p in self._params:
            if len(p.name) > 16:
                raise ValueError(f"parameter name {p.name!r} is longer than 16 characters")
        self.on_set = on_set

    def __len__(self) -> int:
        return len(self._params)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def names(self) -> list[str]:
        return [p.name for p in self._params]

    def param(self, key: str | int) -> Param | None:
        """The parameter by name or index (None if there is none)."""
        if isinstance(key, int):
            return self._params[key] if 0 <= key < len(self._params) else None
        i = self._index.get(key)
        return None if i is None else self._params[i]

    def index(self, name: str) -> int:
        return self._index[name]

    def __getitem__(self, name: str) -> float:
        return self._params[self._index[name]].value

    def set(self, name: str, value: float) -> str | None:
        """Store `value`; None when done, else why it was refused (the value is kept)."""
        p = self.param(name)
        if p is None:
            return f"no parameter {name}"
        if not math.isfinite(value):
            return f"{name}: {value} is not a number"
        if p.type in INTEGER_TYPES:
            value = float(round(value))
        if p.read_only and value != p.value:
            return f"{name} is read-only"
        if not p.lo <= value <= p.hi:
            return f"{name}: {value:g} outside {p.lo:g}..{p.hi:g}"
        if p.values and value not in p.values:
            return f"{name}: {value:g} is not one of {', '.join(f'{v:g}' for v in p.values)}"
        changed = value != p.value
        p.value = float(value)
        if changed and self.on_set is not None:
            self.on_set(name, p.value)
        return None


class ParameterServer:
    """PARAM_* messages for one vehicle component (see the module docstring)."""

    def __init__(self, table: ParameterTable, system_id: int, component_id: int = 1,
                 send: Callable[[Any], None] | None = None, burst: int = 50,
                 on_reject: Callable[[str], None] | None = None) -> None:
        self.table = table
        self.system_id = system_id
        self.component_id = component_id
        self.send: Callable[[Any], None] = send or (lambda msg: None)
        self.burst = burst
        self.on_reject = on_reject
        self._ml = mavlink_module()
        self._queue: list[int] = []
        self.sets = 0
        self.refused = 0

    def handle(self, msg: Any, now: float) -> bool:
        """Process one received message; True if it was a parameter message for us."""
        kind = msg.get_type()
        if kind not in HANDLED:
            return False
        if msg.target_system != self.system_id or msg.target_component not in (0, self.component_id):
            return False
        if kind == "PARAM_REQUEST_LIST":
            self._queue = list(range(len(self.table)))
            self.tick(now)
        elif kind == "PARAM_REQUEST_READ":
            index = int(msg.param_index)
            key: str | int = index if index >= 0 else _name(msg.param_id)
            p = self.table.param(key)
            if p is not None:
                self._send_value(p.name)
        else:
            name = _name(msg.param_id)
            if name not in self.table:
                self.refused += 1
                if self.on_reject is not None:
                    self.on_reject(f"no parameter {name}")
                return True
            why = self.table.set(name, float(msg.param_value))
            if why is None:
                self.sets += 1
            else:
                self.refused += 1
                if self.on_reject is not None:
                    self.on_reject(why)
            self._send_value(name)
        return True

    def tick(self, now: float) -> None:
        """Send the next part of a requested list."""
        if not self._queue:
            return
        part, self._queue = self._queue[:self.burst], self._queue[self.burst:]
        names = self.table.names()
        for i in part:
            self._send_value(names[i])

    @property
    def streaming(self) -> bool:
        return bool(self._queue)

    def _send_value(self, name: str) -> None:
        p = self.table.param(name)
        assert p is not None
        self.send(self._ml.MAVLink_param_value_message(p.name.encode("ascii"), float(p.value), p.type,
                                                       len(self.table), self.table.index(name)))


def _name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]
