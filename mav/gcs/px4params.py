"""Read (and, by the operator's choice, set) the PX4 parameters a fixed-wing mission depends on.

`read_px4_params(vehicle)` asks the vehicle for the parameters of
`rendezvous.mav.missions.px4.Px4Params` (PARAM_REQUEST_READ, integers decoded from PX4's bytewise
encoding); `set_px4_param` sends PARAM_SET and waits for the vehicle to report the new value.
Each opens its own link: PX4 answers one fixed ground-station address, so this runs before
(or after) the upload, never beside it.
"""

from __future__ import annotations

import struct
import time
from typing import Any

from rendezvous.mav.gcs.protocol import MavlinkLink, wait_heartbeat
from rendezvous.mav.links import mavlink_module
from rendezvous.mav.missions.px4 import Px4Params

INT_TYPES = (1, 2, 3, 4, 5, 6)  # MAV_PARAM_TYPE_UINT8 .. INT32
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9


def decode_param(msg: Any) -> float | int:
    """A PARAM_VALUE's value: PX4 sends integers bytewise in the float field."""
    if msg.param_type in INT_TYPES:
        return struct.unpack("<i", struct.pack("<f", msg.param_value))[0]
    return float(msg.param_value)


def encode_param(value: float | int) -> tuple[float, int]:
    """(param_value, param_type) for PARAM_SET, integers bytewise as PX4 expects."""
    if isinstance(value, int):
        return struct.unpack("<f", struct.pack("<i", value))[0], MAV_PARAM_TYPE_INT32
    return float(value), MAV_PARAM_TYPE_REAL32


def _wait_value(channel: Any, name: str, timeout: float) -> float | int | None:
    def got() -> bool:
        m = channel.latest.get("PARAM_VALUE")
        return m is not None and m.param_id == name

    if channel.wait_for(got, timeout):
        return decode_param(channel.latest.pop("PARAM_VALUE"))
    return None


def read_params(vehicle: Any, names: list[str], timeout: float = 10.0, signing: Any = None
                ) -> dict[str, float | int | None]:
    """The values of `names` on `vehicle` (rendezvous.mav.gcs.vehicles.Vehicle); None if unanswered."""
    ml = mavlink_module()
    link = MavlinkLink(vehicle.link, signing=signing).open()
    try:
        channel = link.channel(vehicle.system_id, vehicle.component_id)
        wait_heartbeat(channel, timeout, vehicle.label)
        out: dict[str, float | int | None] = {}
        for name in names:
            value = None
            for _ in range(4):
                channel.latest.pop("PARAM_VALUE", None)
                channel.send(ml.MAVLink_param_request_read_message(vehicle.system_id, vehicle.component_id,
                                                                   name.encode(), -1))
                value = _wait_value(channel, name, 0.5)
                if value is not None:
                    break
            out[name] = value
        return out
    finally:
        link.close()


def read_px4_params(vehicle: Any, timeout: float = 10.0, signing: Any = None) -> Px4Params:
    return Px4Params.from_values(read_params(vehicle, list(Px4Params.NAMES.values()), timeout, signing))


def set_px4_param(vehicle: Any, name: str, value: float | int, timeout: float = 10.0,
                  signing: Any = None) -> bool:
    """PARAM_SET `name` = `value`; True once the vehicle reports that value."""
    ml = mavlink_module()
    is_int = isinstance(value, int)
    wire, kind = encode_param(value)
    link = MavlinkLink(vehicle.link, signing=signing).open()
    try:
        channel = link.channel(vehicle.system_id, vehicle.component_id)
        wait_heartbeat(channel, timeout, vehicle.label)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            channel.latest.pop("PARAM_VALUE", None)
            channel.send(ml.MAVLink_param_set_message(vehicle.system_id, vehicle.component_id,
                                                      name.encode(), wire, kind))
            got = _wait_value(channel, name, 0.5)
            if got is not None and (got == value if is_int else abs(float(got) - float(value)) < 1e-6):
                return True
        return False
    finally:
        link.close()
