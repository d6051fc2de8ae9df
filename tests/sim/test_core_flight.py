"""SimVehicle flown with MAVLink bytes in virtual time: both personalities, modes, semantics."""

from __future__ import annotations

import math
from typing import Any

import pytest
from pymavlink import mavutil

from vehicle_sim.autopilot.personality import PX4
from vehicle_sim.driver import VehicleDriver
from vehicle_sim.mavframe import mavlink as M
from vehicle_sim.params import VehicleParams
from vehicle_sim.vehicle import SimVehicle

R_EARTH_M = 6378137.0
HOME = (47.3977, 8.5456)


def _driver(personality: str, **kwargs: Any) -> VehicleDriver:
    params = VehicleParams(personality=personality, home_lat_deg=HOME[0], home_lon_deg=HOME[1], **kwargs)
    d = VehicleDriver(SimVehicle(params, seed=3))
    for msg_id in (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                   M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, M.MAVLINK_MSG_ID_BATTERY_STATUS,
                   M.MAVLINK_MSG_ID_ATTITUDE):
        d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 100_000)
    d.run_for(0.5)
    return d


def _mode(d: VehicleDriver) -> str:
    return mavutil.mode_string_v10(d.last("HEARTBEAT"))


def _local(d: VehicleDriver) -> tuple[float, float, float]:
    m = d.last("LOCAL_POSITION_NED")
    return m.x, m.y, m.z


def _stream_velocity(vn: float, ve: float, vd: float):
    def each(d: VehicleDriver) -> None:
        d.velocity(vn, ve, vd)
    return each


def _takeoff(d: VehicleDriver, alt_m: float) -> None:
    if d.vehicle.params.personality == "arducopter":
        d.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
              alt_m if d.vehicle.params.personality == "arducopter" else alt_m + d.vehicle.params.home_alt_m)
    d.run_for(8.0 if d.vehicle.params.personality == "arducopter" else 8.0 + PX4.takeoff_spool_s)


def _offboard(d: VehicleDriver) -> None:
    d.run_for(1.0, _stream_velocity(0.0, 0.0, 0.0))
    d.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
    d.run_for(1.1, _stream_velocity(0.0, 0.0, 0.0))     # a HEARTBEAT shows the new mode


@pytest.mark.parametrize("personality", ["arducopter", "px4"])
def test_arm_takeoff_velocity_legs_land(personality: str) -> None:
    d = _driver(personality)
    hb = d.last("HEARTBEAT")
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.type == M.MAV_TYPE_QUADROTOR
    assert hb.autopilot == (M.MAV_AUTOPILOT_ARDUPILOTMEGA if personality == "arducopter" else M.MAV_AUTOPILOT_PX4)
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert d.last("EXTENDED_SYS_STATE").landed_state == M.MAV_LANDED_STATE_ON_GROUND

    _takeoff(d, 2.5)   # PX4 would raise a takeoff below MIS_TAKEOFF_ALT (2.5 m) to it
    assert all(r == M.MAV_RESULT_ACCEPTED for _, r in d.acks())
    assert d.last("HEARTBEAT").base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert d.last("GLOBAL_POSITION_INT").relative_alt == pytest.approx(2500, abs=100)
    assert _mode(d) == ("GUIDED" if personality == "arducopter" else "LOITER")
    assert d.last("EXTENDED_SYS_STATE").landed_state == M.MAV_LANDED_STATE_IN_AIR

    if personality == "px4":
        _offboard(d)
        assert _mode(d) == "OFFBOARD"
    start = _local(d)
    # Leg 1: north at 1 m/s for 5 s; leg 2: east at 0.5 m/s for 4 s.
    d.run_for(5.0, _stream_velocity(1.0, 0.0, 0.0))
    mid = _local(d)
    assert mid[0] - start[0] == pytest.approx(5.0 - 0.4, abs=0.3)   # lag of one time constant
    assert abs(mid[1] - start[1]) < 0.05
    assert mid[2] == pytest.approx(-2.5, abs=0.1)
    d.run_for(4.0, _stream_velocity(0.0, 0.5, 0.0))
    end = _local(d)
    assert end[1] - mid[1] == pytest.approx(2.0 - 0.2, abs=0.3)
    assert end[0] - mid[0] == pytest.approx(0.4, abs=0.15)          # the north leg's lag runs out
    gpi = d.last("GLOBAL_POSITION_INT")
    lat = HOME[0] + math.degrees(end[0] / R_EARTH_M)
    lon = HOME[1] + math.degrees(end[1] / (R_EARTH_M * math.cos(math.radians(HOME[0]))))
    assert gpi.lat == pytest.approx(lat * 1e7, abs=2)
    assert gpi.lon == pytest.approx(lon * 1e7, abs=2)

    d.command(M.MAV_CMD_NAV_LAND)
    d.run_for(1.0, _stream_velocity(0.0, 0.0, 0.0) if personality == "px4" else None)
    assert _mode(d) == "LAND"
    assert d.last("EXTENDED_SYS_STATE").landed_state == M.MAV_LANDED_STATE_LANDING
    d.run_for(10.0)
    assert _local(d)[2] == pytest.approx(0.0, abs=1e-6)
    assert d.last("EXTENDED_SYS_STATE").landed_state == M.MAV_LANDED_STATE_ON_GROUND
    assert not d.last("HEARTBEAT").base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert d.vehicle.counters.rejected_commands == 0


def test_arducopter_stops_three_seconds_after_last_velocity_command() -> None:
    d = _driver("arducopter")
    _takeoff(d, 2.0)
    d.run_for(3.0, _stream_velocity(1.0, 0.0, 0.0))
    t_last = d.now_s
    x_last = _local(d)[0]
    d.run_for(2.5)
    moving = d.last("LOCAL_POSITION_NED")
    assert moving.vx == pytest.approx(1.0, abs=0.05)              # still flying the last command
    d.run_until(t_last + 3.0 + 1.0)
    assert d.last("LOCAL_POSITION_NED").vx < 0.5                   # braking
    d.run_until(t_last + 3.0 + 4.0)
    stopped = d.last("LOCAL_POSITION_NED")
    assert abs(stopped.vx) < 0.05
    assert stopped.x - x_last == pytest.approx(3.0 + 0.4, abs=0.4)  # 3 s at 1 m/s plus braking
    assert _mode(d) == "GUIDED"
    d.run_for(5.0)
    assert d.last("LOCAL_POSITION_NED").x == pytest.approx(stopped.x, abs=0.05)   # holds there


def test_px4_offboard_needs_setpoint_stream_and_falls_back_to_posctl_until_it_streams_again() -> None:
    d = _driver("px4")
    _takeoff(d, 2.0)
    d.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
    d.run_for(0.2)
    assert d.acks(M.MAV_CMD_DO_SET_MODE)[-1][1] == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert _mode(d) == "LOITER"
    # A setpoint older than one period of the 2 Hz minimum stream rate is no signal.
    d.velocity(0.0, 0.0, 0.0)
    d.run_for(0.6)
    d.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
    d.run_for(0.1)
    assert d.acks(M.MAV_CMD_DO_SET_MODE)[-1][1] == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert d.vehicle.mode_name == "AUTO.LOITER"
    _offboard(d)
    assert d.acks(M.MAV_CMD_DO_SET_MODE)[-1][1] == M.MAV_RESULT_ACCEPTED
    assert _mode(d) == "OFFBOARD"
    d.run_for(2.0, _stream_velocity(0.0, 1.0, 0.0))
    t_last = d.now_s
    d.run_until(t_last + 0.9)
    assert d.vehicle.mode_name == "OFFBOARD"
    d.run_until(t_last + 1.2)
    # COM_OBL_RC_ACT 0 (v1.14 failsafe.cpp): Position mode while the signal is lost, holding there
    assert d.vehicle.mode_name == "POSCTL"
    assert "Failsafe activated\t" in d.texts()
    d.run_for(3.0)
    assert _mode(d) == "POSCTL"
    assert abs(d.last("LOCAL_POSITION_NED").vy) < 0.05
    # not latched: the user's mode is still OFFBOARD, and it is back as soon as setpoints stream
    d.run_for(1.2, _stream_velocity(0.0, 1.0, 0.0))
    assert _mode(d) == "OFFBOARD" and len(d.acks(M.MAV_CMD_DO_SET_MODE)) == 3  # without a command
    assert d.last("LOCAL_POSITION_NED").vy > 0.5


@pytest.mark.parametrize("personality", ["arducopter", "px4"])
def test_rtl_flies_home_and_lands(personality: str) -> None:
    d = _driver(personality, rtl_alt_m=3.0)
    _takeoff(d, 2.0)
    if personality == "px4":
        _offboard(d)
    d.run_for(4.0, _stream_velocity(1.0, 1.0, 0.0))
    assert math.hypot(*_local(d)[:2]) > 4.0
    d.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    d.run_for(2.0)
    assert _mode(d) == "RTL"
    assert d.last("LOCAL_POSITION_NED").z < -2.0
    d.run_for(40.0)
    x, y, z = _local(d)
    assert math.hypot(x, y) < 0.3 and z == pytest.approx(0.0, abs=1e-6)
    assert not d.vehicle.armed


def test_px4_takeoff_uses_amsl_altitude_and_mis_takeoff_alt_when_nan() -> None:
    d = _driver("px4", home_alt_m=400.0)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    d.run_for(1.0)
    assert _mode(d) == "TAKEOFF"
    d.run_for(8.0)
    assert d.last("GLOBAL_POSITION_INT").relative_alt == pytest.approx(2500, abs=100)
    assert d.last("GLOBAL_POSITION_INT").alt == pytest.approx(402_500, abs=100)
    assert _mode(d) == "LOITER"


def test_position_and_body_frame_setpoints() -> None:
    d = _driver("arducopter")
    _takeoff(d, 2.0)
    d.position(3.0, -2.0, -2.5)
    d.run_for(12.0)
    x, y, z = _local(d)
    assert (x, y, z) == pytest.approx((3.0, -2.0, -2.5), abs=0.05)
    # Body-frame velocity with the nose east (yaw 90 deg): forward is east.
    d.position(3.0, -2.0, -2.5, type_mask=0x09F8, yaw_rad=math.pi / 2)
    d.run_for(3.0)
    assert d.last("ATTITUDE").yaw == pytest.approx(math.pi / 2, abs=0.01)
    start = _local(d)

    def forward(drv: VehicleDriver) -> None:
        drv.velocity(1.0, 0.0, 0.0, frame=M.MAV_FRAME_BODY_NED)
    d.run_for(3.0, forward)
    end = _local(d)
    assert end[1] - start[1] > 2.0
    assert abs(end[0] - start[0]) < 0.1


def test_setpoints_outside_guided_are_refused_on_arducopter() -> None:
    d = _driver("arducopter")
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.run_for(0.2)
    d.velocity(1.0, 0.0, -1.0)
    d.run_for(1.0)
    assert d.vehicle.counters.rejected_commands == 1
    assert _local(d) == (0.0, 0.0, 0.0)


def test_arducopter_auto_disarms_when_left_armed_on_the_ground() -> None:
    d = _driver("arducopter", disarm_delay_s=10.0)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.run_for(9.0)
    assert d.vehicle.armed
    d.run_for(2.0)
    assert not d.vehicle.armed
    assert not d.last("HEARTBEAT").base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


@pytest.mark.parametrize("personality", ["arducopter", "px4"])
def test_reposition_flies_to_a_global_point(personality: str) -> None:
    d = _driver(personality)
    _takeoff(d, 2.0)
    north, east = 4.0, -3.0
    lat = HOME[0] + math.degrees(north / R_EARTH_M)
    lon = HOME[1] + math.degrees(east / (R_EARTH_M * math.cos(math.radians(HOME[0]))))
    d.send(d.enc.command_int_encode(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION, 0, 0,
                                    -1, 0, 0, math.nan, round(lat * 1e7), round(lon * 1e7), 3.0))
    d.run_for(15.0)
    assert d.acks(M.MAV_CMD_DO_REPOSITION) == [(M.MAV_CMD_DO_REPOSITION, M.MAV_RESULT_ACCEPTED)]
    assert _local(d) == pytest.approx((north, east, -3.0), abs=0.05)
    assert _mode(d) == ("GUIDED" if personality == "arducopter" else "LOITER")


def test_local_offset_frame_moves_relative_to_the_vehicle() -> None:
    d = _driver("arducopter")
    _takeoff(d, 2.0)
    start = _local(d)
    d.position(1.0, 1.0, 0.0, frame=M.MAV_FRAME_LOCAL_OFFSET_NED)
    d.run_for(10.0)
    assert _local(d) == pytest.approx((start[0] + 1.0, start[1] + 1.0, start[2]), abs=0.05)


def test_rtl_on_the_ground_stays_down() -> None:
    d = _driver("arducopter")
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    d.run_for(3.0)
    assert d.acks(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)[-1][1] == M.MAV_RESULT_ACCEPTED
    assert _local(d) == (0.0, 0.0, 0.0)
