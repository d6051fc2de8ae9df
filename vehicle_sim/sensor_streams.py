"""Raw sensor messages (`telemetry.Telemetry` streams them): RAW_IMU and SCALED_PRESSURE, as
ArduPilot's RAW_SENSORS group and PX4's streams send them (PX4: SCALED_PRESSURE unasked at 1 Hz,
`personality.PX4.default_streams_hz`; RAW_IMU on request), consistent with the simulated flight.

- Attitude: roll and pitch of a multirotor holding its acceleration against gravity (`tilt_rad`,
  what ATTITUDE reports), yaw the vehicle's.
- RAW_IMU (ArduPilot GCS_MAVLINK::send_raw_imu): the accelerometer's specific force (acceleration
  minus gravity) and the magnetometer's field, both in the body frame of that attitude, in mG and
  mGauss; the gyro's body rates in mrad/s (roll and pitch rates 0: the simulator has no tilt
  dynamics); time_usec since boot; temperature cdegC. At rest: z -1000 mG; in free fall ~0.
- The Earth's field: a centred dipole of 305 mGauss at the equator, geomagnetic = geographic
  latitude, no declination (at 47.4 N: 206 mGauss north, 449 down; the WMM gives ~215 / ~430).
- SCALED_PRESSURE: the ISA pressure at the vehicle's altitude above mean sea level (hPa),
  press_diff 0 (no airspeed sensor), the ISA temperature there (cdegC).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from vehicle_sim.mavframe import mavlink
from vehicle_sim.physics.dynamics import GRAVITY_M_S2

__all__ = ["BUILDERS", "earth_field_ned_mgauss", "isa_pressure_pa", "isa_temperature_c", "tilt_rad"]

M = mavlink
_DIPOLE_MGAUSS = 305.0
_MG_PER_M_S2 = 1000.0 / GRAVITY_M_S2


def tilt_rad(accel_ned_m_s2: tuple[float, float, float], yaw_rad: float) -> tuple[float, float]:
    """(roll, pitch) of a multirotor whose thrust holds its horizontal acceleration against gravity."""
    an, ae, _ = accel_ned_m_s2
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    fwd = an * c + ae * s
    right = -an * s + ae * c
    return math.atan2(right, GRAVITY_M_S2), -math.atan2(fwd, GRAVITY_M_S2)


def isa_pressure_pa(alt_amsl_m: float) -> float:
    """International Standard Atmosphere pressure (troposphere) at alt_amsl_m."""
    return float(101325.0 * (1.0 - 2.25577e-5 * alt_amsl_m) ** 5.25588)


def isa_temperature_c(alt_amsl_m: float) -> float:
    return 15.0 - 0.0065 * alt_amsl_m


def earth_field_ned_mgauss(lat_deg: float) -> tuple[float, float, float]:
    """The dipole field at lat_deg: (north, east, down) mGauss."""
    lat = math.radians(lat_deg)
    return _DIPOLE_MGAUSS * math.cos(lat), 0.0, 2.0 * _DIPOLE_MGAUSS * math.sin(lat)


def _to_body(v_ned: tuple[float, float, float], roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """R^T v for the ZYX (yaw, pitch, roll) rotation of body to NED."""
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    n, e, d = v_ned
    x = cp * cy * n + cp * sy * e - sp * d
    y = (sr * sp * cy - cr * sy) * n + (sr * sp * sy + cr * cy) * e + sr * cp * d
    z = (cr * sp * cy + sr * sy) * n + (cr * sp * sy - sr * cy) * e + cr * cp * d
    return x, y, z


def _raw_imu(tel: Any, v: Any, t_us: int) -> bytes:
    st = v.state
    roll, pitch = tilt_rad(st.accel_ned_m_s2, st.yaw_rad)
    an, ae, ad = st.accel_ned_m_s2
    ax, ay, az = _to_body((an, ae, ad - GRAVITY_M_S2), roll, pitch, st.yaw_rad)
    mx, my, mz = _to_body(tel.earth_field_ned_mgauss, roll, pitch, st.yaw_rad)
    temp_cdeg = round(100.0 * isa_temperature_c(tel.home_alt_m - st.pos_ned_m[2]))
    frame: bytes = v.encoder.encode(M.MAVLink_raw_imu_message, t_us - tel.boot_us,
                                    round(ax * _MG_PER_M_S2), round(ay * _MG_PER_M_S2), round(az * _MG_PER_M_S2),
                                    0, 0, round(st.yaw_rate_rad_s * 1000.0), round(mx), round(my), round(mz), 0,
                                    temp_cdeg)
    return frame


def _scaled_pressure(tel: Any, v: Any, t_us: int) -> bytes:
    alt_m = tel.home_alt_m - v.state.pos_ned_m[2]
    frame: bytes = v.encoder.encode(M.MAVLink_scaled_pressure_message, ((t_us - tel.boot_us) // 1000) & 0xFFFFFFFF,
                                    isa_pressure_pa(alt_m) / 100.0, 0.0, round(100.0 * isa_temperature_c(alt_m)), 0)
    return frame


BUILDERS: dict[int, Callable[[Any, Any, int], bytes]] = {
    M.MAVLINK_MSG_ID_RAW_IMU: _raw_imu,
    M.MAVLINK_MSG_ID_SCALED_PRESSURE: _scaled_pressure,
}
"""Message id -> builder(telemetry, vehicle, t_us) -> one frame; the telemetry gives boot_us,
home_alt_m and earth_field_ned_mgauss."""
