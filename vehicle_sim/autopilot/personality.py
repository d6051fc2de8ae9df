"""Autopilot personalities: what differs between ArduCopter and PX4 on the wire, as data.

A `Personality` holds a firmware's HEARTBEAT autopilot id, its custom-mode encoding (ArduCopter: the
mode number; PX4: main << 16 | sub << 24, px4_custom_mode.h), base_mode flags, parameter names and
scales (`ParamSpec`, with PX4's bytewise integers), the firmware defaults of the failsafe and fence
parameters (`defaults`), the COMMAND_ACK result a refusal gets, default stream rates, whether it
honours REQUEST_DATA_STREAM and whether a newly requested stream can start a fresh schedule one
interval after the request (ArduPilot's deferred-message buckets; on with
`VehicleParams.ardupilot_stream_buckets`). `FlightMode` names the
behaviours the simulator flies; each personality encodes its own subset. The MAV_RESULT codes the
autopilot answers with are module constants here. Pure data and lookups: no state, no clock, no bytes.

ArduCopter's WPNAV_SPEED reads the firmware default (1000 cm/s); what is flown is capped by the
airframe's `DynamicsParams.max_speed_xy_m_s` (5 m/s) as a real frame caps it.

Native failsafe parameter values, as the firmware numbers them (the failsafes map them to the
behaviours the simulator flies, `failsafe.Failsafes`):
- ArduCopter 4.5 FS_GCS_ENABLE: 0 off, 1 RTL, 2 RTL (continue in AUTO), 3 SmartRTL or RTL,
  4 SmartRTL or Land, 5 Land, 6 AUTO DO_LAND_START or RTL, 7 Brake or Land. BATT_FS_LOW_ACT /
  BATT_FS_CRT_ACT: 0 none, 1 Land, 2 RTL, 3 SmartRTL or RTL, 4 SmartRTL or Land, 5 Terminate,
  6 AUTO DO_LAND_START or RTL, 7 Brake or Land. FS_OPTIONS bits: 8 continue landing, 16 (the
  default) continue in a pilot-controlled mode on GCS loss. FENCE_ACTION: 0 report, 1 RTL or Land, 2 Land,
  3 SmartRTL or RTL or Land, 4 Brake or Land, 5 SmartRTL or Land. FENCE_TYPE bits: 1 max
  altitude, 2 circle around home (FENCE_RADIUS), 4 polygons (the fence plan).
- PX4 v1.14 NAV_DLL_ACT: 0 off, 1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Lockdown.
  COM_LOW_BAT_ACT (acts at BAT_CRIT_THR): 0 warning, 2 Land, 3 Return at critical / Land at
  emergency (BAT_EMERGEN_THR); 1 (Return, no longer listed) still returns. BAT1_V_EMPTY /
  BAT1_V_CHARGED / BAT1_V_LOAD_DROP (per cell, REAL32, v1.14 defaults 3.6 / 4.05 / 0.1 V) are held
  and read back; the simulated remaining charge is counted from BAT1_CAPACITY. GF_ACTION: 0 none,
  1 warning, 2 Hold, 3 Return, 4 Terminate, 5 Land. COM_FAIL_ACT_T: Hold this long before a
  failsafe's Return or Land.
- The mission (`mission_flight`): ArduCopter WPNAV_RADIUS (cm, REAL32, 200) and AUTO_OPTIONS
  (bit 0 arming in AUTO, bit 1 takeoff without raising the throttle; 0); PX4 NAV_ACC_RAD (m, 2, the
  multicopter default of rc.mc_defaults) and NAV_MC_ALT_RAD.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum

from pymavlink.dialects.v20 import ardupilotmega as mavlink

__all__ = ["ACCEPTED", "ARDUCOPTER", "DENIED", "FAILED", "PX4", "TEMPORARILY_REJECTED", "UNSUPPORTED",
           "FlightMode", "ParamSpec", "Personality", "personality_for"]

ACCEPTED: int = mavlink.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED: int = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED: int = mavlink.MAV_RESULT_DENIED
UNSUPPORTED: int = mavlink.MAV_RESULT_UNSUPPORTED
FAILED: int = mavlink.MAV_RESULT_FAILED

F_CUSTOM: int = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
F_STAB: int = mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
F_GUIDED: int = mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
F_AUTO: int = mavlink.MAV_MODE_FLAG_AUTO_ENABLED
F_MANUAL: int = mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
F_ARMED: int = mavlink.MAV_MODE_FLAG_SAFETY_ARMED


class FlightMode(IntEnum):
    """Behaviours the simulator flies; each personality names and encodes its own subset."""

    STABILIZE = 0   # ArduCopter STABILIZE (no pilot input: holds)
    GUIDED = 1      # ArduCopter GUIDED
    LOITER = 2      # ArduCopter LOITER / PX4 AUTO.LOITER (hold)
    RTL = 3         # ArduCopter RTL / PX4 AUTO.RTL
    LAND = 4        # ArduCopter LAND / PX4 AUTO.LAND
    BRAKE = 5       # ArduCopter BRAKE
    POSCTL = 6      # PX4 POSCTL (no sticks: holds)
    OFFBOARD = 7    # PX4 OFFBOARD
    TAKEOFF = 8     # PX4 AUTO.TAKEOFF
    AUTO = 9        # ArduCopter AUTO / PX4 AUTO.MISSION: the uploaded mission (`mission_flight`)



@dataclass(frozen=True, slots=True)
class ParamSpec:
    """One exposed parameter: name, the Autopilot setting it maps to, scale (param = setting * scale),
    MAV_PARAM_TYPE and whether the setting is an integer."""

    name: str
    key: str
    scale: float
    mav_type: int
    integer: bool = False


_REAL = mavlink.MAV_PARAM_TYPE_REAL32
_INT8 = mavlink.MAV_PARAM_TYPE_INT8
_INT32 = mavlink.MAV_PARAM_TYPE_INT32

# Low-battery failsafe action (`VehicleParams.low_battery_action`): canonical 0 none, 1 land, 2 rtl.
_AP_FS = {0: 0, 1: 1, 2: 2}          # BATT_FS_LOW_ACT: 0 none, 1 Land, 2 RTL
_PX4_FS = {0: 0, 1: 2, 2: 3}         # COM_LOW_BAT_ACT: 0 warning, 2 Land, 3 Return (Land at emergency)


@dataclass(frozen=True)
class Personality:
    """One firmware's wire behaviour (see the module docstring); ARDUCOPTER and PX4 are the two."""

    name: str
    autopilot_id: int
    modes: dict[FlightMode, int]                # FlightMode -> custom_mode
    mode_names: dict[FlightMode, str]
    base_flags: dict[FlightMode, int]
    default_mode: FlightMode
    hold_mode: FlightMode
    params: tuple[ParamSpec, ...]
    failsafe_map: dict[int, int]                 # canonical action -> native param value
    defaults: dict[str, float]                   # firmware defaults of settings VehicleParams lacks
    refuse_result: int                           # result for a request refused in this state
    flight_sw_version: int
    default_streams_hz: dict[int, float]
    bytewise_int_params: bool
    data_streams: bool                           # honours REQUEST_DATA_STREAM (ArduPilot; PX4 ignores it)
    stream_buckets: bool                         # a new stream rate may start one interval after its request
    land_detect_s: float = 1.0                   # on the ground this long before landed (default of VehicleParams')
    takeoff_spool_s: float = 0.0                 # an accepted takeoff waits this long on the ground first
    unknown_mode_result: int = DENIED            # DO_SET_MODE / SET_MODE of a mode it does not have
    standby_until_airborne: bool = False         # HEARTBEAT system_status STANDBY while landed, armed or not

    def spec(self, name: str) -> ParamSpec | None:
        """The ParamSpec of a parameter name, None if this firmware has no such parameter."""
        for s in self.params:
            if s.name == name:
                return s
        return None

    def custom_mode(self, mode: FlightMode) -> int:
        return self.modes[mode]

    def mode_from_custom(self, custom_mode: int) -> FlightMode | None:
        for m, c in self.modes.items():
            if c == custom_mode:
                return m
        return None

    def mode_from_do_set_mode(self, p1: float, p2: float, p3: float) -> FlightMode | None:
        """Decode MAV_CMD_DO_SET_MODE params (p1 base mode, p2 custom / PX4 main, p3 PX4 sub)."""
        if not int(p1) & F_CUSTOM:
            return None
        if self.autopilot_id == mavlink.MAV_AUTOPILOT_PX4:
            main, sub = int(p2) & 0xFF, int(p3) & 0xFF
            if main != 4:
                sub = 0
            return self.mode_from_custom((main << 16) | (sub << 24))
        return self.mode_from_custom(int(p2))

    def encode_param(self, spec: ParamSpec, value: float) -> float:
        """Setting value -> PARAM_VALUE.param_value (PX4 sends integers bytewise)."""
        v = value * spec.scale
        if spec.integer:
            iv = round(v)
            if self.bytewise_int_params:
                return float(struct.unpack("<f", struct.pack("<i", iv))[0])
            return float(iv)
        return float(v)

    def decode_param(self, spec: ParamSpec, raw: float) -> float:
        """PARAM_SET.param_value -> setting value (NaN or inf as it came: the caller refuses it)."""
        if spec.integer and self.bytewise_int_params:
            v = float(struct.unpack("<i", struct.pack("<f", raw))[0])  # any bit pattern is an int
        else:
            v = float(raw)
        if spec.integer and math.isfinite(v):
            v = float(round(v))
        return v / spec.scale


def _px4(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


_AP_BASE = F_CUSTOM | F_STAB | F_MANUAL
ARDUCOPTER = Personality(
    name="arducopter",
    autopilot_id=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
    modes={FlightMode.STABILIZE: 0, FlightMode.GUIDED: 4, FlightMode.LOITER: 5, FlightMode.RTL: 6,
           FlightMode.LAND: 9, FlightMode.BRAKE: 17, FlightMode.AUTO: 3},
    mode_names={FlightMode.STABILIZE: "STABILIZE", FlightMode.GUIDED: "GUIDED",
                FlightMode.LOITER: "LOITER", FlightMode.RTL: "RTL", FlightMode.LAND: "LAND",
                FlightMode.BRAKE: "BRAKE", FlightMode.AUTO: "AUTO"},
    base_flags={FlightMode.STABILIZE: _AP_BASE, FlightMode.GUIDED: _AP_BASE | F_GUIDED,
                FlightMode.LOITER: _AP_BASE | F_GUIDED, FlightMode.RTL: _AP_BASE | F_GUIDED,
                FlightMode.LAND: _AP_BASE | F_GUIDED, FlightMode.BRAKE: _AP_BASE | F_GUIDED,
                FlightMode.AUTO: _AP_BASE | F_GUIDED},  # GCS_MAVLINK_Copter::base_mode: no AUTO flag
    default_mode=FlightMode.STABILIZE,
    hold_mode=FlightMode.BRAKE,
    params=(
        ParamSpec("SYSID_THISMAV", "system_id", 1.0, mavlink.MAV_PARAM_TYPE_INT16, True),
        ParamSpec("SYSID_MYGCS", "gcs_system_id", 1.0, mavlink.MAV_PARAM_TYPE_INT16, True),
        ParamSpec("WPNAV_SPEED", "speed_xy_m_s", 100.0, _REAL),
        ParamSpec("WPNAV_SPEED_UP", "speed_up_m_s", 100.0, _REAL),
        ParamSpec("WPNAV_SPEED_DN", "speed_down_m_s", 100.0, _REAL),
        ParamSpec("LAND_SPEED", "land_speed_m_s", 100.0, mavlink.MAV_PARAM_TYPE_INT16, True),
        ParamSpec("RTL_ALT", "rtl_alt_m", 100.0, mavlink.MAV_PARAM_TYPE_INT32, True),
        ParamSpec("GUID_TIMEOUT", "guided_timeout_s", 1.0, _REAL),
        ParamSpec("DISARM_DELAY", "disarm_delay_s", 1.0, _INT8, True),
        ParamSpec("BATT_CAPACITY", "capacity_mah", 1.0, _INT32, True),
        ParamSpec("BATT_LOW_VOLT", "low_voltage_v", 1.0, _REAL),
        ParamSpec("BATT_CRT_VOLT", "critical_voltage_v", 1.0, _REAL),
        ParamSpec("BATT_LOW_TIMER", "low_battery_timer_s", 1.0, _INT8, True),
        ParamSpec("BATT_FS_LOW_ACT", "low_battery_action", 1.0, _INT8, True),
        ParamSpec("BATT_FS_CRT_ACT", "critical_battery_action", 1.0, _INT8, True),
        ParamSpec("FS_GCS_ENABLE", "gcs_failsafe", 1.0, _INT8, True),
        ParamSpec("FS_GCS_TIMEOUT", "gcs_timeout_s", 1.0, _REAL),
        ParamSpec("FS_OPTIONS", "fs_options", 1.0, _INT32, True),
        ParamSpec("FENCE_ENABLE", "fence_enable", 1.0, _INT8, True),
        ParamSpec("FENCE_TYPE", "fence_type", 1.0, _INT8, True),
        ParamSpec("FENCE_ACTION", "fence_action", 1.0, _INT8, True),
        ParamSpec("FENCE_ALT_MAX", "fence_alt_max_m", 1.0, _REAL),
        ParamSpec("FENCE_RADIUS", "fence_radius_m", 1.0, _REAL),
        ParamSpec("FENCE_MARGIN", "fence_margin_m", 1.0, _REAL),
        ParamSpec("ARMING_CHECK", "arming_check", 1.0, _INT32, True),
        ParamSpec("WPNAV_RADIUS", "wp_radius_m", 100.0, _REAL),
        ParamSpec("AUTO_OPTIONS", "auto_options", 1.0, _INT32, True),
    ),
    failsafe_map=_AP_FS,
    defaults={"critical_battery_action": 0.0, "gcs_failsafe": 0.0, "gcs_timeout_s": 5.0, "fs_options": 16.0,
              "fence_enable": 0.0, "fence_type": 7.0, "fence_action": 1.0, "fence_alt_max_m": 100.0,
              "fence_radius_m": 300.0, "fence_margin_m": 2.0, "failsafe_delay_s": 0.0,
              "arming_check": 1.0, "speed_xy_m_s": 10.0, "wp_radius_m": 2.0, "auto_options": 0.0},
    refuse_result=FAILED,
    flight_sw_version=(4 << 24) | (5 << 16) | (7 << 8) | mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL,
    default_streams_hz={},
    bytewise_int_params=False,
    data_streams=True,
    stream_buckets=True,
    # measured on ArduCopter 4.5.4 SITL (tests/sitl/probe.py): land complete ~2 s after touchdown
    # (disarmed 2.6 s after the altitude read 0.1 m, 6.9 s after a LAND from 2 m); a GUIDED takeoff leaves the ground 3.3 s after
    # its ack (spool-up and TKOFF_SLEW_TIME); "No such mode 99" and FAILED for an unknown mode;
    # HEARTBEAT STANDBY on the ground, armed or not, ACTIVE from lift-off
    land_detect_s=2.0,
    takeoff_spool_s=3.3,
    unknown_mode_result=FAILED,
    standby_until_airborne=True,
)

_PX4_AUTO = F_CUSTOM | F_AUTO | F_STAB | F_GUIDED
PX4 = Personality(
    name="px4",
    autopilot_id=mavlink.MAV_AUTOPILOT_PX4,
    modes={FlightMode.POSCTL: _px4(3), FlightMode.OFFBOARD: _px4(6), FlightMode.TAKEOFF: _px4(4, 2),
           FlightMode.LOITER: _px4(4, 3), FlightMode.RTL: _px4(4, 5), FlightMode.LAND: _px4(4, 6),
           FlightMode.AUTO: _px4(4, 4)},
    mode_names={FlightMode.POSCTL: "POSCTL", FlightMode.OFFBOARD: "OFFBOARD",
                FlightMode.TAKEOFF: "AUTO.TAKEOFF", FlightMode.LOITER: "AUTO.LOITER",
                FlightMode.RTL: "AUTO.RTL", FlightMode.LAND: "AUTO.LAND", FlightMode.AUTO: "AUTO.MISSION"},
    # HEARTBEAT.base_mode from vehicle_control_mode (streams/HEARTBEAT.hpp): OFFBOARD velocity
    # control has no auto flag (so no AUTO/GUIDED bits), only attitude control's STABILIZE
    base_flags={FlightMode.POSCTL: F_CUSTOM | F_STAB | F_MANUAL, FlightMode.OFFBOARD: F_CUSTOM | F_STAB,
                FlightMode.TAKEOFF: _PX4_AUTO, FlightMode.LOITER: _PX4_AUTO,
                FlightMode.RTL: _PX4_AUTO, FlightMode.LAND: _PX4_AUTO, FlightMode.AUTO: _PX4_AUTO},
    default_mode=FlightMode.LOITER,       # UserModeIntention's initial mode (v1.14): Hold
    hold_mode=FlightMode.LOITER,
    params=(
        ParamSpec("MAV_SYS_ID", "system_id", 1.0, _INT32, True),
        ParamSpec("MPC_XY_VEL_MAX", "speed_xy_m_s", 1.0, _REAL),
        ParamSpec("MPC_Z_VEL_MAX_UP", "speed_up_m_s", 1.0, _REAL),
        ParamSpec("MPC_Z_VEL_MAX_DN", "speed_down_m_s", 1.0, _REAL),
        ParamSpec("MPC_LAND_SPEED", "land_speed_m_s", 1.0, _REAL),
        ParamSpec("MIS_TAKEOFF_ALT", "takeoff_alt_m", 1.0, _REAL),
        ParamSpec("NAV_MC_ALT_RAD", "alt_acceptance_m", 1.0, _REAL),
        ParamSpec("RTL_RETURN_ALT", "rtl_alt_m", 1.0, _REAL),
        ParamSpec("COM_OF_LOSS_T", "offboard_loss_s", 1.0, _REAL),
        ParamSpec("COM_DISARM_PRFLT", "disarm_delay_s", 1.0, _REAL),
        ParamSpec("COM_DISARM_LAND", "disarm_land_s", 1.0, _REAL),
        ParamSpec("BAT1_CAPACITY", "capacity_mah", 1.0, _REAL),
        ParamSpec("BAT1_N_CELLS", "cells", 1.0, _INT32, True),
        ParamSpec("BAT1_V_EMPTY", "cell_empty_v", 1.0, _REAL),
        ParamSpec("BAT1_V_CHARGED", "cell_charged_v", 1.0, _REAL),
        ParamSpec("BAT1_V_LOAD_DROP", "cell_load_drop_v", 1.0, _REAL),
        ParamSpec("BAT_LOW_THR", "low_remaining_frac", 1.0, _REAL),
        ParamSpec("BAT_CRIT_THR", "critical_remaining_frac", 1.0, _REAL),
        ParamSpec("BAT_EMERGEN_THR", "emergency_remaining_frac", 1.0, _REAL),
        ParamSpec("COM_LOW_BAT_ACT", "low_battery_action", 1.0, _INT32, True),
        ParamSpec("COM_FAIL_ACT_T", "failsafe_delay_s", 1.0, _REAL),
        ParamSpec("NAV_DLL_ACT", "gcs_failsafe", 1.0, _INT32, True),
        ParamSpec("COM_DL_LOSS_T", "gcs_timeout_s", 1.0, _INT32, True),
        ParamSpec("GF_ACTION", "fence_action", 1.0, _INT32, True),
        ParamSpec("GF_MAX_VER_DIST", "fence_alt_max_m", 1.0, _REAL),
        ParamSpec("GF_MAX_HOR_DIST", "fence_radius_m", 1.0, _REAL),
        ParamSpec("NAV_ACC_RAD", "acceptance_radius_m", 1.0, _REAL),
    ),
    failsafe_map=_PX4_FS,
    defaults={"alt_acceptance_m": 0.8, "acceptance_radius_m": 2.0, "land_drift_m": 0.9,
              "emergency_remaining_frac": 0.05, "failsafe_delay_s": 5.0, "gcs_failsafe": 0.0,
              "gcs_timeout_s": 10.0, "fence_action": 2.0, "fence_alt_max_m": 0.0, "fence_radius_m": 0.0,
              "cell_empty_v": 3.6, "cell_charged_v": 4.05, "cell_load_drop_v": 0.1},
    refuse_result=TEMPORARILY_REJECTED,
    flight_sw_version=(1 << 24) | (14 << 16) | (3 << 8) | mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL,
    default_streams_hz={
        mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
        mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
        mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
        mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 5.0,
        mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
        mavlink.MAVLINK_MSG_ID_ATTITUDE: 5.0,
        mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
        # ... and the status streams of PX4's MAVLINK_MODE_NORMAL (mavlink_main.cpp; SYSTEM_TIME
        # is not one: only on request, or in the onboard modes)
        mavlink.MAVLINK_MSG_ID_VFR_HUD: 4.0,
        mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 0.5,
        mavlink.MAVLINK_MSG_ID_RC_CHANNELS: 5.0,
        mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 1.0,
        mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE: 1.0,
    },
    bytewise_int_params=True,
    data_streams=False,
    stream_buckets=False,
    # v1.14.3 SIH measured: spool-up (COM_SPOOLUP_TIME) and the takeoff ramp (MPC_TKO_RAMP_T, from
    # -g / MPC_Z_VEL_P_ACC up to MPC_TKO_SPEED) hold it on the ground this long after the command;
    # then at MPC_TKO_SPEED it is at 1.2 m 5.4-6.1 s after the command's ack
    takeoff_spool_s=4.8,
)


def personality_for(name: str) -> Personality:
    """The personality of `VehicleParams.personality` ('arducopter' | 'px4'); ValueError otherwise."""
    if name == "arducopter":
        return ARDUCOPTER
    if name == "px4":
        return PX4
    raise ValueError(f"unknown personality {name!r}")

