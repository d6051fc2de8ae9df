"""MAVLink tables of the simulated autopilot: what it streams, the REQUEST_DATA_STREAM groups,
SYS_STATUS sensor bits, capabilities, SET_POSITION_TARGET bits, and a raw-frame addressing check."""

from __future__ import annotations

from mavwire import HEADER_LEN_V2, IFLAG_SIGNED, MIN_FRAME_LEN_V2, SIGNATURE_LEN, STX_V2, TARGET_SYSTEM_OFFSET
from vehicle_sim.mavframe import mavlink

M = mavlink
UINT16_MAX = 65535
UNUSED_CELLS = (UINT16_MAX,) * 10
NO_EXT_CELLS = (0, 0, 0, 0)

# Message ids the vehicle can stream (SET_MESSAGE_INTERVAL / REQUEST_DATA_STREAM / REQUEST_MESSAGE).
STREAMABLE_MESSAGES: tuple[int, ...] = (
    M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_GPS_RAW_INT,
    M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_VFR_HUD,
    M.MAVLINK_MSG_ID_BATTERY_STATUS, M.MAVLINK_MSG_ID_HOME_POSITION,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_MISSION_CURRENT, M.MAVLINK_MSG_ID_RC_CHANNELS,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, M.MAVLINK_MSG_ID_EKF_STATUS_REPORT, M.MAVLINK_MSG_ID_ESTIMATOR_STATUS,
    M.MAVLINK_MSG_ID_RAW_IMU, M.MAVLINK_MSG_ID_SCALED_PRESSURE,
)
ON_REQUEST_ONLY = (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,)

# REQUEST_DATA_STREAM groups (ArduPilot's assignment in GCS_MAVLink_Parameters.cpp, reduced to what
# is simulated; EXTENDED_SYS_STATE is sent with EXTENDED_STATUS by ArduCopter).
DATA_STREAMS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_RAW_SENSORS: (M.MAVLINK_MSG_ID_RAW_IMU, M.MAVLINK_MSG_ID_SCALED_PRESSURE),
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_GPS_RAW_INT,
                                        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, M.MAVLINK_MSG_ID_MISSION_CURRENT),
    M.MAV_DATA_STREAM_RC_CHANNELS: (M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, M.MAVLINK_MSG_ID_RC_CHANNELS),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                 M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_BATTERY_STATUS, M.MAVLINK_MSG_ID_HOME_POSITION,
                               M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_EKF_STATUS_REPORT),
}
DATA_STREAMS[M.MAV_DATA_STREAM_ALL] = tuple(
    sorted({m for group in DATA_STREAMS.values() for m in group}))

SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_AHRS
            | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_PREARM_CHECK)

PX4_SENSORS_PRESENT = 0x0220002D
"""PX4 v1.14.3's SYS_STATUS present bits on SIH (measured; SYS_STATUS.hpp takes them from commander's
health report): gyro, magnetometer, barometer, GPS, AHRS (its local position estimate), battery."""
PX4_SENSORS_ENABLED = 0x0221002D
"""Present, or required and missing: the RC receiver (none on SIH)."""
PX4_SENSORS_HEALTHY = 0x2220803F
"""Healthy unless failing a check, present or not: gyro, accelerometer, magnetometer, barometer,
differential pressure, GPS, motor outputs, AHRS, battery, obstacle avoidance; PREARM_CHECK is added
while the vehicle could arm in its mode."""

CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                 | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                 | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                 | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                 | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
"""What both personalities implement: MAVLink 2; PARAM_SET/PARAM_VALUE; COMMAND_INT; velocity and
position setpoints in SET_POSITION_TARGET_LOCAL_NED (not GLOBAL_INT, not attitude); the mission,
fence and rally plans over MISSION_ITEM_INT. Not: MAVFTP (answered with a NAK only), MISSION_FLOAT
(answered, deprecated), flight termination, compass calibration, terrain."""


def capabilities(bytewise_int_params: bool) -> int:
    """AUTOPILOT_VERSION.capabilities: `CAPABILITIES` plus the integer parameter encoding the
    personality uses (PX4: bytewise; ArduCopter: C cast)."""
    return int(CAPABILITIES) | int(M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE if bytewise_int_params
                                   else M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)

# SET_POSITION_TARGET_LOCAL_NED type_mask bits.
IGNORE_POS = 0x007
IGNORE_VEL = 0x038
IGNORE_YAW = 0x400
IGNORE_YAW_RATE = 0x800
SETPOINT_FRAMES = (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED,
           M.MAV_FRAME_BODY_OFFSET_NED)


SEVERITY = {"swap": M.MAV_SEVERITY_INFO, "depleted": M.MAV_SEVERITY_EMERGENCY,
             "crash": M.MAV_SEVERITY_EMERGENCY, "low_battery": M.MAV_SEVERITY_WARNING,
             "critical_battery": M.MAV_SEVERITY_CRITICAL, "failsafe": M.MAV_SEVERITY_WARNING,
             "rejected": M.MAV_SEVERITY_CRITICAL, "landed": M.MAV_SEVERITY_INFO,
             "disarmed": M.MAV_SEVERITY_INFO, "reboot": M.MAV_SEVERITY_INFO,
             "fence": M.MAV_SEVERITY_NOTICE, "fence_px4": M.MAV_SEVERITY_CRITICAL,
             "failsafe_px4": M.MAV_SEVERITY_CRITICAL, "link": M.MAV_SEVERITY_INFO,
             "mission": M.MAV_SEVERITY_WARNING, "mission_timeout": M.MAV_SEVERITY_CRITICAL,
             "mission_error": M.MAV_SEVERITY_CRITICAL, "critical": M.MAV_SEVERITY_CRITICAL}



EVENT_LOG_ERROR = 0x33
"""EVENT log_levels of an error (external 3, internal 3), as PX4 sends an arming refusal."""


def event_id_of(name: str) -> int:
    """PX4's event id of an event name (platforms/common/include/px4_platform_common/events.h
    `events::ID`): component 1 (autopilot) in the top byte, the name's 24-bit FNV-1a hash below."""
    h = 0x811C9DC5
    for b in name.encode("utf-8"):
        h = ((h ^ b) * 0x01000193) & 0xFFFFFFFF
    return (1 << 24) | (h & 0xFFFFFF)


def addressed_elsewhere(data: bytes, system_id: int) -> bool:
    """True if data is exactly one MAVLink 2 frame whose target_system is neither 0 nor system_id
    (read from the raw payload, without a full parse; the CRC is not checked)."""
    n = len(data)
    if n < MIN_FRAME_LEN_V2 or data[0] != STX_V2:
        return False
    plen = data[1]
    if n != MIN_FRAME_LEN_V2 + plen + (SIGNATURE_LEN if data[2] & IFLAG_SIGNED else 0):
        return False
    offset = TARGET_SYSTEM_OFFSET.get(data[7] | (data[8] << 8) | (data[9] << 16))
    if offset is None or offset >= plen:
        return False  # no target field, or truncated to 0 (broadcast)
    target = data[HEADER_LEN_V2 + offset]
    return target != 0 and target != system_id
