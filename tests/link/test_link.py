"""Connection strings and the asyncio endpoints over real sockets (127.0.0.1, port 0) and a pty."""

from __future__ import annotations

import asyncio
import os
import tty

import pytest

from gcs.common.errors import ConfigError, LinkError
from gcs.config.connection import ConnectionSpec, parse_connection
from gcs.edge.link import open_endpoint


@pytest.mark.parametrize(
    ("text", "spec"),
    [
        ("udpin:0.0.0.0:14550", ConnectionSpec("udpin", "0.0.0.0", 14550)),
        ("udp:127.0.0.1:14550", ConnectionSpec("udpin", "127.0.0.1", 14550)),
        ("udpout:10.0.0.2:14555", ConnectionSpec("udpout", "10.0.0.2", 14555)),
        ("tcp:127.0.0.1:5760", ConnectionSpec("tcp", "127.0.0.1", 5760)),
        ("tcpin:0.0.0.0:5760", ConnectionSpec("tcpin", "0.0.0.0", 5760)),
        ("/dev/ttyUSB0,57600", ConnectionSpec("serial", device="/dev/ttyUSB0", baud=57600)),
        ("/dev/ttyACM0:921600", ConnectionSpec("serial", device="/dev/ttyACM0", baud=921600)),
        ("/dev/ttyAMA0", ConnectionSpec("serial", device="/dev/ttyAMA0", baud=115200)),
    ],
)
def test_parse_connection(text: str, spec: ConnectionSpec) -> None:
    assert parse_connection(text) == spec


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("udpin:0.0.0.0", "expected a pymavlink connection string"),
        ("udpin:0.0.0.0:70000", "out of range 0-65535"),
        ("carrier:host:1", "unknown kind"),
        ("udpout:127.0.0.1:0", "needs the peer's port"),
        ("/dev/ttyUSB0,12345", "unsupported baud"),
        ("14550", "expected"),
    ],
)
def test_parse_connection_errors(text: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        parse_connection(text)


def test_open_endpoint_refuses_what_the_grammar_refuses() -> None:
    async def scenario() -> None:
        with pytest.raises(ConfigError, match="unknown kind 'udpbcast'"):
            await open_endpoint(0, "udpbcast:127.0.0.1:14550", lambda d, s: None)

    asyncio.run(scenario())


async def _wait_for(predicate, timeout_s: float = 5.0) -> None:
    async def poll() -> None:
        while not predicate():
            await asyncio.sleep(0.005)

    await asyncio.wait_for(poll(), timeout_s)


def test_udpin_and_udpout_exchange_bytes() -> None:
    async def scenario() -> None:
        got_in: list[tuple[bytes, object]] = []
        got_out: list[tuple[bytes, object]] = []
        server = await open_endpoint(0, "udpin:127.0.0.1:0", lambda d, s: got_in.append((d, s)))
        host, port = server.local_address
        client = await open_endpoint(1, f"udpout:{host}:{port}", lambda d, s: got_out.append((d, s)))
        try:
            client.send_default(b"hello")
            await _wait_for(lambda: got_in)
            data, source = got_in[0]
            assert data == b"hello" and source[0] == 0
            server.send(b"reply", source[1])
            await _wait_for(lambda: got_out)
            assert got_out[0][0] == b"reply"
            assert got_out[0][1] == (1, (host, port))
            assert server.peers == [source[1]]
        finally:
            client.close()
            server.close()

    asyncio.run(scenario())


def test_tcp_client_and_server() -> None:
    async def scenario() -> None:
        at_server: list[tuple[bytes, object]] = []
        at_client: list[bytes] = []
        server = await open_endpoint(0, "tcpin:127.0.0.1:0", lambda d, s: at_server.append((d, s)))
        host, port = server.local_address
        client = await open_endpoint(1, f"tcp:{host}:{port}", lambda d, s: at_client.append(d))
        try:
            client.send_default(b"abc")
            await _wait_for(lambda: at_server)
            server.send_default(b"xyz")
            await _wait_for(lambda: at_client)
            assert at_server[0][0] == b"abc" and at_client[0] == b"xyz"
        finally:
            client.close()
            server.close()

    asyncio.run(scenario())


def test_serial_device_on_a_pty() -> None:
    """A pseudo-terminal stands in for a radio: the real termios path, no hardware."""
    controller_fd, device_fd = os.openpty()
    tty.setraw(controller_fd)
    device = os.ttyname(device_fd)

    async def scenario() -> None:
        got: list[bytes] = []
        endpoint = await open_endpoint(0, f"{device},57600", lambda d, s: got.append(d))
        try:
            os.write(controller_fd, b"\xfd\x09ping")
            await _wait_for(lambda: b"".join(got) == b"\xfd\x09ping")
            endpoint.send_default(b"pong")
            await asyncio.sleep(0)  # let the write reach the pty
            assert os.read(controller_fd, 16) == b"pong"
        finally:
            endpoint.close()

    try:
        asyncio.run(scenario())
    finally:
        os.close(controller_fd)
        os.close(device_fd)


def test_open_unreachable_tcp_is_a_link_error() -> None:
    async def scenario() -> None:
        probe = await open_endpoint(0, "tcpin:127.0.0.1:0", lambda d, s: None)
        port = probe.local_address[1]
        probe.close()
        await asyncio.sleep(0)
        with pytest.raises(LinkError, match="cannot open"):
            await open_endpoint(1, f"tcp:127.0.0.1:{port}", lambda d, s: None)

    asyncio.run(scenario())
