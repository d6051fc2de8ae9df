"""The one connection-string grammar, shared by the config validator and the link (``gcs.edge.link``).

Forms, as pymavlink/MAVProxy users write them:

- ``udpin:HOST:PORT`` (also legacy ``udp:``): bind and listen; port 0 picks a free port.
- ``udpout:HOST:PORT``: send to that address from an ephemeral port (PORT 1..65535).
- ``tcp:HOST:PORT``: connect as a client (PORT 1..65535; SITL's ``tcp:127.0.0.1:5760``).
- ``tcpin:HOST:PORT``: listen for TCP clients; port 0 picks a free port.
- ``/dev/DEVICE``, ``/dev/DEVICE,BAUD`` or ``/dev/DEVICE:BAUD``: a POSIX serial device, BAUD one
  of ``BAUDS`` (default 115200).

HOST is a host name or an IPv4 address (letters, digits, ``.``, ``_``, ``-``). A vehicle's pinned
source ``address`` (``parse_address``) is ``IPV4:PORT``: the address its datagrams come from. Whatever the link
cannot open is refused here, before anything flies: ``udpbcast:`` and other pymavlink kinds, a
Windows ``COMn`` port, a baud rate termios has no constant for, a peer port 0. Errors are
:class:`gcs.common.errors.ConfigError` naming the field. Pure: parsing only.
"""

from __future__ import annotations

import ipaddress
import re
from dataclasses import dataclass

from gcs.common.errors import ConfigError

KINDS = ("udpin", "udpout", "tcp", "tcpin", "serial")
LISTENING_KINDS = ("udpin", "tcpin")
"""Kinds that bind a local port (two of them on one port cannot be opened together)."""
ALIASES = {"udp": "udpin"}
BAUDS = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 921600, 1500000)
DEFAULT_BAUD = 115200
PORT_MAX = 65535

_NET_RE = re.compile(r"^(?P<kind>[A-Za-z]+):(?P<host>[A-Za-z0-9._-]+):(?P<port>\d{1,6})$")
_SERIAL_RE = re.compile(r"^(?P<device>/dev/[^,:\s]+)(?:[,:](?P<baud>\d{1,8}))?$")
EXPECTED = ("expected a pymavlink connection string such as 'udpin:0.0.0.0:14550', "
            "'udpout:127.0.0.1:14551', 'tcp:127.0.0.1:5760', 'tcpin:0.0.0.0:5760' or '/dev/ttyUSB0,57600'")


@dataclass(frozen=True)
class ConnectionSpec:
    """A parsed connection string: ``kind`` one of ``KINDS``; ``host``/``port`` for the network
    kinds, ``device``/``baud`` for serial."""

    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = DEFAULT_BAUD

    @property
    def listening(self) -> bool:
        """True for the kinds that bind a local port (udpin, tcpin)."""
        return self.kind in LISTENING_KINDS

    @property
    def protocol(self) -> str:
        """'udp', 'tcp' or 'serial'."""
        return {"udpin": "udp", "udpout": "udp", "tcp": "tcp", "tcpin": "tcp"}.get(self.kind, "serial")

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"{self.device},{self.baud}"
        return f"{self.kind}:{self.host}:{self.port}"


def _shown(text: str, limit: int = 80) -> str:
    """``text`` for an error message, cut to ``limit`` characters."""
    return text if len(text) <= limit else text[: limit - 3] + "..."


def parse_connection(text: str, field: str = "connection") -> ConnectionSpec:
    """Parse a connection string (forms in the module docstring); ``ConfigError`` naming ``field``."""
    serial = _SERIAL_RE.match(text)
    if serial:
        baud = DEFAULT_BAUD if serial.group("baud") is None else int(serial.group("baud"))
        if baud not in BAUDS:
            raise ConfigError(field, f"unsupported baud rate {baud} in '{_shown(text)}' "
                                     f"(one of {', '.join(map(str, BAUDS))})")
        return ConnectionSpec(kind="serial", device=serial.group("device"), baud=baud)
    if re.match(r"^COM\d+", text):
        raise ConfigError(field, f"'{_shown(text)}': serial ports are POSIX devices here "
                                 "(/dev/ttyUSB0,57600); Windows COM ports are not supported")
    net = _NET_RE.match(text)
    if not net:
        raise ConfigError(field, f"{EXPECTED}, got '{_shown(text)}'")
    kind = ALIASES.get(net.group("kind"), net.group("kind"))
    if kind not in KINDS or kind == "serial":
        raise ConfigError(field, f"unknown kind '{_shown(net.group('kind'), 20)}' in '{_shown(text)}' "
                                 "(udpin, udp, udpout, tcp, tcpin, or a /dev/ serial device)")
    port = int(net.group("port"))
    if port > PORT_MAX:
        raise ConfigError(field, f"port {port} is out of range 0-{PORT_MAX} in '{_shown(text)}'")
    if port == 0 and kind not in LISTENING_KINDS:
        raise ConfigError(field, f"'{_shown(text)}': {kind} needs the peer's port, not 0 "
                                 "(port 0 is for udpin/tcpin: any free port)")
    return ConnectionSpec(kind=kind, host=net.group("host"), port=port)


def is_ipv4(host: str) -> bool:
    """``host`` is a dotted-quad IPv4 address (what a UDP socket reports a peer as)."""
    try:
        ipaddress.IPv4Address(host)
    except ValueError:
        return False
    return True


def parse_address(text: object, field: str) -> tuple[str, int]:
    """A source address ``IPV4:PORT`` (PORT 1..65535) as ``(host, port)``; ``ConfigError`` naming
    ``field`` otherwise (a host name is refused: datagrams carry the numeric address)."""
    if not isinstance(text, str):
        raise ConfigError(field, f"expected an address 'IPV4:PORT' such as '127.0.0.1:14555', got {type(text).__name__}")
    host, sep, port = text.rpartition(":")
    if not sep or not is_ipv4(host) or not port.isdigit() or len(port) > 5 or not 1 <= int(port) <= PORT_MAX:
        raise ConfigError(field, f"expected an address 'IPV4:PORT' (port 1-{PORT_MAX}) such as "
                                 f"'127.0.0.1:14555', got '{_shown(text)}'")
    return str(ipaddress.IPv4Address(host)), int(port)
