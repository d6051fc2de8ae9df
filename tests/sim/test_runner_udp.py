"""SimFleet over real UDP on 127.0.0.1, port 0 everywhere: per-vehicle sockets and one shared port,
addressing by system id, learned peers, faults on the wire (in virtual time, ``virtual_time``:
timeouts are vehicle seconds); vehicle-time stamps at a speedup and an overloaded fleet on the
real clock (``realtime``)."""

from __future__ import annotations

import asyncio
import math
import struct
import time
from pathlib import Path
from typing import Any

import pytest
from conftest import MavClient, fleet_setups
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from virtual_time import loop_clocks, run_in_virtual_time

from vehicle_sim.clock import Clock
from vehicle_sim.fleet import VehicleSetup
from vehicle_sim.runner import MAX_CATCHUP_TICKS, SimFleet, parse_address

REPO = Path(__file__).resolve().parents[2]
ARMED = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
ARM = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM


def _armed(client: MavClient, sysid: int) -> bool:
    hb = client.last(sysid, "HEARTBEAT")
    return hb is not None and bool(hb.base_mode & ARMED)


def _run(body, timeout_s: float = 30.0) -> None:
    """``body()`` in virtual time, for at most ``timeout_s`` vehicle seconds."""
    run_in_virtual_time(asyncio.wait_for(body(), timeout_s))


def _clock() -> Clock:
    """The fleet's clock on the running loop's (virtual) time."""
    return loop_clocks()[1]


def test_per_vehicle_sockets_from_the_fleet_yaml_send_to_the_gcs() -> None:
    async def body() -> None:
        async with MavClient.opened() as client, \
                SimFleet.from_config(REPO / "config" / "fleet-3.yaml", gcs=client.address, clock=_clock()) as fleet:
            addresses = fleet.addresses
            assert len(set(addresses.values())) == 3
            assert all(host == "127.0.0.1" and port > 0 for host, port in addresses.values())
            await client.wait_for(lambda: set(client.messages) >= {1, 2, 3}, what="heartbeats from 1, 2, 3")
            # Each vehicle's datagrams come from its own socket ...
            assert client.sources == addresses
            assert client.last(2, "HEARTBEAT").autopilot == mavlink2.MAV_AUTOPILOT_PX4
            assert client.last(1, "HEARTBEAT").autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
            # ... and a command sent there reaches that vehicle only.
            assert await client.command(addresses[3], 3, ARM, 1) == mavlink2.MAV_RESULT_ACCEPTED
            await client.wait_for(lambda: _armed(client, 3), what="vehicle 3 armed")
            mark = len(client.history)
            await client.wait_message(1, "HEARTBEAT", after=mark)
            await client.wait_message(2, "HEARTBEAT", after=mark)
            assert not _armed(client, 1) and not _armed(client, 2)

    _run(body)


def test_shared_port_fans_out_and_vehicles_filter_by_target_system() -> None:
    async def body() -> None:
        async with MavClient.opened() as client, \
                SimFleet(fleet_setups(["arducopter", "px4", "arducopter"]), gcs=client.address,
                         shared_port=0, clock=_clock()) as fleet:
            shared = fleet.addresses[1]
            assert set(fleet.addresses.values()) == {shared}
            await client.wait_for(lambda: set(client.messages) >= {1, 2, 3}, what="heartbeats from 1, 2, 3")
            assert set(client.sources.values()) == {shared}
            assert await client.command(shared, 2, ARM, 1) == mavlink2.MAV_RESULT_ACCEPTED
            await client.wait_for(lambda: _armed(client, 2), what="vehicle 2 armed")
            mark = len(client.history)
            await client.wait_message(1, "HEARTBEAT", after=mark)
            await client.wait_message(3, "HEARTBEAT", after=mark)
            assert not _armed(client, 1) and not _armed(client, 3)
            assert not [m for m in client.of_type(1, "COMMAND_ACK") + client.of_type(3, "COMMAND_ACK")]
            # Every vehicle saw the datagram; two of them ignored it.
            counters = fleet.counters()
            assert all(counters[sid]["uplink"]["delivered"] >= 1 for sid in (1, 2, 3))

    _run(body)


@pytest.mark.parametrize("shared", [False, True])
def test_without_a_configured_gcs_vehicles_answer_whoever_sends(shared: bool) -> None:
    async def body() -> None:
        async with MavClient.opened() as client, \
                SimFleet(fleet_setups(["arducopter", "px4"]), gcs=None, shared_port=0 if shared else None,
                         clock=_clock()) as fleet:
            for sysid, address in fleet.addresses.items():
                assert fleet.peers(sysid) == [] or shared
                client.heartbeat(address)  # like MAVSDK's udpout:// or mavproxy --master=udpout:
            await client.wait_for(lambda: set(client.messages) >= {1, 2}, what="heartbeats after contact")
            assert fleet.peers(1) == [client.address]

    _run(body)


@pytest.mark.realtime
def test_time_boot_ms_is_vehicle_time_at_a_speedup() -> None:
    async def body() -> None:
        async with MavClient.opened() as client, \
                SimFleet(fleet_setups(["arducopter"]), gcs=client.address, speedup=20.0) as fleet:
            started = time.monotonic()
            to = fleet.addresses[1]
            await client.wait_message(1, "HEARTBEAT")
            client.request_telemetry(to, 1, rate_hz=10.0)
            msg = await client.wait_message(1, "GLOBAL_POSITION_INT", lambda m: m.time_boot_ms >= 10_000,
                                            timeout_s=30.0)
            real_elapsed_s = time.monotonic() - started
            # Ahead of real time (20x when the CPU keeps up; a loaded machine slows the fleet down) ...
            assert msg.time_boot_ms / 1000.0 > 2.0 * real_elapsed_s
            assert msg.time_boot_ms / 1000.0 <= fleet.now_s() + 1e-3  # ... stamped in the fleet's vehicle time

    asyncio.run(asyncio.wait_for(body(), 60.0))


def test_silent_vehicle_stops_talking_and_its_teammate_does_not() -> None:
    silent_after_s = 4.0

    async def body() -> None:
        async with MavClient.opened() as client, \
                SimFleet(fleet_setups(["arducopter", "arducopter"], faults=[{}, {"silent_after_s": silent_after_s}]),
                         gcs=client.address, clock=_clock()) as fleet:
            for sysid in (1, 2):
                await client.wait_message(sysid, "HEARTBEAT")
                client.request_telemetry(fleet.addresses[sysid], sysid, rate_hz=10.0)
            await client.wait_message(1, "GLOBAL_POSITION_INT", lambda m: m.time_boot_ms >= 2_000 + 1000 * silent_after_s,
                                      timeout_s=10.0)
            last_2 = max(m.time_boot_ms for m in client.of_type(2, "GLOBAL_POSITION_INT"))
            assert last_2 < 1000 * silent_after_s
            assert fleet.counters()[2]["downlink"]["silenced"] > 0

    _run(body)


def test_uplink_loss_leaves_commands_unanswered() -> None:
    async def body() -> None:
        async with MavClient.opened() as client, \
                SimFleet(fleet_setups(["arducopter"], faults=[{"loss_prob": 1.0, "directions": ["uplink"]}]),
                         gcs=client.address, clock=_clock()) as fleet:
            to = fleet.addresses[1]
            await client.wait_message(1, "HEARTBEAT")
            for _ in range(5):
                client.command_long(to, 1, ARM, 1)
            await client.wait_for(lambda: fleet.counters()[1]["uplink"]["dropped"] >= 5, what="5 drops")
            mark = len(client.history)
            await client.wait_message(1, "HEARTBEAT", after=mark)  # the vehicle went on ticking
            assert not client.of_type(1, "COMMAND_ACK") and not _armed(client, 1)

    _run(body)


def test_a_garbage_datagram_does_not_stop_the_vehicle() -> None:
    async def body() -> None:
        async with MavClient.opened() as client, \
                SimFleet(fleet_setups(["arducopter"]), gcs=client.address, clock=_clock()) as fleet:
            to = fleet.addresses[1]
            await client.wait_message(1, "HEARTBEAT")
            assert client.transport is not None
            client.transport.sendto(b"\x00garbage\xfd\x09not mavlink", to)
            assert await client.command(to, 1, ARM, 1) == mavlink2.MAV_RESULT_ACCEPTED
            assert fleet.running

    _run(body)


def test_stop_closes_sockets_and_is_idempotent() -> None:
    async def body() -> None:
        fleet = SimFleet(fleet_setups(["arducopter"]), gcs=("127.0.0.1", 9), clock=_clock())
        await fleet.start()
        address = fleet.addresses[1]
        assert fleet.running
        await fleet.stop()
        await fleet.stop()
        assert not fleet.running and fleet.addresses == {}
        # The port is free again.
        loop = asyncio.get_running_loop()
        transport, _ = await loop.create_datagram_endpoint(asyncio.DatagramProtocol, local_addr=address)
        transport.close()

    _run(body)


@pytest.mark.parametrize("text", ["localhost", "host:", ":14550", "h:0", "h:70000", "h:x"])
def test_parse_address_rejects_bad_text(text: str) -> None:
    with pytest.raises(ValueError, match="host:port"):
        parse_address(text)


def test_parse_address() -> None:
    assert parse_address("127.0.0.1:14550") == ("127.0.0.1", 14550)


class _SlowVehicle:
    """Stand-in vehicle whose every advance costs 20 ms of CPU: a fleet the machine cannot keep up with."""

    def __init__(self, params: object, seed: int) -> None:
        self.times_s: list[float] = []

    def receive(self, datagram: bytes, now_s: float) -> None:
        pass

    def advance(self, now_s: float) -> list[bytes]:
        self.times_s.append(now_s)
        end = time.perf_counter() + 0.02
        while time.perf_counter() < end:
            pass
        return []


class _Params:
    system_id = 1


@pytest.mark.realtime
def test_an_overloaded_fleet_falls_behind_the_clock_in_bounded_steps() -> None:
    async def body() -> None:
        fleet = SimFleet([VehicleSetup(_Params())], tick_s=0.005, vehicle_factory=_SlowVehicle)  # type: ignore[arg-type]
        await fleet.start()
        deadline = time.monotonic() + 10.0
        while fleet.pacing.ticks < 30 and time.monotonic() < deadline:
            await asyncio.sleep(0.01)
        vehicle: Any = fleet.vehicles[1]
        steps = [b - a for a, b in zip(vehicle.times_s, vehicle.times_s[1:])]
        assert max(steps) <= MAX_CATCHUP_TICKS * fleet.tick_s + 1e-9
        assert fleet.pacing.behind_s > fleet.tick_s  # vehicle time lags the clock ...
        assert fleet.now_s() < fleet.clock.now_s() - fleet.tick_s
        stopping = time.monotonic()
        await fleet.stop()
        assert time.monotonic() - stopping < 1.0  # ... and the fleet still stops at once

    asyncio.run(asyncio.wait_for(body(), 60.0))


def test_gcs_loss_failsafes_bring_both_personalities_down_over_udp() -> None:
    """The ground station's heartbeats stop for good: ArduCopter (FS_GCS_ENABLE 1, set by PARAM_SET)
    returns and lands, PX4 (NAV_DLL_ACT 3) holds and lands; neither crashes."""
    async def body() -> None:
        async with MavClient.opened() as client, \
                SimFleet(fleet_setups(["arducopter", "px4"]), gcs=client.address, shared_port=0,
                         clock=_clock()) as fleet:
            to = fleet.addresses[1]
            client.heartbeat(to)
            await client.wait_for(lambda: client.last(1, "HEARTBEAT") and client.last(2, "HEARTBEAT"), what="both")
            for sysid, name, value, kind in ((1, b"FS_GCS_ENABLE", 1.0, mavlink2.MAV_PARAM_TYPE_INT8),
                                             (1, b"RTL_ALT", 400.0, mavlink2.MAV_PARAM_TYPE_INT32),
                                             (2, b"NAV_DLL_ACT", 3.0, mavlink2.MAV_PARAM_TYPE_INT32)):
                raw = struct.unpack("<f", struct.pack("<i", int(value)))[0] if sysid == 2 else value
                client.send(client.mav.param_set_encode(sysid, 1, name, raw, kind), to)
                await client.wait_message(sysid, "PARAM_VALUE", lambda m, name=name: m.param_id == name.decode())
            assert await client.command(to, 1, mavlink2.MAV_CMD_DO_SET_MODE, 1, 4) == mavlink2.MAV_RESULT_ACCEPTED
            for sysid in (1, 2):
                client.heartbeat(to)
                assert await client.command(to, sysid, ARM, 1) == mavlink2.MAV_RESULT_ACCEPTED
                assert await client.command(to, sysid, mavlink2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan,
                                            math.nan, 3.0) == mavlink2.MAV_RESULT_ACCEPTED
            for _ in range(20):                          # 20 s of vehicle time with heartbeats at 1 Hz
                client.heartbeat(to)
                await asyncio.sleep(1.0)
            assert all(not fleet.vehicles[s].landed for s in (1, 2))
            mark = len(client.history)                   # silence from here
            await client.wait_message(1, "STATUSTEXT", lambda m: m.text == "GCS Failsafe", after=mark)
            await client.wait_message(1, "HEARTBEAT", lambda m: m.custom_mode == 6, after=mark)   # RTL
            await client.wait_message(2, "STATUSTEXT", lambda m: m.text == "Connection to ground station lost",
                                      after=mark)
            await client.wait_message(2, "HEARTBEAT", lambda m: m.custom_mode == (4 << 16) | (6 << 24),
                                      timeout_s=60.0, after=mark)                                  # AUTO.LAND
            await client.wait_for(lambda: all(not _armed(client, s) for s in (1, 2)), timeout_s=60.0,
                                  what="both disarmed on the ground")
            assert all(fleet.vehicles[s].landed and not fleet.vehicles[s].crashed for s in (1, 2))

    _run(body, timeout_s=300.0)


class _Recorder(asyncio.DatagramProtocol):
    """The raw datagrams a socket receives, with their source."""

    def __init__(self) -> None:
        self.datagrams: list[tuple[tuple[str, int], bytes]] = []
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.datagrams.append((addr, data))


def _record(shared: bool, full_buffer_sends: int = 0) -> list[tuple[int, bytes]]:
    """5 vehicle seconds of two vehicles' datagrams as a ground station receives them, in order:
    (the sending system id of its header, datagram). `full_buffer_sends`: that many of the fleet's first
    socket writes find the kernel's buffer full (BlockingIOError)."""
    async def body() -> list[tuple[int, bytes]]:
        loop = asyncio.get_running_loop()
        recorder = _Recorder()
        transport, _ = await loop.create_datagram_endpoint(lambda: recorder, local_addr=("127.0.0.1", 0))
        try:
            fleet = SimFleet(fleet_setups(["arducopter", "px4"], params={"stream_rates_hz": {33: 10.0, 1: 2.0}}),
                             gcs=transport.get_extra_info("sockname")[:2], shared_port=0 if shared else None,
                             clock=_clock())
            async with fleet:
                endpoints = list(set(fleet._endpoints.values()))
                stubs = [_FullThenFine(endpoint._sock, full_buffer_sends) for endpoint in endpoints]
                if full_buffer_sends:
                    for endpoint, stub in zip(endpoints, stubs):
                        endpoint._sock = stub  # type: ignore[assignment]
                await asyncio.sleep(5.0)
                assert not full_buffer_sends or all(stub._left == 0 for stub in stubs)  # each refused its n
        finally:
            transport.close()
        return [(data[5], data) for _, data in recorder.datagrams]

    return run_in_virtual_time(asyncio.wait_for(body(), 30.0))


class _FullThenFine:
    """A socket whose first `n` sendto calls find its buffer full (the kernel's EAGAIN)."""

    def __init__(self, sock: Any, n: int) -> None:
        self._sock, self._left = sock, n

    def sendto(self, data: bytes, address: tuple[str, int]) -> int:
        if self._left > 0:
            self._left -= 1
            raise BlockingIOError
        return int(self._sock.sendto(data, address))

    def close(self) -> None:
        self._sock.close()


@pytest.mark.parametrize("shared", [False, True])
def test_the_direct_socket_send_delivers_what_the_transport_does(shared: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    """The endpoint's fast path (its own socket) and the transport's sendto (fast paths off) put
    the same datagrams on the wire in the same order; writes the kernel refuses are queued by the
    transport, in order, and every datagram still arrives."""
    from vehicle_sim import fastpaths

    fast = _record(shared)
    monkeypatch.setattr(fastpaths, "ENABLED", False)
    reference = _record(shared)
    monkeypatch.setattr(fastpaths, "ENABLED", True)
    assert len(fast) > 100 and fast == reference
    assert _record(shared, full_buffer_sends=7) == fast


class _HoldingTransport:
    """A transport that holds what it is handed until `flush()`, as asyncio's does while the kernel
    refuses writes (a fake: a real kernel buffer cannot be made full on cue)."""

    def __init__(self, wire: list[tuple[tuple[str, int], bytes]]) -> None:
        self.wire, self.held = wire, []  # type: ignore[var-annotated]

    def sendto(self, data: bytes, address: tuple[str, int]) -> None:
        self.held.append((address, data))

    def get_write_buffer_size(self) -> int:
        return len(self.held)

    def flush(self) -> None:
        self.wire += self.held
        self.held = []

    def close(self) -> None:
        pass


class _RefusingSocket:
    """A socket that puts datagrams on `wire` and refuses (EAGAIN) the sends numbered in `refuse`."""

    def __init__(self, wire: list[tuple[tuple[str, int], bytes]], refuse: set[int]) -> None:
        self.wire, self.refuse, self.calls = wire, refuse, 0

    def sendto(self, data: bytes, address: tuple[str, int]) -> int:
        self.calls += 1
        if self.calls in self.refuse:
            raise BlockingIOError
        self.wire.append((address, data))
        return len(data)


def test_a_vehicles_batch_keeps_its_order_to_every_peer_when_the_kernel_refuses_one() -> None:
    """send_all: once the kernel refuses a write, the rest of the batch (and what follows, until the
    transport has sent what it holds) goes through the transport, so each peer gets a, b, c, d."""
    from vehicle_sim.runner import _Endpoint

    async def body() -> None:
        wire: list[tuple[tuple[str, int], bytes]] = []
        peers = [("127.0.0.1", 1), ("127.0.0.1", 2)]
        sock = _RefusingSocket(wire, refuse={2})  # a to the first peer goes, a to the second is refused
        endpoint = _Endpoint("v", lambda data, link: None, peers, False, sock)  # type: ignore[arg-type]
        transport = _HoldingTransport(wire)
        endpoint.connection_made(transport)  # type: ignore[arg-type]
        endpoint.send_all([b"a", b"b", b"c", b"d"])
        assert endpoint.tx_datagrams == 8 and len(transport.held) == 7
        endpoint.send(b"e")  # still held: queued behind them
        transport.flush()
        endpoint.send_all([b"f"])  # the transport is empty again: the socket's own send
        assert transport.held == [] and sock.calls == 4
        for peer in peers:
            assert [data for address, data in wire if address == peer] == [b"a", b"b", b"c", b"d", b"e", b"f"]
        assert endpoint.tx_datagrams == 12

    asyncio.run(body())
