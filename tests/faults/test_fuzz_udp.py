"""MAVLink fuzzing over real UDP on 127.0.0.1: 10^5 seeded bad datagrams at the service's port and
at the simulator's port. No crash, no stalled reader (a valid message is still handled after the
flood), no change of state, drops counted (and, for the service, shown in the status line)."""

from __future__ import annotations

import asyncio
import logging
import re
import socket
from typing import Any

import pytest
from fault_helpers import demo_cfg
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.cli_mission import sim_config
from gcs.clock import ScaledClock
from gcs.core import GroundStation
from gcs.mavlink.codec import MavlinkCodec
from gcs.mavlink.fuzz import MavlinkFuzzer
from gcs.mavlink.messages import CommandAck
from gcs.service import run_service
from gcs.simharness import sim_setups
from gcs.status import summary_line
from vehicle_sim.runner import SimFleet

DATAGRAMS = 100_000
MAV_CMD_REQUEST_MESSAGE = 512
AUTOPILOT_VERSION = 148


async def _flood(sock: socket.socket, address: tuple[str, int], fuzzer: MavlinkFuzzer, n: int) -> int:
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


async def _until(predicate: Any, timeout_s: float) -> bool:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not predicate():
        if loop.time() > deadline:
            return False
        await asyncio.sleep(0.01)
    return True


def _udp() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    return sock


def test_fuzzing_the_service_port_changes_nothing_and_is_counted(caplog: pytest.LogCaptureFixture) -> None:
    cfg = sim_config(demo_cfg(), 0)
    station = GroundStation(cfg)
    fuzzer = MavlinkFuzzer(seed=6, fleet_system_ids=(1, 2, 3))

    async def main() -> dict[str, Any]:
        stop = asyncio.Event()
        ports: list[tuple[str, int]] = []
        task = asyncio.create_task(run_service(station, ScaledClock(1.0), stop=stop, install_signal_handlers=False,
                                               on_endpoints=lambda eps: ports.append(eps[0].local_address)))
        assert await _until(lambda: bool(ports), 10.0)
        fuzz, vehicle = _udp(), _udp()
        sent = await _flood(fuzz, ports[0], fuzzer, DATAGRAMS)
        received = station.counters["datagrams_in"]
        # The reader is not stalled: a valid heartbeat from vehicle 1 is handled at once.
        mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        vehicle.sendto(mav.heartbeat_encode(2, 3, 0, 4, 3, 3).pack(mav), ports[0])
        heard = await _until(lambda: station.fleet.records[1].heartbeat is not None, 10.0)
        stop.set()
        await asyncio.wait_for(task, 30.0)
        fuzz.close()
        vehicle.close()
        return {"sent": sent, "received": received, "heard": heard}

    with caplog.at_level(logging.ERROR):
        out = asyncio.run(asyncio.wait_for(main(), 120.0))
    assert out["heard"]
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]  # no handler blew up
    assert out["received"] > 0.5 * DATAGRAMS
    drops = station.codec.counters
    assert drops["bad_crc"] > 1000 and drops["truncated"] > 1000 and drops["unknown_msg_id"] > 100
    shown = int(re.search(r"dropped=(\d+)", summary_line(station, 0.0)).group(1))  # type: ignore[union-attr]
    assert shown > out["received"] * 0.5
    # No state changed: nobody heard but vehicle 1, nothing launched, every phase still standby.
    assert station.fleet.counters["unknown_system"] > 0
    assert all(station.fleet.records[s].heartbeat is None for s in (2, 3))
    assert station.planner.counters()["launches"] == 0
    assert {vm.phase.value for vm in station.planner.vehicles} == {"standby"}


def test_fuzzing_the_simulator_port_changes_nothing_and_the_vehicle_still_answers() -> None:
    cfg = demo_cfg()
    fuzzer = MavlinkFuzzer(seed=9, fleet_system_ids=(1,), gcs_system_id=cfg.link.gcs_system_id)

    async def main() -> dict[str, Any]:
        loop = asyncio.get_running_loop()
        gcs = _udp()
        fleet = SimFleet(sim_setups(cfg)[:1], gcs=gcs.getsockname(), speedup=1.0, seed=1)
        await fleet.start()
        try:
            sim = fleet.vehicles[1]
            mode_before = sim.mode_name
            address = fleet.addresses[1]
            fuzz = _udp()
            sent = await _flood(fuzz, address, fuzzer, DATAGRAMS)
            garbage = sim.counters.garbage_bytes
            # Not stalled: a valid request from the ground station is answered.
            mav = mavlink2.MAVLink(None, srcSystem=cfg.link.gcs_system_id, srcComponent=190)
            request = mav.command_long_encode(1, 1, MAV_CMD_REQUEST_MESSAGE, 0, AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
            codec = MavlinkCodec(src_system=cfg.link.gcs_system_id)
            acked = False
            deadline = loop.time() + 10.0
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
            fuzz.close()
            return {"sent": sent, "acked": acked, "mode_before": mode_before, "mode": sim.mode_name,
                    "armed": sim.armed, "garbage": garbage, "errors": fleet.stepper.links[1].receive_errors,
                    "rejected": sim.counters.rejected_commands, "rx": sim.counters.received_messages}
        finally:
            await fleet.stop()
            gcs.close()

    out = asyncio.run(asyncio.wait_for(main(), 120.0))
    assert out["acked"]
    assert out["errors"] == 0  # the vehicle never raised on a datagram
    assert out["garbage"] > 10 * DATAGRAMS  # bytes skipped and counted
    assert not out["armed"] and out["mode"] == out["mode_before"]
    assert out["rejected"] == 0  # no fuzz frame even reached the command handler
