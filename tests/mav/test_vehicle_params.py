"""The vehicle-side parameter protocol, message by message: list, read by name and index, set
within range, refusals read back unchanged, integer rounding, the owner's hook."""

from __future__ import annotations

from rendezvous.mav.links import mavlink_module
from rendezvous.mav.vehicle.params import Param, ParameterServer, ParameterTable

ml = mavlink_module()
SYS = 3


def wire(msg):
    tx = ml.MAVLink(None, srcSystem=255, srcComponent=190)
    return ml.MAVLink(None).parse_buffer(msg.pack(tx))[0]


def make(burst=2):
    changed, sent, rejected = [], [], []
    table = ParameterTable([Param("AIRSPEED_CRUISE", 30.0, 9, 5.0, 100.0),
                            Param("WP_RADIUS", 90.0, 4, 1.0, 32767.0),
                            Param("FENCE_ACTION", 1.0, 2, 0.0, 7.0, values=(0.0, 1.0, 6.0, 7.0)),
                            Param("MAV_SYSID", 3.0, 4, 1.0, 255.0, read_only=True)],
                           on_set=lambda name, value: changed.append((name, value)))
    server = ParameterServer(table, SYS, 1, sent.append, burst=burst, on_reject=rejected.append)
    return table, server, sent, changed, rejected


def test_list_read_and_set():
    table, server, sent, changed, rejected = make()
    assert server.handle(wire(ml.MAVLink_param_request_list_message(SYS, 1)), 0.0)
    assert len(sent) == 2 and server.streaming  # a burst now, the rest on the next ticks
    server.tick(0.1)
    assert [m.param_index for m in sent] == [0, 1, 2, 3] and {m.param_count for m in sent} == {4}
    assert [m.param_id for m in sent] == ["AIRSPEED_CRUISE", "WP_RADIUS", "FENCE_ACTION", "MAV_SYSID"]
    sent.clear()
    server.handle(wire(ml.MAVLink_param_request_read_message(SYS, 1, b"WP_RADIUS", -1)), 1.0)
    server.handle(wire(ml.MAVLink_param_request_read_message(SYS, 1, b"", 0)), 1.0)
    server.handle(wire(ml.MAVLink_param_request_read_message(SYS, 1, b"NOPE", -1)), 1.0)  # not answered
    assert [(m.param_id, m.param_value) for m in sent] == [("WP_RADIUS", 90.0), ("AIRSPEED_CRUISE", 30.0)]
    sent.clear()
    server.handle(wire(ml.MAVLink_param_set_message(SYS, 1, b"WP_RADIUS", 42.4, 4)), 2.0)
    assert sent[-1].param_value == 42.0 and table["WP_RADIUS"] == 42.0  # an integer type: rounded
    assert changed == [("WP_RADIUS", 42.0)]


def test_refused_sets_read_back_unchanged():
    table, server, sent, changed, rejected = make()
    for name, value in ((b"AIRSPEED_CRUISE", 500.0), (b"FENCE_ACTION", 3.0), (b"MAV_SYSID", 9.0)):
        server.handle(wire(ml.MAVLink_param_set_message(SYS, 1, name, value, 9)), 0.0)
    assert [m.param_value for m in sent] == [30.0, 1.0, 3.0]
    assert changed == [] and len(rejected) == 3 and "read-only" in rejected[-1]
    server.handle(wire(ml.MAVLink_param_set_message(SYS, 1, b"UNKNOWN", 1.0, 9)), 0.0)
    assert len(sent) == 3 and "no parameter UNKNOWN" in rejected[-1]
    assert not server.handle(wire(ml.MAVLink_param_request_list_message(SYS + 1, 1)), 0.0)  # not ours
