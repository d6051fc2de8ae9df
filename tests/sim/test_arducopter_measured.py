"""The ArduCopter personality where real ArduCopter 4.5.4 SITL showed it wrong (measured with
tests/sitl/probe.py against the firmware built by tools/sitl/build_arducopter.sh; tests/sitl/
test_personality.py compares the two directly). Each value below is the firmware's, flown with
MAVLink bytes on the virtual clock:

- SYSID_THISMAV is INT16 (the simulator said INT8); WPNAV_SPEED's default is 1000 cm/s (500).
- DO_SET_MODE / SET_MODE of a mode ArduCopter lacks: FAILED and "No such mode 99" (DENIED, silent).
- A GUIDED takeoff leaves the ground 3.3 s after its ack (the simulator climbed at once): the
  altitude reads 0 and EXTENDED_SYS_STATE ON_GROUND until then, 2 m by ~6 s.
- Land complete ~2 s after touchdown (1 s): a LAND from 2 m disarms ~7 s after it began.
- HEARTBEAT system_status is STANDBY on the ground, armed or not, ACTIVE from lift-off (ACTIVE
  from the arm).
- STATUSTEXT "Arming motors" at an arm and "Disarming motors" at every disarm (the simulator said
  nothing at an arm and "Auto disarmed" / "Land complete: disarmed", texts ArduCopter has not).
- A fresh boot (``position_fix_s``, ``prearm_wait_s``): GLOBAL_POSITION_INT at 0/0 before the
  position estimate, arming refused (FAILED, "Arm: Need Position Estimate") with SYS_STATUS's
  PREARM_CHECK unhealthy until the EKF is ready; the bit follows every pre-arm check.
"""

from __future__ import annotations

import math
from typing import Any

import pytest
from test_core_firmware import AP_MODES, HOME, Timed

from vehicle_sim.mavframe import mavlink as M
from vehicle_sim.params import VehicleParams
from vehicle_sim.vehicle import SimVehicle

PREARM = M.MAV_SYS_STATUS_PREARM_CHECK


def _vehicle(**kwargs: Any) -> Timed:
    params = VehicleParams(personality="arducopter", home_lat_deg=HOME[0], home_lon_deg=HOME[1], **kwargs)
    d = Timed(SimVehicle(params, seed=5))
    for msg_id in (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, M.MAVLINK_MSG_ID_SYS_STATUS):
        d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 100_000)
    d.heartbeats = True
    d.run_for(0.5)
    return d


def _cmd(d: Timed, command: int, *params: float) -> int:
    """COMMAND_LONG now; its COMMAND_ACK's result (within 0.3 s)."""
    t = d.now_s
    d.command(command, *params)
    d.run_for(0.3)
    return int(d.first("COMMAND_ACK", t, lambda m: m.command == command)[1].result)


def _param(d: Timed, name: str) -> Any:
    d.send(d.enc.param_request_read_encode(1, 1, name.encode(), -1))
    d.run_for(0.3)
    return d.last("PARAM_VALUE")


def _armed_in_guided(d: Timed) -> None:
    assert _cmd(d, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AP_MODES["GUIDED"]) == 0
    assert _cmd(d, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0


def test_parameter_types_and_defaults_as_the_firmware_reports_them() -> None:
    d = _vehicle()
    sysid = _param(d, "SYSID_THISMAV")
    assert sysid.param_id == "SYSID_THISMAV" and sysid.param_type == M.MAV_PARAM_TYPE_INT16
    speed = _param(d, "WPNAV_SPEED")
    assert speed.param_id == "WPNAV_SPEED" and speed.param_value == 1000.0


def test_a_mode_arducopter_lacks_fails_and_says_so() -> None:
    d = _vehicle()
    assert _cmd(d, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 99) == M.MAV_RESULT_FAILED
    d.run_for(0.2)
    assert d.last("STATUSTEXT").text == "No such mode 99"
    d.send(d.enc.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 42))
    d.run_for(0.3)
    ack = d.last("COMMAND_ACK")
    assert ack.command == M.MAV_CMD_DO_SET_MODE and ack.result == M.MAV_RESULT_FAILED
    assert d.mode() == 0  # still STABILIZE


def test_a_takeoff_spools_up_on_the_ground_for_3_3_s_then_climbs() -> None:
    d = _vehicle()
    _armed_in_guided(d)
    t_ack = d.now_s
    assert _cmd(d, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 2.0) == 0
    d.run_for(8.0)
    positions = [(t - t_ack, m.relative_alt / 1000.0) for t, m in d.stamped
                 if t > t_ack and m.get_type() == "GLOBAL_POSITION_INT"]
    lift_s = next(t for t, alt in positions if alt > 0.02)
    assert 3.2 <= lift_s <= 3.6
    at_2m_s = next(t for t, alt in positions if alt >= 1.9)
    assert 4.5 <= at_2m_s <= 6.5  # real: 5.8 s
    states = [(t - t_ack, m.landed_state) for t, m in d.stamped if t > t_ack and m.get_type() == "EXTENDED_SYS_STATE"]
    assert all(s == M.MAV_LANDED_STATE_ON_GROUND for t, s in states if t < 3.2)
    assert any(s == M.MAV_LANDED_STATE_TAKEOFF for t, s in states if 3.4 < t < 5.0)
    # no auto-disarm meanwhile (the takeoff holds it), and the HEARTBEAT is STANDBY until lift-off
    beats = [(t - t_ack, m.system_status) for t, m in d.stamped if t > t_ack and m.get_type() == "HEARTBEAT"]
    assert all(s == M.MAV_STATE_STANDBY for t, s in beats if t < 3.2)
    assert all(s == M.MAV_STATE_ACTIVE for t, s in beats if t > 3.6)
    assert d.armed()


def test_land_complete_two_seconds_after_touchdown_and_standby_again() -> None:
    d = _vehicle()
    _armed_in_guided(d)
    assert _cmd(d, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 2.0) == 0
    d.run_for(8.0)
    assert _cmd(d, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AP_MODES["LAND"]) == 0
    t_land = d.now_s
    d.run_for(12.0)
    touchdown = next(t for t, m in d.stamped if t > t_land and m.get_type() == "GLOBAL_POSITION_INT" and m.relative_alt <= 0)
    disarmed, _ = d.first("HEARTBEAT", t_land, lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    on_ground, _ = d.first("EXTENDED_SYS_STATE", t_land, lambda m: m.landed_state == M.MAV_LANDED_STATE_ON_GROUND)
    assert 1.9 <= on_ground - touchdown <= 2.3
    assert 6.0 <= disarmed - t_land <= 8.0  # real: 6.9 s from 2 m
    assert d.first("STATUSTEXT", t_land, lambda m: m.text == "Disarming motors")
    assert d.last("HEARTBEAT").system_status == M.MAV_STATE_STANDBY


def test_a_fresh_boot_has_no_position_and_refuses_arming_until_its_estimate_is_ready() -> None:
    d = _vehicle(position_fix_s=10.0, prearm_wait_s=40.0)
    d.run_for(9.0)
    assert (d.last("GLOBAL_POSITION_INT").lat, d.last("GLOBAL_POSITION_INT").lon) == (0, 0)
    status = d.last("SYS_STATUS")
    assert status.onboard_control_sensors_present & status.onboard_control_sensors_enabled & PREARM
    assert not status.onboard_control_sensors_health & PREARM
    assert _cmd(d, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AP_MODES["GUIDED"]) == 0
    assert _cmd(d, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_FAILED
    d.run_for(0.2)
    assert d.last("STATUSTEXT").text == "Arm: Need Position Estimate"
    d.run_for(2.0)
    assert d.last("GLOBAL_POSITION_INT").lat == pytest.approx(HOME[0] * 1e7, abs=2)  # the fix, at home
    d.run_for(40.0 - d.vehicle.since_boot_s(d.now_s) + 0.5)
    assert d.last("SYS_STATUS").onboard_control_sensors_health & PREARM
    assert _cmd(d, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0


def test_the_prearm_bit_follows_every_prearm_check() -> None:
    d = _vehicle()
    assert d.last("SYS_STATUS").onboard_control_sensors_health & PREARM
    d.send(d.enc.param_set_encode(1, 1, b"BATT_LOW_VOLT", 12.9, M.MAV_PARAM_TYPE_REAL32))  # above the full pack
    d.run_for(1.5)
    assert not d.last("SYS_STATUS").onboard_control_sensors_health & PREARM
    assert _cmd(d, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_FAILED


def test_a_takeoff_resent_while_spooling_up_is_accepted_and_keeps_its_spool() -> None:
    """ArduCopter keeps land_complete through the throttle slew, so a copy is a new takeoff it
    accepts (Mode::do_user_takeoff); the throttle goes on from where it was: lift-off stays 3.3 s
    after the first."""
    d = _vehicle()
    _armed_in_guided(d)
    t_first = d.now_s
    assert _cmd(d, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 2.0) == 0
    d.run_for(1.5)
    assert _cmd(d, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 2.0) == 0
    d.run_for(3.0)
    lift_s = next(t for t, m in d.stamped if t > t_first and m.get_type() == "GLOBAL_POSITION_INT" and m.relative_alt > 20)
    assert 3.2 <= lift_s - t_first <= 3.6
    assert _cmd(d, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 2.0) == M.MAV_RESULT_FAILED  # in the air


def test_arming_and_disarming_say_what_arducopter_says() -> None:
    d = _vehicle()
    _armed_in_guided(d)
    assert _cmd(d, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == 0
    d.run_for(0.2)
    _armed_in_guided(d)
    d.run_for(10.5)  # DISARM_DELAY
    texts = [t for t in d.texts() if "motors" in t or "disarm" in t.lower()]
    assert texts == ["Arming motors", "Disarming motors", "Arming motors", "Disarming motors"]
