"""Stream rates kept per peer over real UDP (127.0.0.1, port 0) in virtual time: a second ground
station's REQUEST_DATA_STREAM / SET_MESSAGE_INTERVAL changes what it gets, never the station's
streams (ArduPilot keeps rates per channel); replies to commands reach both."""

from __future__ import annotations

import asyncio

import pytest
from conftest import MavClient, fleet_setups
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from virtual_time import loop_clocks, run_in_virtual_time

from vehicle_sim.runner import SimFleet

GPI = mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
WINDOW_S = 5.0


def _rate_hz(client: MavClient, sysid: int, msg_type: str, start_s: float, end_s: float) -> float:
    """Messages of msg_type from sysid received in [start_s, end_s) of loop time, per second."""
    n = sum(1 for t, m in client.history
            if start_s <= t < end_s and m.get_srcSystem() == sysid and m.get_type() == msg_type)
    return n / (end_s - start_s)


@pytest.mark.parametrize("shared", [False, True])
@pytest.mark.parametrize("personality", ["arducopter", "px4"])
def test_two_gcs_peers_each_get_the_rates_they_asked_for(personality: str, shared: bool) -> None:
    async def body() -> None:
        async with MavClient.opened() as station, MavClient.opened() as other, \
                SimFleet(fleet_setups([personality]), gcs=station.address, shared_port=0 if shared else None,
                         clock=loop_clocks()[1]) as fleet:
            to = fleet.addresses[1]
            await station.wait_message(1, "HEARTBEAT")
            station.request_interval(to, 1, GPI, 10.0)
            other.heartbeat(to)
            await other.wait_message(1, "HEARTBEAT")
            if personality == "arducopter":  # the group request a second GCS (MAVProxy) sends
                other.send(other.mav.request_data_stream_encode(1, 1, mavlink2.MAV_DATA_STREAM_ALL, 4, 1), to)
            else:
                other.request_interval(to, 1, GPI, 4.0)
            await other.wait_message(1, "GLOBAL_POSITION_INT")
            loop = asyncio.get_running_loop()
            start = loop.time() + 1.0
            await asyncio.sleep(1.0 + WINDOW_S)
            end = loop.time()
            assert _rate_hz(station, 1, "GLOBAL_POSITION_INT", start, end) == pytest.approx(10.0, abs=0.5)
            assert _rate_hz(other, 1, "GLOBAL_POSITION_INT", start, end) == pytest.approx(4.0, abs=0.5)
            assert _rate_hz(station, 1, "HEARTBEAT", start, end) == pytest.approx(1.0, abs=0.25)
            assert _rate_hz(other, 1, "HEARTBEAT", start, end) == pytest.approx(1.0, abs=0.25)
            vehicle = fleet.vehicles[1]
            assert vehicle.stream_rates_hz(0)[GPI] == pytest.approx(10.0)
            assert vehicle.stream_rates_hz(1)[GPI] == pytest.approx(4.0)
            # A command's ack goes to every peer, from whichever it came.
            mark_s, mark_o = len(station.history), len(other.history)
            assert await other.command(to, 1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink2.MAV_RESULT_ACCEPTED
            await station.wait_message(1, "COMMAND_ACK", after=mark_s)
            assert other.of_type(1, "COMMAND_ACK") and len(other.history) > mark_o

    run_in_virtual_time(asyncio.wait_for(body(), 30.0))
