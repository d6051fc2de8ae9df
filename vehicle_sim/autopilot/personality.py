"""Autopilot personalities: what differs between ArduCopter and PX4 on the wire, as data.

A `Personality` holds a firmware's HEARTBEAT autopilot id, its custom-mode encoding (ArduCopter: the
mode number; PX4: main << 16 | sub << 24, px4_custom_mode.h), base_mode flags, parameter names and
scales (`ParamSpec`, with PX4's bytewise integers), the COMMAND_ACK result a refusal gets, default
stream rates and whether it honours REQUEST_DATA_STREAM. `FlightMode` names the behaviours the
simulator flies; each personality encodes its own subset. The MAV_RESULT codes the autopilot
answers with are module constants here. Pure data and lookups: no state, no clock, no bytes.
"""

from __future__ import annotations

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

# Low-battery failsafe action: canonical setting 0 none, 1 land, 2 rtl.
_AP_FS = {0: 0, 1: 1, 2: 2}          # BATT_FS_LOW_ACT: 0 none, 1 land, 2 RTL
_PX4_FS = {0: 0, 1: 2, 2: 1}         # COM_LOW_BAT_ACT: 0 warning, 1 return, 2 land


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
    refuse_result: int                           # result for a request refused in this state
    flight_sw_version: int
    default_streams_hz: dict[int, float]
    bytewise_int_params: bool
    data_streams: bool                           # honours REQUEST_DATA_STREAM (ArduPilot; PX4 ignores it)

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
        """PARAM_SET.param_value -> setting value."""
        if spec.integer and self.bytewise_int_params:
            v = float(struct.unpack("<i", struct.pack("<f", raw))[0])
        else:
            v = float(raw)
        if spec.integer:
            v = float(round(v))
        return v / spec.scale


def _px4(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


_AP_BASE = F_CUSTOM | F_STAB | F_MANUAL
ARDUCOPTER = Personality(
    name="arducopter",
    autopilot_id=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
    modes={FlightMode.STABILIZE: 0, FlightMode.GUIDED: 4, FlightMode.LOITER: 5, FlightMode.RTL: 6,
           FlightMode.LAND: 9, FlightMode.BRAKE: 17},
    mode_names={FlightMode.STABILIZE: "STABILIZE", FlightMode.GUIDED: "GUIDED",
                FlightMode.LOITER: "LOITER", FlightMode.RTL: "RTL", FlightMode.LAND: "LAND",
                FlightMode.BRAKE: "BRAKE"},
    base_flags={FlightMode.STABILIZE: _AP_BASE, FlightMode.GUIDED: _AP_BASE | F_GUIDED,
                FlightMode.LOITER: _AP_BASE | F_GUIDED, FlightMode.RTL: _AP_BASE | F_GUIDED,
                FlightMode.LAND: _AP_BASE | F_GUIDED, FlightMode.BRAKE: _AP_BASE | F_GUIDED},
    default_mode=FlightMode.STABILIZE,
    hold_mode=FlightMode.BRAKE,
    params=(
        ParamSpec("SYSID_THISMAV", "system_id", 1.0, _INT8, True),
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
    ),
    failsafe_map=_AP_FS,
    refuse_result=FAILED,
    flight_sw_version=(4 << 24) | (5 << 16) | (7 << 8) | mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL,
    default_streams_hz={},
    bytewise_int_params=False,
    data_streams=True,
)

_PX4_AUTO = F_CUSTOM | F_AUTO | F_STAB | F_GUIDED
PX4 = Personality(
    name="px4",
    autopilot_id=mavlink.MAV_AUTOPILOT_PX4,
    modes={FlightMode.POSCTL: _px4(3), FlightMode.OFFBOARD: _px4(6), FlightMode.TAKEOFF: _px4(4, 2),
           FlightMode.LOITER: _px4(4, 3), FlightMode.RTL: _px4(4, 5), FlightMode.LAND: _px4(4, 6)},
    mode_names={FlightMode.POSCTL: "POSCTL", FlightMode.OFFBOARD: "OFFBOARD",
                FlightMode.TAKEOFF: "AUTO.TAKEOFF", FlightMode.LOITER: "AUTO.LOITER",
                FlightMode.RTL: "AUTO.RTL", FlightMode.LAND: "AUTO.LAND"},
    base_flags={FlightMode.POSCTL: F_CUSTOM | F_STAB | F_MANUAL, FlightMode.OFFBOARD: _PX4_AUTO,
                FlightMode.TAKEOFF: _PX4_AUTO, FlightMode.LOITER: _PX4_AUTO,
                FlightMode.RTL: _PX4_AUTO, FlightMode.LAND: _PX4_AUTO},
    default_mode=FlightMode.POSCTL,
    hold_mode=FlightMode.LOITER,
    params=(
        ParamSpec("MAV_SYS_ID", "system_id", 1.0, _INT32, True),
        ParamSpec("MPC_XY_VEL_MAX", "speed_xy_m_s", 1.0, _REAL),
        ParamSpec("MPC_Z_VEL_MAX_UP", "speed_up_m_s", 1.0, _REAL),
        ParamSpec("MPC_Z_VEL_MAX_DN", "speed_down_m_s", 1.0, _REAL),
        ParamSpec("MPC_LAND_SPEED", "land_speed_m_s", 1.0, _REAL),
        ParamSpec("MIS_TAKEOFF_ALT", "takeoff_alt_m", 1.0, _REAL),
        ParamSpec("RTL_RETURN_ALT", "rtl_alt_m", 1.0, _REAL),
        ParamSpec("COM_OF_LOSS_T", "offboard_loss_s", 1.0, _REAL),
        ParamSpec("COM_DISARM_PRFLT", "disarm_delay_s", 1.0, _REAL),
        ParamSpec("COM_DISARM_LAND", "disarm_land_s", 1.0, _REAL),
        ParamSpec("BAT1_CAPACITY", "capacity_mah", 1.0, _REAL),
        ParamSpec("BAT1_N_CELLS", "cells", 1.0, _INT32, True),
        ParamSpec("BAT_LOW_THR", "low_remaining_frac", 1.0, _REAL),
        ParamSpec("BAT_CRIT_THR", "critical_remaining_frac", 1.0, _REAL),
        ParamSpec("COM_LOW_BAT_ACT", "low_battery_action", 1.0, _INT32, True),
    ),
    failsafe_map=_PX4_FS,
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
    },
    bytewise_int_params=True,
    data_streams=False,
)


def personality_for(name: str) -> Personality:
    """The personality of `VehicleParams.personality` ('arducopter' | 'px4'); ValueError otherwise."""
    if name == "arducopter":
        return ARDUCOPTER
    if name == "px4":
        return PX4
    raise ValueError(f"unknown personality {name!r}")

