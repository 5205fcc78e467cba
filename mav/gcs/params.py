"""Vehicle parameters over MAVLink: read by name (PARAM_REQUEST_READ), set (PARAM_SET).

Works on a `rendezvous.mav.gcs.protocol.Channel` (PARAM_VALUE messages are queued there). Every
request of a batch goes out at once and is re-sent, for the names still unanswered, every
`resend` seconds up to `tries` times; a vehicle that answers none within the first round is
taken as one without parameters (our own SITL vehicles), so asking costs at most
`resend * tries` seconds. A parameter the vehicle does not have is simply absent from the result.
`read_airspeed_band` is ArduPlane's AIRSPEED_MIN..AIRSPEED_MAX as an `AirspeedBand`.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink
from rendezvous.mav.links import mavlink_module
from rendezvous.mav.missions.airspeed import AirspeedBand

AIRSPEED_PARAMS = ("AIRSPEED_MIN", "AIRSPEED_MAX")
# parameters a mission must leave as they were (a ground-speed DO_CHANGE_SPEED sets MIN_GROUNDSPEED)
MISSION_SENSITIVE = ("MIN_GROUNDSPEED", "AIRSPEED_CRUISE", "AIRSPEED_MIN", "AIRSPEED_MAX",
                     "WP_RADIUS", "WP_LOITER_RAD", "THR_MAX", "TRIM_THROTTLE")


def _name(msg: Any) -> str:
    pid = msg.param_id
    if isinstance(pid, bytes):
        pid = pid.decode("ascii", "replace")
    return str(pid).rstrip("\x00")


def read_params(channel: Any, names: Iterable[str], resend: float = 0.3, tries: int = 3,
                patience: float = 3.0) -> dict[str, float]:
    """The values of `names` the vehicle on `channel` reports (absent: not answered).

    Once the vehicle has answered one request, the others are re-sent for up to `patience` s."""
    ml = mavlink_module()
    wanted = list(dict.fromkeys(names))
    got: dict[str, float] = {}
    types = frozenset({"PARAM_VALUE"})
    first = time.monotonic()
    sent = 0
    while len(got) < len(wanted):
        now = time.monotonic()
        limit = first + (patience if got else resend * tries)
        if now >= limit:
            break
        for n in wanted:
            if n not in got:
                channel.send(ml.MAVLink_param_request_read_message(channel.system_id, channel.component_id,
                                                                   n.encode("ascii"), -1))
        sent += 1
        deadline = min(time.monotonic() + resend, limit)
        while len(got) < len(wanted):
            msg = channel.recv(types, deadline - time.monotonic())
            if msg is None:
                break
            name = _name(msg)
            if name in wanted:
                got[name] = float(msg.param_value)
    return got


def set_param(channel: Any, name: str, value: float, resend: float = 0.5, tries: int = 6) -> float:
    """PARAM_SET until the vehicle echoes the parameter; its new value (RuntimeError if never)."""
    ml = mavlink_module()
    types = frozenset({"PARAM_VALUE"})
    for _ in range(tries):
        channel.send(ml.MAVLink_param_set_message(channel.system_id, channel.component_id,
                                                  name.encode("ascii"), float(value),
                                                  mavlink.MAV_PARAM_TYPE_REAL32))
        deadline = time.monotonic() + resend
        while (left := deadline - time.monotonic()) > 0:
            msg = channel.recv(types, left, lambda m: _name(m) == name)
            if msg is not None:
                return float(msg.param_value)
    raise RuntimeError(f"system {channel.system_id}: no PARAM_VALUE for {name} after setting it")


def read_airspeed_band(channel: Any) -> AirspeedBand | None:
    """ArduPlane's AIRSPEED_MIN..AIRSPEED_MAX (None: the vehicle has no such parameters)."""
    values = read_params(channel, AIRSPEED_PARAMS)
    if not all(n in values for n in AIRSPEED_PARAMS):
        return None
    return AirspeedBand(values["AIRSPEED_MIN"], values["AIRSPEED_MAX"])
