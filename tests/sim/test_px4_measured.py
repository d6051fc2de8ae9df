"""The PX4 v1.14 personality against what real PX4 v1.14.3 SIH did under the station (3-vehicle
runs, README "Real SITL"), each checked here with MAVLink bytes on the vehicle's own clock: the
boot mode, OFFBOARD's HEARTBEAT flags, the takeoff's time on the ground, the offboard-loss
fallback that is not latched, BATTERY_STATUS as a power module reports it (a filtered pack voltage
that stalls short of a step up), SYSTEM_TIME only on request, commander's texts, and the home that
moves where it arms (and to where it landed, once disarmed) unless a DO_SET_HOME pinned it."""

from __future__ import annotations

import math
import struct

import pytest

from vehicle_sim.autopilot.personality import PX4
from vehicle_sim.autopilot.px4_commander import PX4_TAKEOFF_DETECTED_S
from vehicle_sim.driver import VehicleDriver
from vehicle_sim.geo import latlon_to_ned
from vehicle_sim.mavframe import mavlink as M
from vehicle_sim.params import VehicleParams
from vehicle_sim.vehicle import SimVehicle

OFFBOARD, LOITER, POSCTL, RTL = 6 << 16, (4 << 16) | (3 << 24), 3 << 16, (4 << 16) | (5 << 24)
ARM = M.MAV_CMD_COMPONENT_ARM_DISARM
F_CUSTOM, F_STAB, F_GUIDED, F_AUTO, F_ARMED = 1, 16, 8, 4, 128


def _px4(**kwargs: float) -> VehicleDriver:
    d = VehicleDriver(SimVehicle(VehicleParams(personality="px4", **kwargs), seed=4))
    for msg_id in (M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, M.MAVLINK_MSG_ID_BATTERY_STATUS,
                   M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT):
        d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 100_000)
    d.run_for(0.5)
    return d


def _stream(d: VehicleDriver) -> None:
    d.velocity(0.0, 0.0, 0.0)


def _takeoff(d: VehicleDriver) -> float:
    d.command(ARM, 1)
    d.run_for(0.1)
    d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    t = d.now_s
    d.run_for(0.05)
    return t


def _offboard(d: VehicleDriver) -> None:
    d.run_for(8.0)
    d.run_for(1.0, _stream)
    d.command(M.MAV_CMD_DO_SET_MODE, F_CUSTOM, 6, 0)
    d.run_for(1.1, _stream)
    assert d.vehicle.autopilot.custom_mode() == OFFBOARD


def test_boots_in_hold_and_offboard_reports_only_the_stabilize_flag() -> None:
    d = _px4()
    hb = d.last("HEARTBEAT")
    assert hb.custom_mode == LOITER  # UserModeIntention's initial mode, not POSCTL
    assert hb.base_mode == F_CUSTOM | F_AUTO | F_STAB | F_GUIDED and hb.system_status == M.MAV_STATE_STANDBY
    _takeoff(d)
    _offboard(d)
    hb = d.last("HEARTBEAT")  # measured: 145 armed (17 after the disarm); no auto control in OFFBOARD
    assert (hb.custom_mode, hb.base_mode) == (OFFBOARD, F_CUSTOM | F_STAB | F_ARMED)


def test_takeoff_spools_up_on_the_ground_then_climbs_at_mis_tko_speed() -> None:
    d = _px4()
    t0 = _takeoff(d)
    states: list[tuple[float, int, float]] = []  # (t, landed_state, altitude)

    def record(drv: VehicleDriver) -> None:
        states.append((drv.now_s - t0, drv.vehicle.autopilot.landed_state(drv.vehicle.state),
                       -drv.vehicle.state.pos_ned_m[2]))

    d.run_for(9.0, record)
    detected = next(t for t, ls, _ in states if ls == M.MAV_LANDED_STATE_TAKEOFF)
    lifted = next(t for t, _, alt in states if alt > 0.05)
    at_1_2 = next(t for t, _, alt in states if alt >= 1.2)
    # measured on SIH: "Takeoff detected" 1.42-1.69 s after the ack, at 1.2 m 5.4-6.1 s after it
    assert detected == pytest.approx(PX4_TAKEOFF_DETECTED_S, abs=0.1) and 1.4 <= detected <= 1.75
    assert all(ls == M.MAV_LANDED_STATE_ON_GROUND for t, ls, _ in states if t < detected - 0.06)
    assert PX4.takeoff_spool_s <= lifted <= PX4.takeoff_spool_s + 0.3
    assert 5.4 <= at_1_2 <= 6.1
    at_0_3 = next(t for t, _, alt in states if alt >= 0.3)
    assert 0.9 / (at_1_2 - at_0_3) <= 1.5 + 0.05  # MPC_TKO_SPEED, not MPC_Z_VEL_MAX_UP (3 m/s)
    assert [t for t in d.texts() if "akeoff" in t] == ["Using minimum takeoff altitude: 2.50 m\t", "Takeoff detected\t"]
    ranked = {m.text: m.severity for m in d.by_type["STATUSTEXT"]}
    assert ranked["Using minimum takeoff altitude: 2.50 m\t"] == M.MAV_SEVERITY_INFO  # no target: information
    assert d.vehicle.autopilot.custom_mode() == LOITER  # then its takeoff ended, as before


def test_offboard_loss_falls_back_to_posctl_and_comes_back_with_the_setpoints() -> None:
    d = _px4()
    _takeoff(d)
    _offboard(d)
    d.run_for(1.05)  # COM_OF_LOSS_T 1 s without a setpoint
    assert d.vehicle.autopilot.custom_mode() == POSCTL and d.vehicle.armed
    assert d.texts()[-1] == "Failsafe activated\t"
    fallback = [m for m in d.by_type["STATUSTEXT"] if m.text == "Failsafe activated\t"]
    assert [m.severity for m in fallback] == [M.MAV_SEVERITY_CRITICAL]
    d.run_for(3.0)
    assert d.vehicle.autopilot.custom_mode() == POSCTL  # holds while they stay away
    d.run_for(0.2, _stream)
    assert d.vehicle.autopilot.custom_mode() == OFFBOARD  # no command: the user's mode is OFFBOARD
    assert len(d.acks(M.MAV_CMD_DO_SET_MODE)) == 1
    # an operator's POSCTL is the user's mode: setpoints do not bring OFFBOARD back
    d.command(M.MAV_CMD_DO_SET_MODE, F_CUSTOM, 3, 0)
    d.run_for(1.0, _stream)
    assert d.vehicle.autopilot.custom_mode() == POSCTL


def _pack_mv(d: VehicleDriver) -> tuple[int, ...]:
    return tuple(d.last("BATTERY_STATUS").voltages)


def test_battery_status_is_a_filtered_pack_voltage_that_stalls_short_of_a_step_up() -> None:
    d = _px4()
    d.run_for(1.0)  # SYS_STATUS at its default 1 Hz
    batt = d.last("BATTERY_STATUS")
    # streams/BATTERY_STATUS.hpp without cell voltages: the pack in the first field
    assert batt.voltages[1:] == [65535] * 9 and batt.temperature == 32767
    assert d.last("SYS_STATUS").voltage_battery == batt.voltages[0]
    assert abs(batt.voltages[0] - d.vehicle.battery.voltage_v * 1000) < 5  # the 1 s low-pass, mV
    telemetry = d.vehicle.telemetry
    step_v = 12.0
    samples = []
    telemetry._pack_filtered_v = 11.0  # a pack just swapped for one at step_v: the filter starts low
    for k in range(6000):  # 60 s of 10 ms samples, PX4's battery rate
        telemetry.filter_pack(type(d.vehicle.battery)(used_as=0.0, voltage_v=step_v, current_a=0.0), 0.01)
        if k % 100 == 99:
            samples.append(telemetry._pack_mv_px4(d.vehicle))
    assert samples[0] == pytest.approx(11_000 + 1000 * (1 - math.exp(-1.0)), abs=8)  # tau = 1 s
    assert samples[-1] == 11_999 and samples[-30:] == [11_999] * 30  # float32: never 12.000 V


def test_commander_texts_on_arm_landing_and_disarm() -> None:
    d = _px4()
    _takeoff(d)
    _offboard(d)
    d.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, 0)
    d.run_for(12.0)
    assert not d.vehicle.armed
    texts = [t for t in d.texts() if t.endswith("\t")]
    assert texts == ["Armed by external command\t", "Using minimum takeoff altitude: 2.50 m\t",
                     "Takeoff detected\t", "Landing at current position\t", "Landing detected\t",
                     "Disarmed by landing\t"]
    severity = {m.text: m.severity for m in d.by_type["STATUSTEXT"]}
    assert severity["Takeoff detected\t"] == severity["Landing detected\t"] == M.MAV_SEVERITY_INFO
    # a target below MIS_TAKEOFF_ALT is raised with a complaint (the station's 2 m, measured)
    again = _px4()
    again.command(ARM, 1)
    again.run_for(0.1)
    again.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 2.0)  # AMSL, home at 0 m
    again.run_for(0.1)
    raised = [m for m in again.by_type["STATUSTEXT"] if m.text.startswith("Using minimum")]
    assert [(m.text, m.severity) for m in raised] == [("Using minimum takeoff altitude: 2.50 m\t",
                                                        M.MAV_SEVERITY_CRITICAL)]
    assert again.vehicle.autopilot.custom_mode() == (4 << 16) | (2 << 24)


def test_system_time_only_when_asked() -> None:
    d = _px4()
    d.run_for(5.0)
    assert "SYSTEM_TIME" not in d.by_type
    d.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_SYSTEM_TIME)
    d.run_for(0.1)
    assert d.last("SYSTEM_TIME").time_boot_ms > 5000


def _home_ned(d: VehicleDriver) -> tuple[float, float]:
    """Where the last HOME_POSITION puts home, north/east of the boot origin (m)."""
    h, p = d.last("HOME_POSITION"), d.vehicle.params
    return latlon_to_ned(p.home_lat_deg, p.home_lon_deg, h.latitude / 1e7, h.longitude / 1e7)


def _fly_to_and_land(d: VehicleDriver, north_m: float, east_m: float) -> None:
    def there(drv: VehicleDriver) -> None:
        drv.position(north_m, east_m, -2.5)

    d.run_for(8.0, there)
    d.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, 0)
    d.run_for(12.0)
    assert not d.vehicle.armed


def test_home_moves_where_it_arms_and_where_it_landed_unless_set_by_hand() -> None:
    """v1.14.3 SIH measured (3 vehicles, 9 sorties): HOME_POSITION changes at each arm and, disarmed
    on the ground, whenever EKF2's position wanders more than 2 eph from it: after a landing ~1 m
    off the base, at the landing point (HomePosition.cpp; commander sets it on arming)."""
    d = _px4()
    d.run_for(2.0)
    assert _home_ned(d) == pytest.approx((0.0, 0.0), abs=0.01)
    _takeoff(d)
    _offboard(d)
    _fly_to_and_land(d, 4.0, 0.0)
    d.run_for(2.5)  # HOME_POSITION at its 0.5 Hz
    down = d.vehicle.state.pos_ned_m
    assert math.hypot(down[0] - 4.0, down[1]) < 1.5  # landed there (with SIH's drift)
    assert _home_ned(d) == pytest.approx((down[0], down[1]), abs=0.02)  # re-homed once disarmed
    assert d.vehicle.autopilot.home_ned_m == pytest.approx((down[0], down[1]), abs=0.02)  # RTL comes here
    # a home given by hand (HomePosition::setManually) stays through the next arm
    p = d.vehicle.params
    lat, lon = (struct.unpack("<f", struct.pack("<f", x))[0] for x in (p.home_lat_deg, p.home_lon_deg))
    pinned = latlon_to_ned(p.home_lat_deg, p.home_lon_deg, lat, lon)  # COMMAND_LONG's float32 degrees
    d.command(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, lat, lon, 0.0)
    d.command(M.MAV_CMD_DO_SET_MODE, F_CUSTOM, 4, 3)  # back in OFFBOARD since the disarm: Hold to arm
    d.run_for(0.1)
    d.command(ARM, 1)
    d.run_for(2.5)
    assert d.vehicle.armed and _home_ned(d) == pytest.approx(pinned, abs=0.02)
    # "use current position" makes it automatic again: the next arm re-homes
    d.command(ARM, 0)
    d.command(M.MAV_CMD_DO_SET_HOME, 1, 0, 0, 0, 0, 0, 0)
    d.run_for(0.1)
    d.command(ARM, 1)
    d.run_for(2.5)
    assert _home_ned(d) == pytest.approx((down[0], down[1]), abs=0.02)


def test_sys_status_never_reports_a_geofence() -> None:
    """v1.14's SYS_STATUS.hpp takes its sensor bits from commander's health report, which has no
    geofence component: measured on SIH over 3 vehicles x 3 cycles, GEOFENCE (bit 20) was never
    present, enabled nor healthy, whatever the fence; the fence still acts (a breach: Hold, Land)."""
    d = _px4(firmware_params={"GF_ACTION": 5, "GF_MAX_VER_DIST": 3.0})
    _takeoff(d)
    _offboard(d)

    def climb(drv: VehicleDriver) -> None:
        drv.velocity(0.0, 0.0, -1.0)

    d.run_for(4.0, climb)  # through GF_MAX_VER_DIST
    assert any(t.startswith("Geofence exceeded max vertical distance") for t in d.texts())
    statuses = d.by_type["SYS_STATUS"]
    assert len(statuses) >= 10
    fence = M.MAV_SYS_STATUS_GEOFENCE
    assert not any((m.onboard_control_sensors_present | m.onboard_control_sensors_enabled
                    | m.onboard_control_sensors_health) & fence for m in statuses)


def test_sys_status_sensor_bits_and_the_prearm_bit_of_the_mode() -> None:
    """Measured on v1.14.3 SIH (3 vehicles, a 1x run): present 0x0220002d (gyro, magnetometer,
    barometer, GPS, AHRS, battery: no accelerometer), enabled 0x0221002d (plus the missing RC
    receiver), health 0x2220803f, with PREARM_CHECK while it could arm in its mode: not while EKF2
    fails its pre-flight checks after boot, not in OFFBOARD without an offboard signal."""
    d = _px4(prearm_wait_s=3.0)
    d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_SYS_STATUS, 100_000)
    d.run_for(0.3)

    def bits() -> tuple[int, int, int]:
        m = d.last("SYS_STATUS")
        return m.onboard_control_sensors_present, m.onboard_control_sensors_enabled, m.onboard_control_sensors_health

    prearm = M.MAV_SYS_STATUS_PREARM_CHECK
    assert bits() == (0x0220002D, 0x0221002D, 0x2220803F)  # booting: EKF2 not ready
    d.run_for(3.0)
    assert bits() == (0x0220002D, 0x0221002D, 0x2220803F | prearm)  # AUTO.LOITER, checks passed
    d.command(ARM, 1)
    d.run_for(0.5)
    assert d.acks(ARM)[-1] == (ARM, M.MAV_RESULT_ACCEPTED)
    d.command(ARM, 0)
    d.run_for(1.0, _stream)
    d.command(M.MAV_CMD_DO_SET_MODE, F_CUSTOM, 6, 0)  # OFFBOARD while the setpoints come
    d.run_for(0.5, _stream)
    assert d.vehicle.autopilot.custom_mode() == OFFBOARD and bits()[2] & prearm
    d.run_for(1.5)  # then none: no offboard signal (disarmed, it stays in OFFBOARD)
    assert d.vehicle.autopilot.custom_mode() == OFFBOARD
    assert bits()[2] & prearm == 0
    d.command(ARM, 1)
    d.run_for(0.2)
    assert d.acks(ARM)[-1] == (ARM, M.MAV_RESULT_TEMPORARILY_REJECTED)  # as the bit said
    d.run_for(1.5, _stream)  # an offboard signal: it could arm now
    assert bits()[2] & prearm


def test_heartbeat_says_critical_while_its_failsafe_is_in_effect() -> None:
    """streams/HEARTBEAT.hpp: armed, system_status is CRITICAL while vehicle_status.failsafe is set,
    else ACTIVE; measured on SIH at a geofence breach: ACTIVE while it covered, CRITICAL from its
    Hold through its Return, STANDBY once disarmed. A mode the user asks for ends it."""
    d = _px4(firmware_params={"GF_ACTION": 3, "GF_MAX_VER_DIST": 3.0})  # 3: Return
    _takeoff(d)
    _offboard(d)
    assert d.last("HEARTBEAT").system_status == M.MAV_STATE_ACTIVE

    def climb(drv: VehicleDriver) -> None:
        drv.velocity(0.0, 0.0, -1.0)

    d.run_for(4.0, climb)  # through GF_MAX_VER_DIST: Hold
    assert any(t.startswith("Failsafe activated, entering Hold") for t in d.texts())
    assert d.last("HEARTBEAT").system_status == M.MAV_STATE_CRITICAL
    d.run_for(6.0)  # its Return
    hb = d.last("HEARTBEAT")
    assert hb.custom_mode == RTL and hb.system_status == M.MAV_STATE_CRITICAL
    d.command(M.MAV_CMD_DO_SET_MODE, F_CUSTOM, 4, 3)  # the user takes it: AUTO.LOITER
    d.run_for(1.5)
    hb = d.last("HEARTBEAT")
    assert hb.custom_mode == LOITER and hb.system_status == M.MAV_STATE_ACTIVE
