"""The status streams a full ground station expects, over real UDP (127.0.0.1, port 0) in virtual
time: PX4's default set (VFR_HUD, ESTIMATOR_STATUS, RC_CHANNELS, SERVO_OUTPUT_RAW; SYSTEM_TIME only
when asked, as v1.14's normal mode) to a GCS that never asks, ArduCopter's REQUEST_DATA_STREAM
groups carrying them, REQUEST_MESSAGE of each, MISSION_SET_CURRENT answered by MISSION_CURRENT,
plausible values that follow the vehicle's state."""

from __future__ import annotations

import asyncio

import pytest
from conftest import MavClient, fleet_setups
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from virtual_time import loop_clocks, run_in_virtual_time

from vehicle_sim.runner import SimFleet
from vehicle_sim.status_streams import UNIX_EPOCH_AT_BOOT_S

M = mavlink2
NAV_GOOD = (M.EKF_ATTITUDE | M.EKF_VELOCITY_HORIZ | M.EKF_POS_HORIZ_ABS | M.EKF_POS_VERT_ABS)


def _count(client: MavClient, msg_type: str, start_s: float, end_s: float) -> int:
    return sum(1 for t, m in client.history if start_s <= t < end_s and m.get_type() == msg_type)


def _run(body) -> None:
    run_in_virtual_time(asyncio.wait_for(body(), 30.0))


def test_px4_streams_its_normal_mode_status_set_unasked() -> None:
    async def body() -> None:
        async with MavClient.opened() as gcs, \
                SimFleet(fleet_setups(["px4"]), gcs=gcs.address, clock=loop_clocks()[1]) as fleet:
            await asyncio.sleep(12.0)
            start, end = 2.0, 12.0
            rates = {name: _count(gcs, name, start, end) / (end - start)
                     for name in ("VFR_HUD", "SYSTEM_TIME", "ESTIMATOR_STATUS", "RC_CHANNELS", "SERVO_OUTPUT_RAW")}
            assert rates == pytest.approx({"VFR_HUD": 4.0, "SYSTEM_TIME": 0.0, "ESTIMATOR_STATUS": 0.5,
                                           "RC_CHANNELS": 5.0, "SERVO_OUTPUT_RAW": 1.0}, abs=0.15)
            mark = len(gcs.history)
            assert await gcs.command(fleet.addresses[1], 1, M.MAV_CMD_REQUEST_MESSAGE,
                                     M.MAVLINK_MSG_ID_SYSTEM_TIME) == M.MAV_RESULT_ACCEPTED
            st = await gcs.wait_message(1, "SYSTEM_TIME", after=mark, timeout_s=1.0)
            # Unix time runs with vehicle time from a fixed date; time_boot_ms as every stream.
            assert st.time_unix_usec - UNIX_EPOCH_AT_BOOT_S * 1_000_000 == pytest.approx(st.time_boot_ms * 1000, abs=1000)
            assert 12_000 <= st.time_boot_ms <= 13_000
            est = gcs.last(1, "ESTIMATOR_STATUS")
            assert est.flags & NAV_GOOD == NAV_GOOD and est.pos_horiz_ratio < 1.0
            assert gcs.last(1, "SERVO_OUTPUT_RAW").servo1_raw == 1000  # disarmed
            rc = gcs.last(1, "RC_CHANNELS")
            assert rc.chancount == 8 and rc.chan3_raw == 1000 and rc.chan9_raw == 65535

    _run(body)


def test_arducopter_sends_nothing_unasked_then_the_groups_carry_the_status_messages() -> None:
    async def body() -> None:
        async with MavClient.opened() as gcs, \
                SimFleet(fleet_setups(["arducopter"]), gcs=gcs.address, clock=loop_clocks()[1]) as fleet:
            to = fleet.addresses[1]
            await asyncio.sleep(3.0)
            assert {m.get_type() for _, m in gcs.history} == {"HEARTBEAT"}  # SRn_ defaults are 0 for Copter
            for group in (M.MAV_DATA_STREAM_EXTENDED_STATUS, M.MAV_DATA_STREAM_RC_CHANNELS, M.MAV_DATA_STREAM_EXTRA3):
                gcs.send(gcs.mav.request_data_stream_encode(1, 1, group, 2, 1), to)
            loop = asyncio.get_running_loop()
            start = loop.time() + 1.0
            await asyncio.sleep(6.0)
            end = loop.time()
            for name in ("MISSION_CURRENT", "RC_CHANNELS", "SERVO_OUTPUT_RAW", "SYSTEM_TIME", "EKF_STATUS_REPORT"):
                assert _count(gcs, name, start, end) / (end - start) == pytest.approx(2.0, abs=0.25), name
            assert not gcs.of_type(1, "ESTIMATOR_STATUS") and not gcs.of_type(1, "VFR_HUD")
            ekf = gcs.last(1, "EKF_STATUS_REPORT")
            assert ekf.flags & NAV_GOOD == NAV_GOOD and ekf.pos_horiz_variance < 1.0
            mc = gcs.last(1, "MISSION_CURRENT")
            assert (mc.seq, mc.total, mc.mission_state) == (0, 1, M.MISSION_STATE_NO_MISSION)  # home only
            # Armed on the ground, the motors spin at idle.
            assert await gcs.command(to, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
            await gcs.wait_message(1, "SERVO_OUTPUT_RAW", lambda m: m.servo1_raw == 1100)

    _run(body)


@pytest.mark.parametrize("personality", ["arducopter", "px4"])
def test_request_message_answers_each_status_message(personality: str) -> None:
    names = ("SYSTEM_TIME", "MISSION_CURRENT", "RC_CHANNELS", "SERVO_OUTPUT_RAW", "EKF_STATUS_REPORT",
             "ESTIMATOR_STATUS")

    async def body() -> None:
        async with MavClient.opened() as gcs, \
                SimFleet(fleet_setups([personality]), gcs=gcs.address, clock=loop_clocks()[1]) as fleet:
            to = fleet.addresses[1]
            await gcs.wait_message(1, "HEARTBEAT")
            for name in names:
                msg_id = getattr(M, f"MAVLINK_MSG_ID_{name}")
                mark = len(gcs.history)
                assert await gcs.command(to, 1, M.MAV_CMD_REQUEST_MESSAGE, msg_id) == M.MAV_RESULT_ACCEPTED
                await gcs.wait_message(1, name, after=mark, timeout_s=1.0)

    _run(body)


def test_mission_set_current_is_answered_by_mission_current() -> None:
    async def body() -> None:
        async with MavClient.opened() as gcs, \
                SimFleet(fleet_setups(["arducopter"]), gcs=gcs.address, clock=loop_clocks()[1]) as fleet:
            to = fleet.addresses[1]
            await gcs.wait_message(1, "HEARTBEAT")
            gcs.send(gcs.mav.mission_set_current_encode(1, 1, 0), to)
            mc = await gcs.wait_message(1, "MISSION_CURRENT", timeout_s=1.0)
            assert (mc.seq, mc.total) == (0, 1)
            mark = len(gcs.history)
            gcs.send(gcs.mav.mission_set_current_encode(1, 1, 5), to)  # beyond the mission: refused
            text = await gcs.wait_message(1, "STATUSTEXT", after=mark, timeout_s=1.0)
            assert "out of range" in text.text
            assert fleet.vehicles[1].missions.current_seq == 0

    _run(body)
