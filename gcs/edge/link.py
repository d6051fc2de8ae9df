"""Byte transports at the edge: pymavlink-style connection strings -> asyncio endpoints.

Supported forms (as pymavlink/MAVProxy users write them):

- ``udpin:HOST:PORT`` (also legacy ``udp:``): bind and listen; every peer that sends to us is a
  source, and replies go back to the address a vehicle last spoke from. Port 0 picks a free port.
- ``udpout:HOST:PORT``: send to that address from an ephemeral port; replies arrive on it.
- ``tcp:HOST:PORT``: connect as a client (SITL's default ``tcp:127.0.0.1:5760``).
- ``tcpin:HOST:PORT``: listen for one or more TCP clients.
- ``/dev/ttyUSB0,57600`` or ``/dev/ttyACM0:115200``: a serial device (termios, no pyserial).

An endpoint hands every chunk of bytes it receives to ``on_bytes(data, source)``, where
``source`` is a hashable ``(endpoint_index, peer)`` key; ``send(data, source)`` writes back to that
peer and ``send_default(data)`` writes to every peer the endpoint knows (the configured one for
``udpout``/``tcp``/serial, every peer seen so far for ``udpin``/``tcpin``).
"""

from __future__ import annotations

import asyncio
import os
import re
from collections.abc import Callable, Hashable
from dataclasses import dataclass

from gcs.common.errors import LinkError

Source = tuple[int, Hashable]
OnBytes = Callable[[bytes, Source], None]

_SERIAL_RE = re.compile(r"^(?P<device>/dev/[^,:]+|COM\d+)(?:[,:](?P<baud>\d+))?$")
_BAUDS = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 921600, 1500000)


@dataclass(frozen=True)
class ConnectionSpec:
    """A parsed connection string."""

    kind: str  # "udpin" | "udpout" | "tcp" | "tcpin" | "serial"
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 115200

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"{self.device},{self.baud}"
        return f"{self.kind}:{self.host}:{self.port}"


def parse_connection(text: str) -> ConnectionSpec:
    """Parse a pymavlink-style connection string; raises LinkError naming what is wrong."""
    text = text.strip()
    serial = _SERIAL_RE.match(text)
    if serial:
        baud = int(serial.group("baud") or 115200)
        if baud not in _BAUDS:
            raise LinkError(f"connection {text!r}: unsupported baud rate {baud} (one of {_BAUDS})")
        return ConnectionSpec(kind="serial", device=serial.group("device"), baud=baud)
    kind, sep, rest = text.partition(":")
    if not sep:
        raise LinkError(f"connection {text!r}: expected udpin:/udpout:/tcp:/tcpin:HOST:PORT or /dev/...")
    kind = {"udp": "udpin"}.get(kind, kind)
    if kind not in ("udpin", "udpout", "tcp", "tcpin"):
        raise LinkError(f"connection {text!r}: unknown kind {kind!r} (udpin, udpout, tcp, tcpin, serial)")
    host, sep, port_text = rest.rpartition(":")
    if not sep or not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise LinkError(f"connection {text!r}: expected HOST:PORT with a port in 0..65535")
    if kind in ("udpout", "tcp") and int(port_text) == 0:
        raise LinkError(f"connection {text!r}: {kind} needs the peer's port, not 0")
    return ConnectionSpec(kind=kind, host=host or "0.0.0.0", port=int(port_text))


class Endpoint:
    """One open transport. Subclasses fill in ``_send`` and the peer bookkeeping."""

    def __init__(self, index: int, spec: ConnectionSpec, on_bytes: OnBytes) -> None:
        self.index = index
        self.spec = spec
        self._on_bytes = on_bytes
        self.peers: list[Hashable] = []
        self.bytes_in = 0
        self.bytes_out = 0
        self.send_errors = 0

    @property
    def local_address(self) -> tuple[str, int] | None:
        return None

    def _received(self, data: bytes, peer: Hashable) -> None:
        self.bytes_in += len(data)
        if peer not in self.peers:
            self.peers.append(peer)
        self._on_bytes(data, (self.index, peer))

    def send(self, data: bytes, peer: Hashable) -> None:
        self.bytes_out += len(data)
        try:
            self._send(data, peer)
        except OSError:
            self.send_errors += 1

    def send_default(self, data: bytes) -> None:
        for peer in list(self.peers):
            self.send(data, peer)

    def _send(self, data: bytes, peer: Hashable) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError


class _UdpProtocol(asyncio.DatagramProtocol):
    def __init__(self, endpoint: UdpEndpoint) -> None:
        self.endpoint = endpoint

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.endpoint._received(data, addr)

    def error_received(self, exc: Exception) -> None:  # ICMP port unreachable and the like
        self.endpoint.send_errors += 1


class UdpEndpoint(Endpoint):
    """udpin (listen) or udpout (send to a fixed peer)."""

    transport: asyncio.DatagramTransport

    @classmethod
    async def open(cls, index: int, spec: ConnectionSpec, on_bytes: OnBytes) -> UdpEndpoint:
        self = cls(index, spec, on_bytes)
        loop = asyncio.get_running_loop()
        try:
            if spec.kind == "udpin":
                local = (spec.host, spec.port)
            else:
                local = ("0.0.0.0", 0)
                self.peers.append((spec.host, spec.port))
            transport, _ = await loop.create_datagram_endpoint(lambda: _UdpProtocol(self), local_addr=local)
        except OSError as exc:
            raise LinkError(f"connection {spec}: cannot open: {exc}") from exc
        self.transport = transport  # type: ignore[assignment]
        return self

    @property
    def local_address(self) -> tuple[str, int]:
        return self.transport.get_extra_info("sockname")[:2]

    def _send(self, data: bytes, peer: Hashable) -> None:
        self.transport.sendto(data, peer)  # type: ignore[arg-type]

    def close(self) -> None:
        self.transport.close()


class _StreamProtocol(asyncio.Protocol):
    def __init__(self, endpoint: StreamEndpoint) -> None:
        self.endpoint = endpoint
        self.transport: asyncio.Transport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]
        self.endpoint._connections[id(self)] = self

    def data_received(self, data: bytes) -> None:
        self.endpoint._received(data, id(self))

    def connection_lost(self, exc: Exception | None) -> None:
        self.endpoint._connections.pop(id(self), None)
        if id(self) in self.endpoint.peers:
            self.endpoint.peers.remove(id(self))


class StreamEndpoint(Endpoint):
    """tcp client, tcpin server (each accepted client is a peer) or a serial device."""

    def __init__(self, index: int, spec: ConnectionSpec, on_bytes: OnBytes) -> None:
        super().__init__(index, spec, on_bytes)
        self._connections: dict[int, _StreamProtocol] = {}
        self._server: asyncio.base_events.Server | None = None
        self._serial_fd: int | None = None

    @classmethod
    async def open(cls, index: int, spec: ConnectionSpec, on_bytes: OnBytes) -> StreamEndpoint:
        self = cls(index, spec, on_bytes)
        loop = asyncio.get_running_loop()
        try:
            if spec.kind == "tcp":
                _, protocol = await loop.create_connection(lambda: _StreamProtocol(self), spec.host, spec.port)
                self.peers.append(id(protocol))
            elif spec.kind == "tcpin":
                self._server = await loop.create_server(lambda: _StreamProtocol(self), spec.host, spec.port)
            else:
                self._open_serial(loop)
        except OSError as exc:
            raise LinkError(f"connection {spec}: cannot open: {exc}") from exc
        return self

    def _open_serial(self, loop: asyncio.AbstractEventLoop) -> None:
        import termios

        fd = os.open(self.spec.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        attrs = termios.tcgetattr(fd)
        speed = getattr(termios, f"B{self.spec.baud}")
        attrs[0] = 0  # iflag: raw
        attrs[1] = 0  # oflag
        attrs[2] = termios.CS8 | termios.CREAD | termios.CLOCAL
        attrs[3] = 0  # lflag: no echo, non-canonical
        attrs[4] = attrs[5] = speed
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
        self._serial_fd = fd
        self.peers.append("serial")
        loop.add_reader(fd, self._serial_readable)

    def _serial_readable(self) -> None:
        assert self._serial_fd is not None
        try:
            data = os.read(self._serial_fd, 4096)
        except BlockingIOError:
            return
        if data:
            self._received(data, "serial")

    @property
    def local_address(self) -> tuple[str, int] | None:
        if self._server is not None and self._server.sockets:
            return self._server.sockets[0].getsockname()[:2]
        return None

    def _send(self, data: bytes, peer: Hashable) -> None:
        if peer == "serial" and self._serial_fd is not None:
            os.write(self._serial_fd, data)
            return
        protocol = self._connections.get(peer)  # type: ignore[arg-type]
        if protocol is not None and protocol.transport is not None:
            protocol.transport.write(data)

    def close(self) -> None:
        for protocol in list(self._connections.values()):
            if protocol.transport is not None:
                protocol.transport.close()
        if self._server is not None:
            self._server.close()
        if self._serial_fd is not None:
            asyncio.get_running_loop().remove_reader(self._serial_fd)
            os.close(self._serial_fd)
            self._serial_fd = None


async def open_endpoint(index: int, connection: str, on_bytes: OnBytes) -> Endpoint:
    """Open the endpoint a connection string names."""
    spec = parse_connection(connection)
    if spec.kind in ("udpin", "udpout"):
        return await UdpEndpoint.open(index, spec, on_bytes)
    return await StreamEndpoint.open(index, spec, on_bytes)
