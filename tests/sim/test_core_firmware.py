"""What the firmware does on its own, flown with MAVLink bytes on the virtual clock: auto-disarm
timers, the first landed state after a stream request, GCS-loss and battery failsafes, a fence
breach, and mode changes from a second ground station."""

from __future__ import annotations

import math
import struct
from itertools import pairwise
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from vehicle_sim.autopilot.personality import PX4
from vehicle_sim.driver import VehicleDriver
from vehicle_sim.geo import ned_to_latlon
from vehicle_sim.mavframe import mavlink as M
from vehicle_sim.params import BatteryParams, VehicleParams
from vehicle_sim.vehicle import SimVehicle

HOME = (47.3977, 8.5456)
ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED
AP_MODES = {"GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9, "BRAKE": 17}
PX4_POSCTL, PX4_LOITER, PX4_RTL, PX4_LAND = 3 << 16, (4 << 16) | (3 << 24), (4 << 16) | (5 << 24), (4 << 16) | (6 << 24)


class Timed(VehicleDriver):
    """A driver that stamps every decoded message with the driver time it arrived at, and sends
    the ground station's HEARTBEAT at 1 Hz while `heartbeats` is on."""

    def __init__(self, vehicle: SimVehicle, **kwargs: Any) -> None:
        super().__init__(vehicle, **kwargs)
        self.stamped: list[tuple[float, Any]] = []
        self.heartbeats = False
        self.last_heartbeat_s = -math.inf

    def step(self) -> list[Any]:
        if self.heartbeats and self.now_s - self.last_heartbeat_s >= 1.0 - 1e-9:
            self.send(self.enc.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
            self.last_heartbeat_s = self.now_s
        out = super().step()
        self.stamped.extend((self.now_s, m) for m in out)
        return out

    def first(self, msg_type: str, after_s: float = -math.inf, cond: Any = None) -> tuple[float, Any]:
        for t, m in self.stamped:
            if t > after_s and m.get_type() == msg_type and (cond is None or cond(m)):
                return t, m
        raise LookupError(f"no {msg_type} after {after_s}")

    def mode(self) -> int:
        return int(self.last("HEARTBEAT").custom_mode)

    def armed(self) -> bool:
        return bool(self.last("HEARTBEAT").base_mode & ARMED)


def _timed(personality: str, streams: bool = True, **kwargs: Any) -> Timed:
    kwargs.setdefault("ardupilot_stream_buckets", True)
    params = VehicleParams(personality=personality, home_lat_deg=HOME[0], home_lon_deg=HOME[1], **kwargs)
    d = Timed(SimVehicle(params, seed=5))
    if streams:
        for msg_id in (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
                       M.MAVLINK_MSG_ID_SYS_STATUS):
            d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 200_000)
    d.run_for(0.5)
    return d


def _takeoff(d: Timed, alt_m: float = 3.0) -> None:
    if d.vehicle.params.personality == "arducopter":
        d.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AP_MODES["GUIDED"])
        d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, alt_m)
    else:
        d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, alt_m)
        d.run_for(PX4.takeoff_spool_s)  # PX4: spool-up and the takeoff ramp on the ground first
    d.run_for(6.0)
    assert -d.vehicle.state.pos_ned_m[2] == pytest.approx(alt_m, abs=0.2)


def _arm_time(d: Timed) -> float:
    return d.first("COMMAND_ACK", cond=lambda m: m.command == M.MAV_CMD_COMPONENT_ARM_DISARM)[0]


# ---- auto-disarm -----------------------------------------------------------------------------------
@pytest.mark.parametrize("personality", ["arducopter", "px4"])
def test_armed_without_takeoff_disarms_at_ten_seconds_not_before(personality: str) -> None:
    d = _timed(personality)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    armed_at = d.vehicle.time_s
    d.run_until(armed_at + 9.9)
    assert d.vehicle.armed                     # DISARM_DELAY / COM_DISARM_PRFLT: 10 s, not before
    d.run_until(armed_at + 10.2)               # one physics step (0.1 s) of resolution
    assert not d.vehicle.armed
    disarmed = [e for e in d.vehicle.events if e.kind == "disarmed"]
    assert len(disarmed) == 1 and armed_at + 10.0 - 1e-9 <= disarmed[0].t_s <= armed_at + 10.1 + 1e-9
    # commander's arm_disarm_reason_str (PX4); ArduCopter 4.5.4 says "Disarming motors" (AP_Arming)
    assert ("Disarmed by auto preflight disarming\t" if personality == "px4" else "Disarming motors") in d.texts()


def test_arducopter_disarm_delay_is_a_parameter_and_zero_turns_it_off() -> None:
    d = _timed("arducopter")
    d.send(d.enc.param_set_encode(1, 1, b"DISARM_DELAY", 3.0, M.MAV_PARAM_TYPE_INT8))
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.run_for(3.2)
    assert not d.vehicle.armed
    d.send(d.enc.param_set_encode(1, 1, b"DISARM_DELAY", 0.0, M.MAV_PARAM_TYPE_INT8))
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.run_for(60.0)
    assert d.vehicle.armed


def test_arducopter_disarms_ten_seconds_after_a_guided_landing() -> None:
    d = _timed("arducopter")
    _takeoff(d, 2.0)
    descent_t = d.now_s
    d.run_for(8.0, lambda drv: drv.velocity(0.0, 0.0, 0.5))      # descend in GUIDED to the ground
    assert d.vehicle.landed and d.vehicle.armed                  # GUIDED does not disarm at touchdown
    land_t = d.first("EXTENDED_SYS_STATE", after_s=descent_t,
                     cond=lambda m: m.landed_state == M.MAV_LANDED_STATE_ON_GROUND)[0]
    d.run_for(12.0)
    disarm_t = next(e.t_s for e in d.vehicle.events if e.kind == "disarmed")
    # land detected (2 s on the ground), then DISARM_DELAY 10 s; ON_GROUND is seen at 5 Hz
    assert 10.0 - 0.3 <= disarm_t - land_t <= 10.0 + 0.3


def test_px4_disarms_com_disarm_land_after_a_landing() -> None:
    d = _timed("px4")
    _takeoff(d, 2.5)
    d.command(M.MAV_CMD_NAV_LAND)
    d.run_for(10.0)
    landed = next(e.t_s for e in d.vehicle.events if e.kind == "disarmed")
    on_ground = d.first("EXTENDED_SYS_STATE", after_s=_arm_time(d) + 3.0,
                        cond=lambda m: m.landed_state == M.MAV_LANDED_STATE_ON_GROUND)[0]
    assert 2.0 - 0.3 <= landed - on_ground <= 2.0 + 0.3   # COM_DISARM_LAND 2 s


# ---- the first landed state ------------------------------------------------------------------------
@pytest.mark.parametrize("how", ["message_interval", "data_stream"])
def test_arducopter_arm_is_acked_before_the_first_landed_state(how: str) -> None:
    d = _timed("arducopter", streams=False)
    d.run_for(0.37)                               # any phase: ArduPilot starts a new bucket at the request
    asked_at = d.now_s
    if how == "message_interval":
        d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1_000_000)
    else:
        d.send(d.enc.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_EXTENDED_STATUS, 1, 1))
    d.run_for(0.01)
    d.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AP_MODES["GUIDED"])
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.run_for(12.0)
    ack_t = _arm_time(d)
    first_t, first = d.first("EXTENDED_SYS_STATE")
    assert ack_t < first_t
    assert first_t - asked_at == pytest.approx(1.0, abs=0.06)   # one interval after the request
    assert first.landed_state == M.MAV_LANDED_STATE_ON_GROUND
    # The station that read "armed, landed state unknown" as airborne never took off: auto-disarm.
    assert not d.vehicle.armed and any(e.kind == "disarmed" for e in d.vehicle.events)
    stamps = [t for t, m in d.stamped if m.get_type() == "EXTENDED_SYS_STATE"]
    assert [round(b - a, 3) for a, b in pairwise(stamps)] == [1.0] * (len(stamps) - 1)


def test_without_buckets_streams_tick_on_multiples_of_their_interval() -> None:
    d = _timed("arducopter", streams=False, ardupilot_stream_buckets=False)
    d.run_for(0.37)
    d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1_000_000)
    d.run_for(3.0)
    stamps = [t for t, m in d.stamped if m.get_type() == "EXTENDED_SYS_STATE"]
    assert stamps[:3] == pytest.approx([1.0, 2.0, 3.0], abs=1e-9)


def test_arducopter_stream_joins_the_bucket_of_its_rate() -> None:
    d = _timed("arducopter", streams=False)
    d.run_for(0.3)
    d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1_000_000)
    bucket_at = d.vehicle.time_s
    d.run_for(0.6)
    d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1_000_000)
    asked_at = d.now_s
    d.run_for(3.0)
    local = [m.time_boot_ms for m in d.by_type["LOCAL_POSITION_NED"]]
    ext_t = d.first("EXTENDED_SYS_STATE")[0]
    assert local[:3] == [round((bucket_at + k) * 1000) for k in (1.0, 2.0, 3.0)]  # first tick one interval on
    assert ext_t == pytest.approx(bucket_at + 1.0, abs=1e-9)   # joins those ticks ...
    assert ext_t - asked_at == pytest.approx(0.4, abs=1e-9)    # ... sooner than an interval after its request


def test_px4_streams_the_landed_state_before_any_request() -> None:
    d = _timed("px4", streams=False)
    d.run_until(1.0)
    assert d.first("EXTENDED_SYS_STATE")[1].landed_state == M.MAV_LANDED_STATE_ON_GROUND  # 1 Hz from boot


# ---- GCS loss --------------------------------------------------------------------------------------
def _fly_then_go_silent(personality: str, **firmware: float) -> tuple[Timed, float]:
    d = _timed(personality, firmware_params=firmware or None)
    d.heartbeats = True
    _takeoff(d, 3.0)
    if personality == "arducopter":
        d.run_for(3.0, lambda drv: drv.velocity(1.0, 0.0, 0.0))
    else:
        d.run_for(3.0)
    d.heartbeats = False
    return d, d.last_heartbeat_s


@pytest.mark.parametrize(("enable", "mode"), [(1, AP_MODES["RTL"]), (5, AP_MODES["LAND"])])
def test_arducopter_gcs_loss_failsafe_after_fs_gcs_timeout(enable: int, mode: int) -> None:
    d, silent_at = _fly_then_go_silent("arducopter", FS_GCS_ENABLE=enable, RTL_ALT=500)
    d.run_for(40.0)
    t, hb = d.first("HEARTBEAT", after_s=silent_at, cond=lambda m: m.custom_mode != AP_MODES["GUIDED"])
    assert hb.custom_mode == mode
    assert 5.0 < t - silent_at <= 5.0 + 0.1 + 1.0 + 0.06     # past FS_GCS_TIMEOUT, seen at the next 1 Hz HEARTBEAT
    text_t = d.first("STATUSTEXT", after_s=silent_at, cond=lambda m: m.text == "GCS Failsafe")[0]
    assert 5.0 < text_t - silent_at <= 5.0 + 0.15
    # Down and disarmed by itself: RTL back at home, LAND where it was.
    assert d.vehicle.landed and not d.vehicle.armed and not d.vehicle.crashed
    north = d.vehicle.state.pos_ned_m[0]
    assert (abs(north) < 0.3) if enable == 1 else (north > 2.5)
    if enable == 1:
        assert max(-m.z for m in d.by_type["LOCAL_POSITION_NED"]) == pytest.approx(5.0, abs=0.2)  # RTL_ALT 5 m


def test_arducopter_gcs_loss_is_off_by_default() -> None:
    d, _ = _fly_then_go_silent("arducopter")
    d.run_for(30.0)
    assert d.mode() == AP_MODES["GUIDED"] and d.vehicle.armed and not d.vehicle.landed
    assert not any("GCS" in t for t in d.texts())


def test_px4_datalink_loss_returns_after_com_dl_loss_t_and_the_hold() -> None:
    d, silent_at = _fly_then_go_silent("px4", NAV_DLL_ACT=2, RTL_RETURN_ALT=5.0)
    d.run_for(60.0)
    t_hold, _ = d.first("HEARTBEAT", after_s=silent_at + 10.0, cond=lambda m: m.custom_mode == PX4_LOITER)
    t_rtl, _ = d.first("HEARTBEAT", after_s=silent_at, cond=lambda m: m.custom_mode == PX4_RTL)
    text_t = d.first("STATUSTEXT", cond=lambda m: m.text == "Connection to ground station lost")[0]
    assert 10.0 < text_t - silent_at <= 10.15                       # COM_DL_LOSS_T 10 s
    assert 15.0 < t_rtl - silent_at <= 15.0 + 0.15 + 1.06          # then COM_FAIL_ACT_T 5 s in hold
    assert t_hold < t_rtl
    assert d.vehicle.landed and not d.vehicle.armed and not d.vehicle.crashed


def test_px4_datalink_loss_without_nav_dll_act_only_reports() -> None:
    d, _ = _fly_then_go_silent("px4")
    d.run_for(30.0)
    assert "Connection to ground station lost" in d.texts()
    assert d.mode() == PX4_LOITER and d.vehicle.armed and not d.vehicle.landed


# ---- battery failsafe latch ------------------------------------------------------------------------
def test_arducopter_low_battery_failsafe_lands_latches_and_a_fresh_pack_clears_it() -> None:
    d = _timed("arducopter", battery=BatteryParams(capacity_scale=0.2), low_voltage_v=11.4,
               low_battery_timer_s=2.0, low_battery_action="land", swap_s=5.0)
    _takeoff(d, 2.0)
    while d.vehicle.armed and d.now_s < 300.0:
        d.step()
    assert "Battery Failsafe" in d.texts() and d.vehicle.landed and not d.vehicle.crashed
    assert d.last("HEARTBEAT").system_status == M.MAV_STATE_CRITICAL
    d.run_for(1.0)
    assert not d.last("SYS_STATUS").onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_BATTERY
    # Landed at home (it took off there): before the crew has swapped the pack, arming is refused ...
    assert d.vehicle.counters.swaps == 0
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.run_for(0.2)
    assert d.acks(M.MAV_CMD_COMPONENT_ARM_DISARM)[-1][1] == M.MAV_RESULT_FAILED
    assert d.texts()[-1] == "PreArm: Battery failsafe"
    # ... and with the fresh pack (swap_s 5 s after it was left disarmed at home) the latch is gone.
    d.run_for(5.0)
    assert d.vehicle.counters.swaps == 1 and d.last("HEARTBEAT").system_status == M.MAV_STATE_STANDBY
    d.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AP_MODES["GUIDED"])  # not from LAND
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.run_for(0.2)
    assert d.acks(M.MAV_CMD_COMPONENT_ARM_DISARM)[-1][1] == M.MAV_RESULT_ACCEPTED


# ---- a second ground station -----------------------------------------------------------------------
@pytest.mark.parametrize(("personality", "target"), [("arducopter", AP_MODES["LOITER"]), ("px4", PX4_POSCTL)])
def test_a_second_gcs_switches_modes_by_command_and_by_set_mode(personality: str, target: int) -> None:
    d = _timed(personality)
    _takeoff(d, 2.5)   # PX4's MIS_TAKEOFF_ALT: a lower takeoff would be raised to it
    other = mavlink2.MAVLink(None, srcSystem=200, srcComponent=190)

    def from_other(msg: Any) -> None:
        d.send_bytes(msg.pack(other))
        other.seq = (other.seq + 1) % 256

    if personality == "arducopter":
        from_other(other.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                             target, 0, 0, 0, 0, 0))
    else:
        from_other(other.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                             3, 0, 0, 0, 0, 0))
    d.run_for(1.1)
    ack = d.last("COMMAND_ACK")
    assert (ack.command, ack.result, ack.target_system) == (M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_ACCEPTED, 200)
    assert d.mode() == target
    back = AP_MODES["GUIDED"] if personality == "arducopter" else PX4_LOITER
    from_other(other.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, back))
    d.run_for(1.1)
    assert d.last("COMMAND_ACK").target_system == 200 and d.mode() == back


# ---- fence breach ----------------------------------------------------------------------------------
def _upload_fence(d: Timed, corners_ned_m: list[tuple[float, float]]) -> None:
    n = len(corners_ned_m)
    d.send(d.enc.mission_count_encode(1, 1, n, M.MAV_MISSION_TYPE_FENCE))
    for seq, (north, east) in enumerate(corners_ned_m):
        d.run_for(0.05)
        req = d.last("MISSION_REQUEST" if d.vehicle.params.personality == "arducopter" else "MISSION_REQUEST_INT")
        assert req.seq == seq and req.mission_type == M.MAV_MISSION_TYPE_FENCE
        lat, lon = ned_to_latlon(HOME[0], HOME[1], north, east)
        d.send(d.enc.mission_item_int_encode(1, 1, seq, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                                             0, 1, n, 0, 0, 0, round(lat * 1e7), round(lon * 1e7), 0.0,
                                             M.MAV_MISSION_TYPE_FENCE))
    d.run_for(0.05)
    ack = d.last("MISSION_ACK")
    assert (ack.type, ack.mission_type) == (M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_FENCE)


def test_arducopter_polygon_breach_returns_home_and_lands() -> None:
    d = _timed("arducopter", firmware_params={"FENCE_ENABLE": 1, "FENCE_TYPE": 4, "RTL_ALT": 400})
    geofence = M.MAV_SYS_STATUS_GEOFENCE
    d.run_for(1.0)
    s0 = d.last("SYS_STATUS")
    assert not s0.onboard_control_sensors_present & geofence       # no polygon yet
    _upload_fence(d, [(-5.0, -5.0), (-5.0, 5.0), (5.0, 5.0), (5.0, -5.0)])
    d.run_for(1.0)
    s1 = d.last("SYS_STATUS")
    assert s1.onboard_control_sensors_present & s1.onboard_control_sensors_enabled & s1.onboard_control_sensors_health \
        & geofence
    _takeoff(d, 2.0)
    d.run_for(10.0, lambda drv: drv.velocity(1.0, 0.0, 0.0) if drv.mode() == AP_MODES["GUIDED"] else None)
    t_breach = d.first("STATUSTEXT", cond=lambda m: m.text == "Fence Breached")[0]
    at_breach = [m for t, m in d.stamped if m.get_type() == "LOCAL_POSITION_NED" and t <= t_breach + 1e-9][-1]
    assert at_breach.x == pytest.approx(5.0, abs=0.25)
    assert d.mode() == AP_MODES["RTL"]
    breached = [m for t, m in d.stamped if m.get_type() == "SYS_STATUS" and t_breach <= t <= t_breach + 1.0]
    assert breached and not breached[0].onboard_control_sensors_health & geofence
    d.run_for(40.0)
    assert "Fence breach cleared" in d.texts()
    assert d.vehicle.landed and not d.vehicle.armed
    assert math.hypot(*d.vehicle.state.pos_ned_m[:2]) < 0.3
    assert d.last("SYS_STATUS").onboard_control_sensors_health & geofence


def test_px4_max_altitude_breach_holds_then_lands() -> None:
    d = _timed("px4", firmware_params={"GF_ACTION": 5, "GF_MAX_VER_DIST": 4.0})
    _takeoff(d, 3.0)
    d.command(M.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, math.nan, math.nan, 6.0)  # AMSL = relative here
    d.run_for(30.0)
    assert any(t.startswith("Geofence exceeded max vertical distance by 0.") for t in d.texts())
    t_hold = d.first("STATUSTEXT", cond=lambda m: m.text == "Failsafe activated, entering Hold for 5 seconds\t")[0]
    t_land, _ = d.first("HEARTBEAT", after_s=t_hold, cond=lambda m: m.custom_mode == PX4_LAND)
    assert 5.0 <= t_land - t_hold <= 6.2
    assert d.vehicle.landed and not d.vehicle.armed


def test_arducopter_asking_again_for_the_same_rate_keeps_the_schedule() -> None:
    d = _timed("arducopter", streams=False)
    d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1_000_000)
    d.run_for(1.7)
    d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1_000_000)
    d.run_for(3.0)
    stamps = [t for t, m in d.stamped if m.get_type() == "EXTENDED_SYS_STATE"]
    assert [round(b - a, 3) for a, b in pairwise(stamps)] == [1.0] * (len(stamps) - 1) and len(stamps) >= 4


@pytest.mark.parametrize(("personality", "name", "value", "mav_type"), [
    ("arducopter", "FS_GCS_ENABLE", 0.0, M.MAV_PARAM_TYPE_INT8), ("arducopter", "FS_GCS_TIMEOUT", 5.0, M.MAV_PARAM_TYPE_REAL32),
    ("arducopter", "FENCE_TYPE", 7.0, M.MAV_PARAM_TYPE_INT8), ("arducopter", "FENCE_ALT_MAX", 100.0, M.MAV_PARAM_TYPE_REAL32),
    ("arducopter", "FS_OPTIONS", 16.0, M.MAV_PARAM_TYPE_INT32), ("arducopter", "BATT_CRT_VOLT", 0.0, M.MAV_PARAM_TYPE_REAL32),
    ("px4", "NAV_DLL_ACT", 0.0, M.MAV_PARAM_TYPE_INT32), ("px4", "COM_DL_LOSS_T", 10.0, M.MAV_PARAM_TYPE_INT32),
    ("px4", "GF_ACTION", 2.0, M.MAV_PARAM_TYPE_INT32), ("px4", "COM_FAIL_ACT_T", 5.0, M.MAV_PARAM_TYPE_REAL32),
])
def test_failsafe_parameters_read_back_with_the_firmware_defaults_and_types(personality: str, name: str, value: float,
                                                                            mav_type: int) -> None:
    d = _timed(personality, streams=False)
    d.send(d.enc.param_request_read_encode(1, 1, name.encode(), -1))
    d.run_for(0.1)
    pv = d.last("PARAM_VALUE")
    raw = struct.unpack("<i", struct.pack("<f", pv.param_value))[0] if (
        personality == "px4" and mav_type == M.MAV_PARAM_TYPE_INT32) else pv.param_value
    assert (pv.param_id, raw, pv.param_type) == (name, value, mav_type)
