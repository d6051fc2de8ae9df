"""A pymavlink ground station flies each personality over real UDP on 127.0.0.1 (port 0 everywhere).

arm -> takeoff -> velocity legs -> land, asserting mode changes (HEARTBEAT.custom_mode, armed flag)
and positions (LOCAL_POSITION_NED, GLOBAL_POSITION_INT). In virtual time (``virtual_time``): the
vehicles and the client share the loop's clock, so the client's waits time out in vehicle seconds
and its setpoint stream (its own task) keeps its vehicle-time rate however loaded the machine is
(ArduCopter's 3 s velocity timeout and PX4's 1 s offboard loss are vehicle seconds too).
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator

import pytest
from conftest import (
    ARDUCOPTER_MODES,
    PX4_AUTO_LAND,
    PX4_AUTO_LOITER,
    PX4_OFFBOARD,
    MavClient,
    fleet_setups,
)
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from virtual_time import loop_clocks, run_in_virtual_time

from vehicle_sim.runner import SimFleet

ARMED = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
CUSTOM = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
TAKEOFF_ALT_M = 2.5  # PX4 raises a lower takeoff to MIS_TAKEOFF_ALT (2.5 m)


@contextlib.asynccontextmanager
async def streaming(client: MavClient, to: tuple[str, int], sysid: int, velocity: list[float],
                    rate_hz: float = 20.0) -> AsyncIterator[None]:
    """Stream velocity setpoints (the list may be changed in place) until the block ends."""

    async def loop() -> None:
        while True:
            client.velocity(to, sysid, *velocity)
            client.heartbeat(to)
            await asyncio.sleep(1.0 / rate_hz)

    task = asyncio.create_task(loop())
    try:
        yield
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


def _local(client: MavClient, sysid: int) -> tuple[float, float, float]:
    msg = client.last(sysid, "LOCAL_POSITION_NED")
    return (msg.x, msg.y, msg.z) if msg is not None else (float("nan"),) * 3


def _relative_alt_m(client: MavClient, sysid: int) -> float:
    msg = client.last(sysid, "GLOBAL_POSITION_INT")
    return msg.relative_alt / 1000.0 if msg is not None else float("nan")


def _heartbeat(client: MavClient, sysid: int):
    return client.last(sysid, "HEARTBEAT")


async def _connect(client: MavClient, fleet: SimFleet, sysid: int, autopilot: int) -> tuple[str, int]:
    to = fleet.addresses[sysid]
    hb = await client.wait_message(sysid, "HEARTBEAT", timeout_s=5.0)
    assert hb.autopilot == autopilot
    assert hb.get_srcComponent() == 1
    assert hb.base_mode & CUSTOM and not hb.base_mode & ARMED
    client.heartbeat(to)
    client.request_telemetry(to, sysid, rate_hz=10.0)
    await client.wait_message(sysid, "LOCAL_POSITION_NED", timeout_s=5.0)
    await client.wait_message(sysid, "GLOBAL_POSITION_INT", timeout_s=5.0)
    return to


async def _fly_velocity_leg(client: MavClient, to: tuple[str, int], sysid: int, vn: float, ve: float,
                            distance_m: float) -> tuple[float, float]:
    """Stream (vn, ve) until the vehicle has moved `distance_m`; returns (d_north, d_east)."""
    n0, e0, _ = _local(client, sysid)
    async with streaming(client, to, sysid, [vn, ve, 0.0]):
        await client.wait_for(
            lambda: ((_local(client, sysid)[0] - n0) ** 2 + (_local(client, sysid)[1] - e0) ** 2) ** 0.5 >= distance_m,
            timeout_s=15.0, what=f"vehicle {sysid} to fly {distance_m} m at ({vn}, {ve}) m/s")
    n1, e1, _ = _local(client, sysid)
    return n1 - n0, e1 - e0


def test_arducopter_arm_takeoff_velocity_legs_land() -> None:
    async def body() -> None:
        async with MavClient.opened() as client, \
                SimFleet(fleet_setups(["arducopter"]), gcs=client.address, clock=loop_clocks()[1]) as fleet:
            sysid = 1
            to = await _connect(client, fleet, sysid, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA)

            # Takeoff while disarmed is refused.
            assert await client.command(to, sysid, mavlink2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0,
                                        TAKEOFF_ALT_M) != mavlink2.MAV_RESULT_ACCEPTED
            assert await client.command(to, sysid, mavlink2.MAV_CMD_DO_SET_MODE, CUSTOM,
                                        ARDUCOPTER_MODES["GUIDED"]) == mavlink2.MAV_RESULT_ACCEPTED
            await client.wait_for(lambda: _heartbeat(client, sysid).custom_mode == ARDUCOPTER_MODES["GUIDED"],
                                  what="GUIDED in HEARTBEAT")
            assert await client.command(to, sysid, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
            await client.wait_for(lambda: _heartbeat(client, sysid).base_mode & ARMED, what="armed flag")
            assert await client.command(to, sysid, mavlink2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0,
                                        TAKEOFF_ALT_M) == 0
            await client.wait_for(lambda: _relative_alt_m(client, sysid) >= 0.9 * TAKEOFF_ALT_M,
                                  timeout_s=15.0, what="takeoff altitude")

            d_north, d_east = await _fly_velocity_leg(client, to, sysid, 1.0, 0.0, 2.0)
            assert d_north >= 1.9 and abs(d_east) < 0.3
            d_north, d_east = await _fly_velocity_leg(client, to, sysid, 0.0, -1.0, 2.0)
            assert d_east <= -1.7 and abs(d_north) < 0.6  # the first leg's velocity decays meanwhile

            # No new setpoint: ArduCopter stops the vehicle within 3 s (vehicle time) and holds there.
            await client.wait_for(lambda: abs(client.last(sysid, "LOCAL_POSITION_NED").vx) < 0.05
                                  and abs(client.last(sysid, "LOCAL_POSITION_NED").vy) < 0.05,
                                  timeout_s=10.0, what="stop after the velocity timeout")
            assert _relative_alt_m(client, sysid) == pytest.approx(TAKEOFF_ALT_M, abs=0.3)

            assert await client.command(to, sysid, mavlink2.MAV_CMD_NAV_LAND) == 0
            await client.wait_for(lambda: _heartbeat(client, sysid).custom_mode == ARDUCOPTER_MODES["LAND"],
                                  what="LAND in HEARTBEAT")
            await client.wait_for(lambda: not _heartbeat(client, sysid).base_mode & ARMED
                                  and _relative_alt_m(client, sysid) < 0.1,
                                  timeout_s=20.0, what="touchdown and disarm")

    run_in_virtual_time(asyncio.wait_for(body(), 120.0))


def test_px4_arm_takeoff_offboard_velocity_legs_land() -> None:
    async def body() -> None:
        async with MavClient.opened() as client, \
                SimFleet(fleet_setups(["px4"]), gcs=client.address, clock=loop_clocks()[1]) as fleet:
            sysid = 1
            to = await _connect(client, fleet, sysid, mavlink2.MAV_AUTOPILOT_PX4)
            assert await client.command(to, sysid, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
            await client.wait_for(lambda: _heartbeat(client, sysid).base_mode & ARMED, what="armed flag")
            assert await client.command(to, sysid, mavlink2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0,
                                        TAKEOFF_ALT_M) == 0
            await client.wait_for(lambda: _relative_alt_m(client, sysid) >= 0.9 * TAKEOFF_ALT_M,
                                  timeout_s=15.0, what="takeoff altitude")
            await client.wait_for(lambda: _heartbeat(client, sysid).custom_mode == PX4_AUTO_LOITER,
                                  timeout_s=10.0, what="AUTO.LOITER after takeoff")

            # OFFBOARD without a setpoint stream is refused.
            assert await client.command(to, sysid, mavlink2.MAV_CMD_DO_SET_MODE, CUSTOM, 6, 0) != 0
            velocity = [1.0, 0.0, 0.0]
            n0, e0, _ = _local(client, sysid)
            async with streaming(client, to, sysid, velocity):
                await asyncio.sleep(0)  # let the stream start before asking for offboard
                await client.wait_message(sysid, "HEARTBEAT", timeout_s=2.0)
                assert await client.command(to, sysid, mavlink2.MAV_CMD_DO_SET_MODE, CUSTOM, 6, 0) == 0
                await client.wait_for(lambda: _heartbeat(client, sysid).custom_mode == PX4_OFFBOARD,
                                      what="OFFBOARD in HEARTBEAT")
                await client.wait_for(lambda: _local(client, sysid)[0] - n0 >= 2.0, timeout_s=15.0,
                                      what="north leg")
                velocity[:] = [0.0, 1.0, 0.0]
                n1, e1, _ = _local(client, sysid)
                await client.wait_for(lambda: _local(client, sysid)[1] - e1 >= 2.0, timeout_s=15.0,
                                      what="east leg")
                assert abs(_local(client, sysid)[0] - n1) < 0.6
            # Setpoints stop: PX4 falls back to Position mode after COM_OF_LOSS_T (COM_OBL_RC_ACT 0).
            await client.wait_for(lambda: _heartbeat(client, sysid).custom_mode != PX4_OFFBOARD,
                                  timeout_s=10.0, what="offboard loss -> POSCTL")
            assert _heartbeat(client, sysid).custom_mode == 3 << 16  # POSCTL
            assert _relative_alt_m(client, sysid) == pytest.approx(TAKEOFF_ALT_M, abs=0.3)

            assert await client.command(to, sysid, mavlink2.MAV_CMD_NAV_LAND) == 0
            await client.wait_for(lambda: _heartbeat(client, sysid).custom_mode == PX4_AUTO_LAND,
                                  what="AUTO.LAND in HEARTBEAT")
            await client.wait_for(lambda: not _heartbeat(client, sysid).base_mode & ARMED
                                  and _relative_alt_m(client, sysid) < 0.1,
                                  timeout_s=20.0, what="touchdown and disarm")

    run_in_virtual_time(asyncio.wait_for(body(), 120.0))
