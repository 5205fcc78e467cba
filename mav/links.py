"""MAVLink connection strings: parse the pymavlink-style forms, translate them for MAVSDK, open them.

Accepted forms (as in a vehicles file or on the command line):

- `udpin:HOST:PORT`  listen on HOST:PORT (the vehicle sends to us); `udpin:PORT` binds 127.0.0.1.
  `udp:HOST:PORT` is pymavlink's alias for udpin.
- `udpout:HOST:PORT` send to HOST:PORT (the vehicle listens there, e.g. our SITL vehicles);
  `udpout:PORT` means 127.0.0.1.
- `tcp:HOST:PORT`    connect to a TCP server (ArduPilot SITL's 5760); `tcpin:HOST:PORT` listen.
- serial ports: `/dev/ttyUSB0`, `/dev/ttyUSB0:57600`, `/dev/ttyUSB0,57600` (MAVProxy style),
  `serial:/dev/ttyACM0:115200`, `COM3`, `COM3:57600`. Without a baud rate: 115200 (pymavlink's
  default) unless the caller gives one.

Defaults bind to 127.0.0.1, never to all interfaces: write `0.0.0.0` explicitly for that.
`Link.pymavlink_device()` is what `mavutil.mavlink_connection` takes, `Link.mavsdk_url()` what
MAVSDK's `add_any_connection` takes (`udpin://`, `udpout://`, `tcpout://`, `tcpin://`,
`serial://DEV:BAUD`). `mavlink2()` makes sure pymavlink speaks MAVLink 2 (mission_type fields and
signing need it) and `open_mavlink(link)` opens a pymavlink connection.
"""

from __future__ import annotations

import ipaddress
import os
import re
from dataclasses import dataclass
from types import ModuleType
from typing import Any

from rendezvous.infra.errors import InputError

DEFAULT_HOST = "127.0.0.1"
DEFAULT_BAUD = 115200
KINDS = ("udpin", "udpout", "tcp", "tcpin", "serial")
BAUDS = (1200, 2400, 4800, 9600, 19200, 38400, 57600, 111100, 115200, 230400, 460800, 500000,
         921600, 1000000, 1500000, 2000000, 3000000)

_NET = re.compile(r"^(udpin|udpout|udp|tcp|tcpin):(?:(?P<host>[^:]*):)?(?P<port>[^:]+)$")
_SERIAL = re.compile(r"^(?:serial:)?(?P<dev>/dev/[^:,]+|COM\d+|\\\\\.\\COM\d+)(?:[:,](?P<baud>[^:,]*))?$",
                     re.IGNORECASE)


class LinkError(InputError):
    """A connection string that cannot be understood."""


class LinkOpenError(RuntimeError):
    """A well-formed connection that could not be opened (port in use, no such device, refused)."""


@dataclass(frozen=True)
class Link:
    kind: str  # one of KINDS
    host: str = ""  # network links
    port: int = 0
    device: str = ""  # serial links
    baud: int = 0

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"{self.device}:{self.baud}"
        return f"{self.kind}:{self.host}:{self.port}"

    @property
    def key(self) -> str:
        """Canonical text: vehicles whose links have the same key share one connection."""
        return str(self)

    @property
    def is_network(self) -> bool:
        return self.kind != "serial"

    def pymavlink_device(self) -> str:
        """The device string for `mavutil.mavlink_connection` (baud is passed separately)."""
        if self.kind == "serial":
            return self.device
        return f"{self.kind}:{self.host}:{self.port}"

    def mavsdk_url(self) -> str:
        """The same link as a MAVSDK connection URL."""
        if self.kind == "serial":
            return f"serial://{self.device}:{self.baud}"
        scheme = {"udpin": "udpin", "udpout": "udpout", "tcp": "tcpout", "tcpin": "tcpin"}[self.kind]
        return f"{scheme}://{self.host}:{self.port}"


def _check_host(host: str, text: str, source: Any, key: str | None) -> str:
    if not host:
        return DEFAULT_HOST
    if host == "localhost":
        return DEFAULT_HOST
    try:
        ipaddress.ip_address(host)
    except ValueError:
        if not re.fullmatch(r"[A-Za-z0-9]([A-Za-z0-9.-]*[A-Za-z0-9])?", host):
            raise LinkError(source, key, f"{text!r}: {host!r} is neither an IP address nor a host name"
                            ) from None
    return host


def parse_link(text: str, source: Any = None, key: str | None = None, baud: int | None = None) -> Link:
    """Parse a connection string (see the module docstring); `baud` overrides a serial port's rate.

    Errors are `LinkError` naming `source` and `key` (e.g. the vehicles file and its field).
    """
    if not isinstance(text, str) or not text.strip():
        raise LinkError(source, key, "expected a connection string such as 'udpout:127.0.0.1:14560', "
                                     "'udpin:127.0.0.1:14550', 'tcp:127.0.0.1:5760' or '/dev/ttyUSB0:57600'")
    text = text.strip()
    m = _NET.match(text)
    if m:
        kind = m.group(1)
        kind = "udpin" if kind == "udp" else kind
        port_text = m.group("port")
        if not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
            raise LinkError(source, key, f"{text!r}: the port must be an integer 0..65535, got {port_text!r}")
        port = int(port_text)
        if port == 0 and kind in ("udpout", "tcp"):
            raise LinkError(source, key, f"{text!r}: port 0 can only be listened on, not sent to")
        host = _check_host(m.group("host") or "", text, source, key)
        return Link(kind=kind, host=host, port=port)
    m = _SERIAL.match(text)
    if m:
        rate_text = m.group("baud")
        if rate_text is None or rate_text == "":
            rate = DEFAULT_BAUD
        elif rate_text.isdigit():
            rate = int(rate_text)
        else:
            raise LinkError(source, key, f"{text!r}: the baud rate must be an integer, got {rate_text!r}")
        if baud is not None:
            rate = int(baud)
        if rate not in BAUDS:
            raise LinkError(source, key, f"{text!r}: unusual baud rate {rate} (expected one of "
                                         f"{', '.join(str(b) for b in BAUDS)})")
        return Link(kind="serial", device=m.group("dev"), baud=rate)
    raise LinkError(source, key, f"{text!r} is not a connection string: expected udpin:HOST:PORT, "
                                 "udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or a serial port "
                                 "like /dev/ttyUSB0:57600")


def mavlink2() -> ModuleType:
    """pymavlink's `mavutil`, switched to the MAVLink 2 flavour of the ardupilotmega dialect
    (idempotent). Other code in the process (pymavlink itself, MAVProxy modules) may switch the
    global dialect, to `common` say, which lacks ArduPilot's messages (WIND): it is switched back."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    if (getattr(mavutil.mavlink, "WIRE_PROTOCOL_VERSION", "1.0") != "2.0"
            or mavutil.current_dialect != "ardupilotmega"):
        os.environ["MAVLINK20"] = "1"
        mavutil.set_dialect("ardupilotmega")
    return mavutil


def mavlink_module() -> ModuleType:
    """The MAVLink 2 dialect module (message classes, enums, `MAVLink`)."""
    return mavlink2().mavlink


def open_mavlink(link: Link, source_system: int = 255, source_component: int = 190) -> Any:
    """A pymavlink connection on `link` (MAVLink 2). Raises `LinkOpenError` when it cannot be opened."""
    mavutil = mavlink2()
    try:
        if link.kind == "serial":
            conn = mavutil.mavlink_connection(link.device, baud=link.baud, source_system=source_system,
                                              source_component=source_component, autoreconnect=False)
        elif link.kind == "tcp":
            conn = mavutil.mavlink_connection(link.pymavlink_device(), source_system=source_system,
                                              source_component=source_component, retries=1)
        else:
            conn = mavutil.mavlink_connection(link.pymavlink_device(), source_system=source_system,
                                              source_component=source_component)
    except (OSError, ValueError) as exc:
        raise LinkOpenError(f"cannot open {link}: {exc}") from exc
    except Exception as exc:  # pyserial raises its own SerialException (an IOError subclass on most)
        raise LinkOpenError(f"cannot open {link}: {exc}") from exc
    return conn
