"""Status messages a full ground station expects beside the flight telemetry (`telemetry.Telemetry`
streams them): SYSTEM_TIME, MISSION_CURRENT, RC_CHANNELS, SERVO_OUTPUT_RAW and the estimator's
health, EKF_STATUS_REPORT (ArduPilot) / ESTIMATOR_STATUS (PX4).

Values are what a healthy simulated quadrotor with GPS and no RC receiver would report:
- SYSTEM_TIME: Unix time is `UNIX_EPOCH_AT_BOOT_S` plus vehicle time (a fixed date, so
  that the same seed gives the same bytes), time_boot_ms as every stream.
- RC_CHANNELS: 8 channels at their SITL defaults (sticks centred, throttle low, 1000/1500 us),
  RSSI 255 (unknown).
- SERVO_OUTPUT_RAW: 4 motors, 1000 us disarmed, 1100 us armed on the ground, 1500 us in flight
  (hover throttle).
- EKF_STATUS_REPORT / ESTIMATOR_STATUS: attitude, velocity and absolute position solutions good,
  variances / test ratios 0.1 (healthy); nothing good after a crash or with the motors failed.
- MISSION_CURRENT: the mission's current item (`mission_flight.MissionFlight.current_fields`:
  ArduCopter's total leaves out home; PX4 sends the seq only).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from vehicle_sim.autopilot.machine import Autopilot
from vehicle_sim.autopilot.personality import FlightMode
from vehicle_sim.mavframe import FrameEncoder, mavlink
from vehicle_sim.physics.dynamics import DynState
from vehicle_sim.protocol import UINT16_MAX

__all__ = ["BUILDERS", "StatusSource", "UNIX_EPOCH_AT_BOOT_S"]

M = mavlink
UNIX_EPOCH_AT_BOOT_S = 1_700_000_000  # 2023-11-14T22:13:20Z
_RC_DEFAULT_US = (1500, 1500, 1000, 1500, 1500, 1500, 1500, 1500)
_RC_UNUSED = (UINT16_MAX,) * 10
_NAV_GOOD = (M.EKF_ATTITUDE | M.EKF_VELOCITY_HORIZ | M.EKF_VELOCITY_VERT | M.EKF_POS_HORIZ_REL
             | M.EKF_POS_HORIZ_ABS | M.EKF_POS_VERT_ABS | M.EKF_PRED_POS_HORIZ_REL | M.EKF_PRED_POS_HORIZ_ABS)
# ESTIMATOR_STATUS_FLAGS share the EKF_STATUS_FLAGS bit values for these solutions.
_HEALTHY_RATIO = 0.1
_AUTO = FlightMode.AUTO


class StatusSource(Protocol):
    """What these builders see of a vehicle (`SimVehicle`)."""

    @property
    def state(self) -> DynState: ...

    @property
    def crashed(self) -> bool: ...

    @property
    def autopilot(self) -> Autopilot: ...

    @property
    def encoder(self) -> FrameEncoder: ...

    @property
    def missions(self) -> Any: ...


def _boot_us(tel: Any, t_us: int) -> int:
    return int(t_us - tel.boot_us)


def _system_time(tel: Any, v: StatusSource, t_us: int) -> bytes:
    since_boot_us = _boot_us(tel, t_us)
    return v.encoder.encode(M.MAVLink_system_time_message, UNIX_EPOCH_AT_BOOT_S * 1_000_000 + t_us,
                            (since_boot_us // 1000) & 0xFFFFFFFF)


def _mission_current(tel: Any, v: StatusSource, t_us: int) -> bytes:
    ap = v.autopilot
    return v.encoder.encode(M.MAVLink_mission_current_message, *ap.mission.current_fields(ap.mode == _AUTO))


def _rc_channels(tel: Any, v: StatusSource, t_us: int) -> bytes:
    return v.encoder.encode(M.MAVLink_rc_channels_message, (_boot_us(tel, t_us) // 1000) & 0xFFFFFFFF,
                            len(_RC_DEFAULT_US), *_RC_DEFAULT_US, *_RC_UNUSED, 255)


def _motor_us(v: StatusSource) -> int:
    ap = v.autopilot
    if not ap.armed or ap.motors_failed:
        return 1000
    return 1100 if v.state.on_ground else 1500


def _servo_output_raw(tel: Any, v: StatusSource, t_us: int) -> bytes:
    us = _motor_us(v)
    return v.encoder.encode(M.MAVLink_servo_output_raw_message, _boot_us(tel, t_us) & 0xFFFFFFFF, 0,
                            us, us, us, us, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)


def _nav_flags(v: StatusSource) -> int:
    return 0 if v.crashed or v.autopilot.motors_failed else int(_NAV_GOOD)


def _ekf_status_report(tel: Any, v: StatusSource, t_us: int) -> bytes:
    r = _HEALTHY_RATIO
    return v.encoder.encode(M.MAVLink_ekf_status_report_message, _nav_flags(v), r, r, r, r, 0.0, 0.0)


def _estimator_status(tel: Any, v: StatusSource, t_us: int) -> bytes:
    r = _HEALTHY_RATIO
    return v.encoder.encode(M.MAVLink_estimator_status_message, _boot_us(tel, t_us), _nav_flags(v),
                            r, r, r, r, 0.0, 0.0, 0.8, 1.2)


BUILDERS: dict[int, Callable[[Any, Any, int], bytes]] = {
    M.MAVLINK_MSG_ID_SYSTEM_TIME: _system_time,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: _mission_current,
    M.MAVLINK_MSG_ID_RC_CHANNELS: _rc_channels,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: _servo_output_raw,
    M.MAVLINK_MSG_ID_EKF_STATUS_REPORT: _ekf_status_report,
    M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: _estimator_status,
}
"""Message id -> builder(telemetry, vehicle, t_us) -> one frame."""
