"""Byte transports at the edge: pymavlink-style connection strings -> asyncio endpoints.

Connection strings follow the one grammar of ``gcs.config.connection`` (the config validator's):
``udpin:``/``udp:`` listen (replies go back to the address a vehicle last spoke from; port 0
picks a free port), ``udpout:`` sends to a fixed peer, ``tcp:`` connects, ``tcpin:`` listens for
clients, ``/dev/...[,BAUD]`` is a serial device (termios, no pyserial).

An endpoint hands every chunk of bytes it receives to ``on_bytes(data, source)``, where
``source`` is a hashable ``(endpoint_index, peer)`` key; ``send(data, source)`` writes back to that
peer and ``send_default(data)`` writes to every peer the endpoint knows (the configured one for
``udpout``/``tcp``/serial; for ``udpin``/``tcpin`` every peer seen so far for which ``on_bytes``
did not return False: a flood from many addresses is not answered, nor remembered).

A UDP endpoint reads its socket itself (``loop.add_reader``): up to ``UDP_READS_PER_WAKEUP``
datagrams per wake-up rather than asyncio's one, from a receive buffer of ``UDP_RCVBUF_BYTES``
(as far as ``net.core.rmem_max`` allows: ``rcvbuf_bytes`` says what the kernel gave), so that a
flood drains fast and fills the kernel's queue late, where it would drop the vehicles' datagrams.
"""

from __future__ import annotations

import asyncio
import os
import socket
from collections.abc import Callable, Hashable

from gcs.common.errors import LinkError
from gcs.config.connection import ConnectionSpec, parse_connection

Source = tuple[int, Hashable]
OnBytes = Callable[[bytes, Source], bool | None]
UDP_RCVBUF_BYTES = 4 << 20
UDP_READS_PER_WAKEUP = 512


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
        if self._on_bytes(data, (self.index, peer)) is not False and peer not in self.peers:
            self.peers.append(peer)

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


class UdpEndpoint(Endpoint):
    """udpin (listen) or udpout (send to a fixed peer), on a non-blocking socket read in batches."""

    sock: socket.socket
    _loop: asyncio.AbstractEventLoop
    rcvbuf_bytes: int = 0
    """The receive buffer the kernel gave (bytes; Linux reports twice what it accounts for)."""

    @classmethod
    async def open(cls, index: int, spec: ConnectionSpec, on_bytes: OnBytes) -> UdpEndpoint:
        self = cls(index, spec, on_bytes)
        loop = asyncio.get_running_loop()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setblocking(False)
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF_BYTES)
            except OSError:
                pass  # the default buffer then
            if spec.kind == "udpin":
                sock.bind((spec.host, spec.port))
            else:
                sock.bind(("0.0.0.0", 0))
                self.peers.append((spec.host, spec.port))
        except OSError as exc:
            sock.close()
            raise LinkError(f"connection {spec}: cannot open: {exc}") from exc
        self.sock, self._loop = sock, loop
        self.rcvbuf_bytes = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        loop.add_reader(sock.fileno(), self._readable)
        return self

    def _readable(self) -> None:
        recvfrom = self.sock.recvfrom
        for _ in range(UDP_READS_PER_WAKEUP):  # bounded: the tick and the other sockets get their turn
            try:
                data, addr = recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # ICMP port unreachable from an earlier send, and the like
                self.send_errors += 1
                continue
            self._received(data, addr[:2])

    @property
    def local_address(self) -> tuple[str, int]:
        host, port = self.sock.getsockname()[:2]
        return str(host), int(port)

    def _send(self, data: bytes, peer: Hashable) -> None:
        self.sock.sendto(data, peer)  # type: ignore[call-overload]

    def close(self) -> None:
        if self.sock.fileno() >= 0:
            self._loop.remove_reader(self.sock.fileno())
            self.sock.close()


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
            host, port = self._server.sockets[0].getsockname()[:2]
            return str(host), int(port)
        return None

    def _send(self, data: bytes, peer: Hashable) -> None:
        if peer == "serial" and self._serial_fd is not None:
            os.write(self._serial_fd, data)
            return
        protocol = self._connections.get(peer) if isinstance(peer, int) else None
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
    """Open the endpoint a connection string names (``ConfigError`` if it is not one)."""
    spec = parse_connection(connection)
    if spec.kind in ("udpin", "udpout"):
        return await UdpEndpoint.open(index, spec, on_bytes)
    return await StreamEndpoint.open(index, spec, on_bytes)
