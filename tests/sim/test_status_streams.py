"""The status streams a full ground station expects, over real UDP (127.0.0.1, port 0) in virtual
time: PX4's default set (VFR_HUD, ESTIMATOR_STATUS, RC_CHANNELS, SERVO_OUTPUT_RAW; SYSTEM_TIME only
when asked, as v1.14's normal mode) to a GCS that never asks, ArduCopter's REQUEST_DATA_STREAM
groups carrying them, REQUEST_MESSAGE of each, MISSION_SET_CURRENT answered by MISSION_CURRENT,
plausible values that follow the vehicle's state."""

from __future__ import annotations

import asyncio
import math

import pytest
from conftest import ORIGIN, MavClient, fleet_setups
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from virtual_time import loop_clocks, run_in_virtual_time

from vehicle_sim.geo import ned_to_latlon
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
            assert (mc.seq, mc.total, mc.mission_state) == (0, 0, M.MISSION_STATE_NO_MISSION)  # home only, left out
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


def _waypoint(north_m: float, east_m: float, alt_m: float = 5.0) -> object:
    lat, lon = ned_to_latlon(ORIGIN["lat_deg"], ORIGIN["lon_deg"], north_m, east_m)
    return M.MAVLink_mission_item_int_message(1, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT,
                                              0, 1, 0, 0, 0, 0, round(lat * 1e7), round(lon * 1e7), alt_m, 0)


def test_mission_set_current_is_answered_by_mission_current_arducopter() -> None:
    """ArduCopter answers with MISSION_CURRENT of the seq asked (total without home) and ignores
    a seq outside the mission (GCS_MAVLINK::handle_mission_set_current)."""
    async def body() -> None:
        async with MavClient.opened() as gcs, \
                SimFleet(fleet_setups(["arducopter"]), gcs=gcs.address, clock=loop_clocks()[1]) as fleet:
            to = fleet.addresses[1]
            await gcs.wait_message(1, "HEARTBEAT")
            mark = len(gcs.history)
            gcs.send(gcs.mav.mission_set_current_encode(1, 1, 0), to)  # home alone: no mission to set
            await asyncio.sleep(1.0)
            assert not [m for _, m in gcs.history[mark:] if m.get_type() == "MISSION_CURRENT"]
            wps = [_waypoint(0.0, 0.0), _waypoint(5.0, 0.0), _waypoint(5.0, 5.0)]  # item 0 is taken as home
            assert await gcs.upload_plan(to, 1, wps) == M.MAV_MISSION_ACCEPTED
            gcs.send(gcs.mav.mission_set_current_encode(1, 1, 2), to)
            mc = await gcs.wait_message(1, "MISSION_CURRENT", timeout_s=1.0)
            assert (mc.seq, mc.total, mc.mission_state) == (2, 2, M.MISSION_STATE_NOT_STARTED)
            mark = len(gcs.history)
            gcs.send(gcs.mav.mission_set_current_encode(1, 1, 5), to)  # beyond the mission: ignored
            await asyncio.sleep(1.0)
            assert not [m for _, m in gcs.history[mark:] if m.get_type() == "MISSION_CURRENT"]
            assert fleet.vehicles[1].autopilot.mission.wire_seq == 2

    _run(body)


def test_mission_set_current_px4_streams_the_new_current_and_refuses_outside() -> None:
    """PX4 streams MISSION_CURRENT at 10 Hz while it has a mission (seq only), so the new seq
    follows; a seq outside the mission is "WPM: WP CURR CMD: Not in list"."""
    async def body() -> None:
        async with MavClient.opened() as gcs, \
                SimFleet(fleet_setups(["px4"]), gcs=gcs.address, clock=loop_clocks()[1]) as fleet:
            to = fleet.addresses[1]
            await gcs.wait_message(1, "HEARTBEAT")
            assert not gcs.of_type(1, "MISSION_CURRENT")  # no mission, none streamed
            assert await gcs.upload_plan(to, 1, [_waypoint(5.0, 0.0), _waypoint(5.0, 5.0)]) == M.MAV_MISSION_ACCEPTED
            loop = asyncio.get_running_loop()
            start = loop.time()
            await asyncio.sleep(2.0)
            assert _count(gcs, "MISSION_CURRENT", start, start + 2.0) == pytest.approx(20, abs=2)
            gcs.send(gcs.mav.mission_set_current_encode(1, 1, 1), to)
            mc = await gcs.wait_message(1, "MISSION_CURRENT", lambda m: m.seq == 1, timeout_s=1.0)
            assert (mc.total, mc.mission_state) == (0, 0)  # v1.14 fills in the seq only
            mark = len(gcs.history)
            gcs.send(gcs.mav.mission_set_current_encode(1, 1, 7), to)
            text = await gcs.wait_message(1, "STATUSTEXT", after=mark, timeout_s=1.0)
            assert text.text == "WPM: WP CURR CMD: Not in list" and text.severity == M.MAV_SEVERITY_CRITICAL
            assert fleet.vehicles[1].autopilot.mission.wire_seq == 1

    _run(body)


def test_raw_sensors_follow_the_flight_in_the_arducopter_group_and_px4_unasked() -> None:
    """RAW_IMU and SCALED_PRESSURE in ArduCopter's RAW_SENSORS group; PX4 streams SCALED_PRESSURE
    unasked at 1 Hz (v1.14's normal mode) and RAW_IMU only when asked. At rest the
    accelerometer reads -1 g on z and the field is the dipole's; the pressure is the ISA's at the
    altitude and falls ~0.12 hPa per metre climbed; in flight the specific force rotated by
    ATTITUDE back to NED is the acceleration minus gravity."""
    async def body() -> None:
        async with MavClient.opened() as gcs, \
                SimFleet(fleet_setups(["arducopter", "px4"]), gcs=gcs.address, clock=loop_clocks()[1]) as fleet:
            to = fleet.addresses[1]
            await gcs.wait_message(1, "HEARTBEAT")
            gcs.send(gcs.mav.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_RAW_SENSORS, 4, 1), to)
            gcs.request_interval(to, 1, M.MAVLINK_MSG_ID_ATTITUDE, 4.0)
            loop = asyncio.get_running_loop()
            start = loop.time() + 1.0
            await asyncio.sleep(5.0)
            for name in ("RAW_IMU", "SCALED_PRESSURE"):
                n = sum(1 for t, m in gcs.history if start <= t < start + 4.0 and m.get_type() == name
                        and m.get_srcSystem() == 1)
                assert n == pytest.approx(16, abs=1), name
            assert not [m for m in gcs.of_type(2, "RAW_IMU")]  # PX4: not in its unasked set
            assert 3 <= len(gcs.of_type(2, "SCALED_PRESSURE")) <= 5
            imu, baro = gcs.last(1, "RAW_IMU"), gcs.last(1, "SCALED_PRESSURE")
            assert (imu.xacc, imu.yacc, imu.zacc) == (0, 0, -1000)
            assert math.hypot(imu.xmag, imu.ymag, imu.zmag) == pytest.approx(494, abs=3) and imu.zmag > 400
            assert baro.press_abs == pytest.approx(1013.25, abs=0.01) and baro.temperature == 1500
            ground_hpa = baro.press_abs
            assert await gcs.command(to, 1, M.MAV_CMD_DO_SET_MODE, 1, 4) == M.MAV_RESULT_ACCEPTED
            assert await gcs.command(to, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
            assert await gcs.command(to, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0) == M.MAV_RESULT_ACCEPTED
            await gcs.wait_message(1, "SCALED_PRESSURE", lambda m: m.press_abs < ground_hpa - 1.15, timeout_s=20.0)
            await asyncio.sleep(2.0)  # the takeoff done: GUIDED takes setpoints
            gcs.velocity(to, 1, 4.0, 0.0)  # accelerate north: the vehicle pitches and the IMU sees it
            mark = len(gcs.history)
            await asyncio.sleep(0.6)
            pairs, att = [], None  # each RAW_IMU with the ATTITUDE of the same instant (same 4 Hz ticks)
            for _, m in gcs.history[mark:]:
                if m.get_srcSystem() == 1 and m.get_type() == "ATTITUDE":
                    att = m
                elif m.get_srcSystem() == 1 and m.get_type() == "RAW_IMU" and att is not None:
                    pairs.append((m, att))
            imu, att = pairs[-1]
            assert att.pitch < -0.02 and imu.xacc != 0
            cr, sr, cp, sp = math.cos(att.roll), math.sin(att.roll), math.cos(att.pitch), math.sin(att.pitch)
            cy, sy = math.cos(att.yaw), math.sin(att.yaw)
            x, y, z = imu.xacc, imu.yacc, imu.zacc  # body -> NED by R = Rz(yaw) Ry(pitch) Rx(roll)
            down = -sp * x + sr * cp * y + cr * cp * z
            assert down == pytest.approx(-1000.0, abs=120)  # level flight: ~ -1 g vertically
            north = cp * cy * x + (sr * sp * cy - cr * sy) * y + (cr * sp * cy + sr * sy) * z
            assert north > 50.0  # the forward acceleration, in mG

    _run(body)
