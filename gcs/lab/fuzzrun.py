"""Flood the service's and the simulator's UDP ports with ``gcs.mavlink.fuzz`` datagrams, then check
that each still answers a valid message. Shared by tests/faults/test_fuzz_udp.py (bounded) and
benchmarks/fuzz_links.py (longer runs); the callers judge the returned figures.
"""

from __future__ import annotations

import asyncio
import itertools
import socket
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.config.schema import MissionConfig
from gcs.edge.clock import ScaledClock
from gcs.edge.service import run_service
from gcs.lab.harness import sim_config, sim_setups
from gcs.mavlink.codec import MavlinkCodec
from gcs.mavlink.fuzz import MavlinkFuzzer
from gcs.mavlink.messages import CommandAck
from gcs.station.ground_station import GroundStation
from vehicle_sim.runner import SimFleet

MAV_CMD_REQUEST_MESSAGE = 512
AUTOPILOT_VERSION = 148


def udp_socket() -> socket.socket:
    """A non-blocking UDP socket on 127.0.0.1, any free port."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    return sock


async def flood(sock: socket.socket, address: tuple[str, int], fuzzer: MavlinkFuzzer, n: int) -> int:
    """Send ``n`` fuzz datagrams, yielding to the loop after each (an asyncio datagram endpoint
    reads one per loop iteration; every 1000th is a burst of 50 unpaced: a flood)."""
    sent = 0
    for i, datagram in enumerate(fuzzer.datagrams(n)):
        try:
            sock.sendto(datagram, address)
            sent += 1
        except BlockingIOError:
            await asyncio.sleep(0.002)
        if i % 1000 >= 50:
            await asyncio.sleep(0)
    return sent


async def wait_until(predicate: Callable[[], bool], timeout_s: float) -> bool:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not predicate():
        if loop.time() > deadline:
            return False
        await asyncio.sleep(0.01)
    return True


async def fuzz_service(cfg: MissionConfig, fuzzer: MavlinkFuzzer, n: int, answer_timeout_s: float = 10.0) -> dict[str, Any]:
    """Flood a running service (no vehicles), then send vehicle 1's stream (HEARTBEATs and
    positions, which bind its slot).

    Returns sent, received (datagrams handled by the end of the flood), wall_s, heard (the
    heartbeat was handled) and the ``station`` itself for its counters and mission state.
    """
    station = GroundStation(sim_config(cfg, 0))
    stop = asyncio.Event()
    ports: list[tuple[str, int]] = []
    task = asyncio.create_task(run_service(station, ScaledClock(1.0), stop=stop, install_signal_handlers=False,
                                           on_endpoints=lambda eps: ports.extend(a for a in [eps[0].local_address] if a)))
    fuzz, vehicle = udp_socket(), udp_socket()
    try:  # the sockets and the service are closed however this ends (no ResourceWarning later)
        if not await wait_until(lambda: bool(ports), 10.0):
            raise RuntimeError("the service did not open its port")
        t0 = time.perf_counter()
        sent = await flood(fuzz, ports[0], fuzzer, n)
        wall_s = time.perf_counter() - t0
        received = station.counters["datagrams_in"]
        # vehicle 1's stream (HEARTBEAT at 2 Hz, positions at 10 Hz): what a slot binds to
        mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        heartbeat = mav.heartbeat_encode(2, 3, 0, 4, 3, 3).pack(mav)
        position = mav.global_position_int_encode(0, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav)

        async def stream() -> None:
            for k in itertools.count():
                vehicle.sendto(heartbeat if k % 5 == 0 else position, ports[0])
                await asyncio.sleep(0.1)

        streaming = asyncio.create_task(stream())
        try:
            heard = await wait_until(lambda: station.fleet.records[1].heartbeat is not None, answer_timeout_s)
        finally:
            streaming.cancel()
            await asyncio.gather(streaming, return_exceptions=True)
    finally:
        stop.set()
        await asyncio.wait_for(task, 30.0)
        fuzz.close()
        vehicle.close()
    return {"sent": sent, "received": received, "wall_s": wall_s, "heard": heard, "station": station}


async def fuzz_sim(cfg: MissionConfig, fuzzer: MavlinkFuzzer, n: int, answer_timeout_s: float = 10.0) -> dict[str, Any]:
    """Flood one simulated vehicle's port, then ask it (REQUEST_MESSAGE) for an acknowledgement.

    Returns sent, wall_s, acked, its mode before and after, armed, garbage bytes counted by the end
    of the flood, receive errors, rejected commands and messages received.
    """
    loop = asyncio.get_running_loop()
    gcs, fuzz = udp_socket(), udp_socket()
    fleet = SimFleet(sim_setups(cfg)[:1], gcs=gcs.getsockname(), speedup=1.0, seed=1)
    try:
        await fleet.start()
        sim = fleet.vehicles[1]
        mode_before = sim.mode_name
        address = fleet.addresses[1]
        t0 = time.perf_counter()
        sent = await flood(fuzz, address, fuzzer, n)
        wall_s = time.perf_counter() - t0
        garbage = sim.counters.garbage_bytes
        mav = mavlink2.MAVLink(None, srcSystem=cfg.link.gcs_system_id, srcComponent=190)
        request = mav.command_long_encode(1, 1, MAV_CMD_REQUEST_MESSAGE, 0, AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        codec = MavlinkCodec(src_system=cfg.link.gcs_system_id)
        acked = False
        deadline = loop.time() + answer_timeout_s
        while not acked and loop.time() < deadline:
            gcs.sendto(request.pack(mav), address)
            end = loop.time() + 0.5
            while not acked and loop.time() < end:
                try:
                    data = gcs.recv(65535)
                except BlockingIOError:
                    await asyncio.sleep(0.01)
                    continue
                acked = any(isinstance(f.message, CommandAck) and f.message.command == MAV_CMD_REQUEST_MESSAGE
                            for f in codec.decode_frames(data))
        return {"sent": sent, "wall_s": wall_s, "acked": acked, "mode_before": mode_before, "mode": sim.mode_name,
                "armed": sim.armed, "garbage": garbage, "errors": fleet.stepper.links[1].receive_errors,
                "rejected": sim.counters.rejected_commands, "rx": sim.counters.received_messages}
    finally:
        await fleet.stop()
        gcs.close()
        fuzz.close()
