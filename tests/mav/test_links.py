"""Connection strings: parsing, defaults, errors, the MAVSDK translation (checked by MAVSDK itself)
and opening real pymavlink connections on loopback."""

from __future__ import annotations

import socket

import pytest
from rendezvous.mav.links import Link, LinkError, LinkOpenError, mavlink2, open_mavlink, parse_link

from rendezvous.testing.network import free_port


@pytest.mark.parametrize("text, expected", [
    ("udpin:127.0.0.1:14550", Link("udpin", "127.0.0.1", 14550)),
    ("udpin:0.0.0.0:14550", Link("udpin", "0.0.0.0", 14550)),
    ("udpin:14550", Link("udpin", "127.0.0.1", 14550)),
    ("udp:localhost:14550", Link("udpin", "127.0.0.1", 14550)),
    ("udpout:127.0.0.1:14560", Link("udpout", "127.0.0.1", 14560)),
    ("udpout:14560", Link("udpout", "127.0.0.1", 14560)),
    ("udpout:sitl.local:14560", Link("udpout", "sitl.local", 14560)),
    ("tcp:127.0.0.1:5760", Link("tcp", "127.0.0.1", 5760)),
    ("tcpin:127.0.0.1:5760", Link("tcpin", "127.0.0.1", 5760)),
    ("/dev/ttyUSB0", Link("serial", device="/dev/ttyUSB0", baud=115200)),
    ("/dev/ttyUSB0:57600", Link("serial", device="/dev/ttyUSB0", baud=57600)),
    ("/dev/ttyACM0,921600", Link("serial", device="/dev/ttyACM0", baud=921600)),
    ("serial:/dev/serial/by-id/usb-ArduPilot:115200",
     Link("serial", device="/dev/serial/by-id/usb-ArduPilot", baud=115200)),
    ("COM3:57600", Link("serial", device="COM3", baud=57600)),
])
def test_parse(text, expected):
    assert parse_link(text) == expected


def test_baud_override_and_canonical_key():
    assert parse_link("/dev/ttyUSB0:57600", baud=115200).baud == 115200
    assert parse_link("udpout:localhost:14560").key == parse_link("udpout:127.0.0.1:14560").key
    assert str(parse_link("udpin:14550")) == "udpin:127.0.0.1:14550"


@pytest.mark.parametrize("text, fragment", [
    ("", "expected a connection string"),
    ("udpout:127.0.0.1:99999", "port must be an integer 0..65535"),
    ("udpout:127.0.0.1:port", "port must be an integer"),
    ("udpout:127.0.0.1:0", "port 0 can only be listened on"),
    ("udpout:bad_host!:14560", "neither an IP address nor a host name"),
    ("/dev/ttyUSB0:fast", "baud rate must be an integer"),
    ("/dev/ttyUSB0:12345", "unusual baud rate 12345"),
    ("http://127.0.0.1:14550", "is not a connection string"),
])
def test_errors_name_the_source_and_key(text, fragment):
    with pytest.raises(LinkError) as exc:
        parse_link(text, "vehicles.toml", "vehicles[0].connection")
    msg = str(exc.value)
    assert msg.startswith("vehicles.toml: vehicles[0].connection: ")
    assert fragment in msg


@pytest.mark.parametrize("text, url", [
    ("udpin:127.0.0.1:24911", "udpin://127.0.0.1:24911"),
    ("udpout:127.0.0.1:24912", "udpout://127.0.0.1:24912"),
    ("tcp:127.0.0.1:24913", "tcpout://127.0.0.1:24913"),
    ("tcpin:127.0.0.1:24914", "tcpin://127.0.0.1:24914"),
    ("/dev/ttyUSB0:57600", "serial:///dev/ttyUSB0:57600"),
])
def test_mavsdk_translation(text, url):
    assert parse_link(text).mavsdk_url() == url


def test_mavsdk_accepts_the_translated_urls():
    """MAVSDK itself parses every translated network URL (a bad URL gives CONNECTION_URL_INVALID)."""
    from rendezvous.mav.gcs.mavsdk_backend import quiet_mavsdk

    quiet_mavsdk()
    from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk

    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        free = [free_port(), free_port()]
        for text in (f"udpin:127.0.0.1:{free[0]}", f"udpout:127.0.0.1:{free[1]}"):
            assert m.add_any_connection(parse_link(text).mavsdk_url()) == ConnectionResult.SUCCESS
        assert m.add_any_connection("udpin://:1") == ConnectionResult.CONNECTION_URL_INVALID
    finally:
        m.destroy()


def test_open_udp_connections_talk_mavlink2():
    mavutil = mavlink2()
    assert mavutil.mavlink.WIRE_PROTOCOL_VERSION == "2.0"
    server = open_mavlink(parse_link("udpin:127.0.0.1:0"), source_system=1, source_component=1)
    try:
        port = server.port.getsockname()[1]
        client = open_mavlink(parse_link(f"udpout:127.0.0.1:{port}"))
        try:
            client.mav.mission_request_list_send(1, 1, 1)  # mission_type is a MAVLink 2 extension
            msg = server.recv_match(type="MISSION_REQUEST_LIST", blocking=True, timeout=2)
            assert msg is not None and msg.mission_type == 1 and msg.get_srcSystem() == 255
        finally:
            client.close()
    finally:
        server.close()


def test_open_failure_is_a_link_open_error():
    port = free_port(socket.SOCK_STREAM)  # nothing listens there now
    with pytest.raises(LinkOpenError, match="cannot open tcp:127.0.0.1"):
        open_mavlink(parse_link(f"tcp:127.0.0.1:{port}"))
    with pytest.raises(LinkOpenError, match="/dev/ttyNOSUCH"):
        open_mavlink(parse_link("/dev/ttyNOSUCH:57600"))
