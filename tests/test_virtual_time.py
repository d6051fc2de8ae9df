"""The virtual-time event loop the UDP tests run on (tests/virtual_time.py): time jumps to the next
timer only when nothing is ready, real datagrams on 127.0.0.1 arrive before it jumps, and the
service's and the fleet's clocks built on it read the same time."""

from __future__ import annotations

import asyncio
import socket

import pytest
from virtual_time import VirtualTimeLoop, loop_clocks, run_in_virtual_time


def test_sleeping_jumps_exactly_to_each_timer_in_order() -> None:
    async def main() -> list[tuple[str, float]]:
        loop = asyncio.get_running_loop()
        woke: list[tuple[str, float]] = []

        async def sleeper(name: str, delay_s: float) -> None:
            await asyncio.sleep(delay_s)
            woke.append((name, loop.time()))

        await asyncio.gather(sleeper("hour", 3600.0), sleeper("second", 1.0), sleeper("day", 86400.0))
        return woke

    assert run_in_virtual_time(main()) == [("second", 1.0), ("hour", 3600.0), ("day", 86400.0)]


def test_wait_for_times_out_in_virtual_time() -> None:
    async def main() -> float:
        loop = asyncio.get_running_loop()
        with pytest.raises(asyncio.TimeoutError):
            await asyncio.wait_for(asyncio.Event().wait(), 600.0)
        return loop.time()

    assert run_in_virtual_time(main()) == 600.0


def test_a_datagram_arrives_before_the_clock_jumps() -> None:
    """A ping-pong over 127.0.0.1 with a timer pending far ahead: every datagram is received at
    the loop time it was sent at (the clock never jumped while one was in flight)."""

    seen_at_s: list[float] = []  # loop time of each receipt, on either side

    class Echo(asyncio.DatagramProtocol):
        def __init__(self) -> None:
            self.transport: asyncio.DatagramTransport | None = None

        def connection_made(self, transport: asyncio.BaseTransport) -> None:
            self.transport = transport  # type: ignore[assignment]

        def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
            seen_at_s.append(asyncio.get_running_loop().time())
            if len(seen_at_s) < 200:
                assert self.transport is not None
                self.transport.sendto(data, addr)

    async def main() -> tuple[float, int]:
        loop = asyncio.get_running_loop()
        a_transport, _ = await loop.create_datagram_endpoint(Echo, local_addr=("127.0.0.1", 0))
        b_transport, _ = await loop.create_datagram_endpoint(Echo, local_addr=("127.0.0.1", 0))
        try:
            await asyncio.sleep(5.0)
            a_transport.sendto(b"ping", b_transport.get_extra_info("sockname"))
            await asyncio.sleep(10.0)  # the pending timer the clock would jump to
            assert isinstance(loop, VirtualTimeLoop)
            return loop.time(), loop.jumps
        finally:
            a_transport.close()
            b_transport.close()

    end_s, jumps = run_in_virtual_time(main())
    assert seen_at_s == [5.0] * 200
    assert end_s == 15.0 and jumps == 2  # to 5 s, then (the ping-pong over) to 15 s


def test_a_blocking_socket_read_with_no_timer_waits_for_real_io() -> None:
    """No timer pending: the loop blocks in the selector until the datagram (sent from another
    thread after a real delay) arrives, without moving the clock."""

    async def main() -> tuple[bytes, float]:
        loop = asyncio.get_running_loop()
        got: asyncio.Future[bytes] = loop.create_future()

        class Receiver(asyncio.DatagramProtocol):
            def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
                got.set_result(data)

        transport, _ = await loop.create_datagram_endpoint(Receiver, local_addr=("127.0.0.1", 0))
        address = transport.get_extra_info("sockname")

        def send_later() -> None:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
                sock.sendto(b"late", address)

        try:
            loop.call_soon(lambda: loop.run_in_executor(None, send_later))
            return await got, loop.time()
        finally:
            transport.close()

    assert run_in_virtual_time(main()) == (b"late", 0.0)


def test_the_service_and_fleet_clocks_share_the_loop_time() -> None:
    async def main() -> list[tuple[float, float]]:
        station_clock, fleet_clock = loop_clocks()
        readings = [(station_clock.now_s(), fleet_clock.now_s())]
        await station_clock.sleep_until(12.5)
        readings.append((station_clock.now_s(), fleet_clock.now_s()))
        await fleet_clock.sleep_until(40.0)
        readings.append((station_clock.now_s(), fleet_clock.now_s()))
        return readings

    assert run_in_virtual_time(main()) == [(0.0, 0.0), (12.5, 12.5), (40.0, 40.0)]
