"""Autopilot personalities (ArduCopter, PX4) and the mode/arm state machine of one vehicle.

A `Personality` holds what differs between firmwares on the wire: HEARTBEAT autopilot id,
custom-mode encoding (ArduCopter: the mode number; PX4: main << 16 | sub << 24, px4_custom_mode.h),
base_mode flags, parameter names and the COMMAND_ACK results a refusal gets. `Autopilot` is the
mode/arm state machine: requests (arm, mode, takeoff, setpoints) in, MAV_RESULT codes out, and per
physics step `update(now_s, dyn)` advances its phases and gives the `dynamics.Command` to fly.
It never reads a clock and never touches bytes.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum
from typing import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim.dynamics import Command, CommandKind, DynState
from vehicle_sim.params import VehicleParams

__all__ = ["FlightMode", "Setpoint", "ParamSpec", "Personality", "ARDUCOPTER", "PX4",
           "personality_for", "Autopilot", "MAV_RESULT"]

MAV_RESULT = mavlink  # namespace for MAV_RESULT_* constants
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
class Setpoint:
    """An external setpoint in local NED (already converted from its MAVLink frame)."""

    pos_ned_m: tuple[float, float, float] | None
    vel_ned_m_s: tuple[float, float, float] | None
    yaw_rad: float | None
    yaw_rate_rad_s: float | None
    t_s: float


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
            iv = int(round(v))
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
            v = float(int(round(v)))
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
    if name == "arducopter":
        return ARDUCOPTER
    if name == "px4":
        return PX4
    raise ValueError(f"unknown personality {name!r}")


class _Phase(IntEnum):
    NONE = 0
    TAKEOFF = 1
    RTL_CLIMB = 2
    RTL_RETURN = 3
    DESCEND = 4


# Enum members as module constants: attribute access on an Enum class costs ~0.1 us, and the hot
# paths below (run every physics step / setpoint) compare against them several times.
_GUIDED, _RTL, _LAND, _OFFBOARD = FlightMode.GUIDED, FlightMode.RTL, FlightMode.LAND, FlightMode.OFFBOARD
_NONE, _TAKEOFF, _RTL_CLIMB, _RTL_RETURN, _DESCEND = (_Phase.NONE, _Phase.TAKEOFF, _Phase.RTL_CLIMB,
                                                      _Phase.RTL_RETURN, _Phase.DESCEND)
_MOTORS_OFF, _VELOCITY, _POSITION = CommandKind.MOTORS_OFF, CommandKind.VELOCITY, CommandKind.POSITION


class Autopilot:
    """Mode/arm state machine. All times are vehicle time (s); positions local NED of home."""

    def __init__(self, params: VehicleParams, notify: Callable[[str, str], None]) -> None:
        self.personality = personality_for(params.personality)
        self.notify = notify  # (kind, text) -> None, for events the vehicle turns into STATUSTEXT
        p = params
        dyn = p.dynamics
        self.settings: dict[str, float] = {
            "system_id": float(p.system_id), "gcs_system_id": float(p.gcs_system_id),
            "speed_xy_m_s": dyn.max_speed_xy_m_s, "speed_up_m_s": dyn.max_speed_up_m_s,
            "speed_down_m_s": dyn.max_speed_down_m_s, "land_speed_m_s": p.land_speed_m_s,
            "rtl_alt_m": p.rtl_alt_m, "takeoff_alt_m": p.takeoff_alt_m,
            "guided_timeout_s": p.guided_timeout_s, "offboard_loss_s": p.offboard_loss_s,
            "disarm_delay_s": p.disarm_delay_s, "disarm_land_s": 2.0,
            "capacity_mah": p.battery.capacity_ah * 1000.0, "cells": float(p.battery.cells),
            "low_voltage_v": p.low_voltage_v, "critical_voltage_v": p.critical_voltage_v,
            "low_remaining_frac": p.low_remaining_frac,
            "critical_remaining_frac": p.critical_remaining_frac,
            "low_battery_timer_s": p.low_battery_timer_s,
            "low_battery_action": float(self.personality.failsafe_map[
                {"none": 0, "land": 1, "rtl": 2}[p.low_battery_action]]),
        }
        self.offboard_min_rate_hz = p.offboard_min_rate_hz
        self._tau = dyn.time_constant_s
        self.land_detect_s = p.land_detect_s
        self.armed = False
        self.mode = self.personality.default_mode
        self.landed = True               # land complete (debounced on_ground)
        self._ground_since_s: float | None = 0.0
        self._armed_ground_since_s: float | None = None
        self._phase = _Phase.NONE
        self._hold_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._target_alt_m = 0.0
        self._setpoint: Setpoint | None = None
        self._last_sp_s = -math.inf
        self._command = Command()
        self._dirty = True
        self.motors_failed = False
        self._has_flown = False

    # ---- queries -------------------------------------------------------------------------
    def setting(self, key: str) -> float:
        return self.settings[key]

    def mode_name(self) -> str:
        return self.personality.mode_names[self.mode]

    def custom_mode(self) -> int:
        return self.personality.custom_mode(self.mode)

    def base_mode(self) -> int:
        b = self.personality.base_flags[self.mode]
        return b | F_ARMED if self.armed else b

    def landed_state(self, dyn: DynState) -> int:
        if self.landed:
            return int(mavlink.MAV_LANDED_STATE_ON_GROUND)
        if self._phase == _Phase.TAKEOFF:
            return int(mavlink.MAV_LANDED_STATE_TAKEOFF)
        if self.mode == FlightMode.LAND or self._phase == _Phase.DESCEND:
            return int(mavlink.MAV_LANDED_STATE_LANDING)
        return int(mavlink.MAV_LANDED_STATE_IN_AIR)

    def failsafe_action(self) -> str:
        native = int(self.settings["low_battery_action"])
        inv = {v: k for k, v in self.personality.failsafe_map.items()}
        return {0: "none", 1: "land", 2: "rtl"}.get(inv.get(native, 0), "none")

    # ---- requests (each returns a MAV_RESULT) --------------------------------------------
    def request_arm(self, arm: bool, force: bool, now_s: float, dyn: DynState, battery_ok: bool) -> int:
        if arm:
            if self.armed:
                return ACCEPTED
            if not battery_ok and not force:
                self.notify("rejected", "PreArm: Battery below minimum arming voltage"
                            if self.personality is ARDUCOPTER else "Arming denied: battery too low")
                return self.personality.refuse_result
            if self.mode in (FlightMode.RTL, FlightMode.LAND) and self.personality is ARDUCOPTER:
                self.notify("rejected", "Arm: Mode not armable")
                return FAILED
            self.armed = True
            self.motors_failed = False
            self._armed_ground_since_s = now_s if self.landed else None
            self._dirty = True
            return ACCEPTED
        if not self.armed:
            return ACCEPTED
        if not self.landed and not force:
            self.notify("rejected", "Disarm: vehicle in flight")
            return self.personality.refuse_result
        self.disarm()
        return ACCEPTED

    def disarm(self) -> None:
        self.armed = False
        self._has_flown = False
        self._phase = _Phase.NONE
        self._armed_ground_since_s = None
        self._dirty = True

    def request_mode(self, mode: FlightMode, now_s: float, dyn: DynState) -> int:
        if mode not in self.personality.modes:
            return DENIED
        if mode == self.mode:
            return ACCEPTED
        if mode == FlightMode.OFFBOARD and not self.offboard_available(now_s):
            self.notify("rejected", "Switching to Offboard is currently not available")
            return TEMPORARILY_REJECTED
        if mode == FlightMode.TAKEOFF:
            return self.request_takeoff(self.settings["takeoff_alt_m"], now_s, dyn)
        self._enter(mode, dyn)
        return ACCEPTED

    def request_takeoff(self, alt_m: float, now_s: float, dyn: DynState) -> int:
        """NAV_TAKEOFF to alt_m above home (ArduCopter: in GUIDED; PX4: enters AUTO.TAKEOFF)."""
        if not self.armed:
            self.notify("rejected", "Takeoff: vehicle not armed")
            return FAILED if self.personality is ARDUCOPTER else DENIED
        if not self.landed:
            return FAILED if self.personality is ARDUCOPTER else ACCEPTED
        if self.personality is ARDUCOPTER and self.mode not in (FlightMode.GUIDED, FlightMode.LOITER):
            return FAILED
        if not alt_m > 0.0 or not math.isfinite(alt_m):
            return DENIED
        if self.personality is PX4:
            self.mode = FlightMode.TAKEOFF
        self._phase = _Phase.TAKEOFF
        self._target_alt_m = alt_m
        self._hold_ned_m = (dyn.pos_ned_m[0], dyn.pos_ned_m[1], -alt_m)
        self._setpoint = None
        self._dirty = True
        return ACCEPTED

    def set_setting(self, key: str, value: float) -> None:
        """Change a setting (from PARAM_SET or a command); it takes effect at the next tick."""
        self.settings[key] = value
        self._dirty = True

    def request_reposition(self, pos_ned_m: tuple[float, float, float], dyn: DynState) -> int:
        """MAV_CMD_DO_REPOSITION: ArduCopter flies there in GUIDED; PX4 holds there (AUTO.LOITER)."""
        if not self.armed or self.landed:
            return self.personality.refuse_result
        if self.personality is ARDUCOPTER:
            if self.mode != FlightMode.GUIDED:
                return FAILED
            self._phase = _Phase.NONE
            self._setpoint = Setpoint(pos_ned_m, None, None, None, self._last_sp_s)
        else:
            self._enter(FlightMode.LOITER, dyn)
            self._hold_ned_m = pos_ned_m
        self._dirty = True
        return ACCEPTED

    def offboard_available(self, now_s: float) -> bool:
        """PX4: the setpoint signal is present, i.e. the last setpoint is younger than one period of
        the minimum stream rate (2 Hz: 0.5 s), as PX4's commander checks offboard_control_mode."""
        return now_s - self._last_sp_s <= 1.0 / self.offboard_min_rate_hz

    def handle_setpoint(self, sp: Setpoint) -> bool:
        """SET_POSITION_TARGET_*: returns whether it was taken (flown now or counted for OFFBOARD)."""
        if self.personality is PX4:
            self._last_sp_s = sp.t_s
            self._setpoint = sp
            if self.mode == _OFFBOARD:
                self._dirty = True
            return True
        if self.mode != _GUIDED or not self.armed or self.landed or self._phase == _TAKEOFF:
            return False
        self._setpoint = sp
        self._last_sp_s = sp.t_s
        self._dirty = True
        return True

    def enter_failsafe(self, action: str, dyn: DynState) -> None:
        if action == "land" and self.mode != FlightMode.LAND:
            self._enter(FlightMode.LAND, dyn)
        elif action == "rtl" and self.mode != FlightMode.RTL:
            self._enter(FlightMode.RTL, dyn)

    def fail_motors(self) -> None:
        """Depleted pack: motors stop, the vehicle is disarmed and falls."""
        self.motors_failed = True
        self.disarm()

    def reboot(self) -> None:
        self.mode = self.personality.default_mode if self.landed else self.personality.hold_mode
        self._setpoint = None
        self._last_sp_s = -math.inf
        if self.landed:
            self.disarm()
        self._dirty = True

    # ---- internals -----------------------------------------------------------------------
    def _enter(self, mode: FlightMode, dyn: DynState) -> None:
        self.mode = mode
        self._phase = _Phase.NONE
        self._dirty = True
        p = dyn.pos_ned_m
        if mode == FlightMode.RTL and self.landed:
            self._phase = _Phase.DESCEND          # already home and down: nothing to fly
            self._hold_ned_m = (p[0], p[1], 0.0)
        elif mode == FlightMode.RTL:
            self._phase = _Phase.RTL_CLIMB
            self._target_alt_m = max(-p[2], self.settings["rtl_alt_m"])
            self._hold_ned_m = (p[0], p[1], -self._target_alt_m)
        elif mode == FlightMode.LAND:
            self._phase = _Phase.DESCEND
            self._hold_ned_m = (p[0], p[1], 0.0)
        else:
            self._hold_at_stopping_point(dyn)
        if mode == FlightMode.GUIDED:
            self._setpoint = None

    def _hold_at_stopping_point(self, dyn: DynState) -> None:
        tau = self._tau
        p, v = dyn.pos_ned_m, dyn.vel_ned_m_s
        self._hold_ned_m = (p[0] + v[0] * tau, p[1] + v[1] * tau, min(0.0, p[2] + v[2] * tau))

    def _fall_back_to_hold(self, dyn: DynState, text: str) -> None:
        self.notify("failsafe", text)
        self._enter(self.personality.hold_mode if self.personality is PX4 else self.mode, dyn)

    def update(self, now_s: float, dyn: DynState) -> Command:
        """One physics tick: land detection, auto-disarm, timeouts and phases; the command to fly."""
        s = self.settings
        if dyn.on_ground:
            if self._ground_since_s is None:
                self._ground_since_s = now_s
            if not self.landed and now_s - self._ground_since_s >= self.land_detect_s:
                self.landed = True
                self._dirty = True
                if self.armed:
                    self._armed_ground_since_s = now_s
                    if self.mode in (_LAND, _RTL) and self.personality is ARDUCOPTER:
                        self.disarm()
                        self.notify("landed", "Land complete: disarmed")
        else:
            self._ground_since_s = None
            if self.armed:
                self._has_flown = True
            if self.landed:
                self.landed = False
                self._armed_ground_since_s = None
                self._dirty = True

        if self.armed and self.landed and self._phase != _TAKEOFF:
            t0 = self._armed_ground_since_s
            if t0 is None:
                self._armed_ground_since_s = t0 = now_s
            # PX4: COM_DISARM_LAND after a landing, COM_DISARM_PRFLT if it never took off;
            # ArduCopter: DISARM_DELAY either way (LAND/RTL disarm at touchdown above).
            delay = s["disarm_land_s"] if (self.personality is PX4 and self._has_flown) else s["disarm_delay_s"]
            if delay > 0.0 and now_s - t0 >= delay:
                self.disarm()
                self.notify("disarmed", "Auto disarmed")

        if self.mode == _OFFBOARD and now_s - self._last_sp_s > s["offboard_loss_s"]:
            self._fall_back_to_hold(dyn, "Failsafe: offboard signal lost, holding")
        if (self.mode == _GUIDED and self._setpoint is not None
                and self._setpoint.vel_ned_m_s is not None
                and now_s - self._last_sp_s > s["guided_timeout_s"]):
            sp = self._setpoint
            if sp.pos_ned_m is not None:
                self._setpoint = Setpoint(sp.pos_ned_m, None, sp.yaw_rad, None, sp.t_s)
            else:
                self._setpoint = None
                self._hold_at_stopping_point(dyn)
            self._dirty = True

        p = dyn.pos_ned_m
        if self._phase == _TAKEOFF and -p[2] >= self._target_alt_m - 0.1:
            self._phase = _NONE
            if self.personality is PX4:
                self.mode = FlightMode.LOITER
            self._dirty = True
        elif self._phase == _RTL_CLIMB and -p[2] >= self._target_alt_m - 0.1:
            self._phase = _RTL_RETURN
            self._hold_ned_m = (0.0, 0.0, -self._target_alt_m)
            self._dirty = True
        elif self._phase == _RTL_RETURN and math.hypot(p[0], p[1]) < 0.2:
            self._phase = _DESCEND
            self._hold_ned_m = (0.0, 0.0, 0.0)
            self._dirty = True
        if self._dirty:
            self._command = self._make_command()
            self._dirty = False
        return self._command

    def _make_command(self) -> Command:
        s = self.settings
        if not self.armed:
            return Command(_MOTORS_OFF)
        vxy, vup, vdn = s["speed_xy_m_s"], s["speed_up_m_s"], s["speed_down_m_s"]
        if self._phase == _DESCEND or self.mode == _LAND:
            h = self._hold_ned_m
            return Command(_POSITION, (0.0, 0.0, s["land_speed_m_s"]), (h[0], h[1], 0.0),
                           speed_xy_m_s=vxy, speed_up_m_s=vup, speed_down_m_s=s["land_speed_m_s"])
        if self._phase != _NONE:
            return Command(_POSITION, pos_ned_m=self._hold_ned_m, speed_xy_m_s=vxy,
                           speed_up_m_s=vup, speed_down_m_s=vdn)
        if self.landed and not (self.mode == _OFFBOARD):
            return Command(_VELOCITY, speed_xy_m_s=vxy)
        sp = self._setpoint
        if self.mode in (_GUIDED, _OFFBOARD) and sp is not None:
            yaw_rate = sp.yaw_rate_rad_s if sp.yaw_rate_rad_s is not None else 0.0
            if sp.pos_ned_m is not None:
                return Command(_POSITION, sp.vel_ned_m_s or (0.0, 0.0, 0.0), sp.pos_ned_m,
                               sp.yaw_rad, yaw_rate, vxy, vup, vdn)
            if sp.vel_ned_m_s is not None:
                return Command(_VELOCITY, sp.vel_ned_m_s, None, sp.yaw_rad, yaw_rate,
                               vxy, vup, vdn)
        if self.mode == _OFFBOARD and self.landed:
            return Command(_VELOCITY, speed_xy_m_s=vxy)
        return Command(_POSITION, pos_ned_m=self._hold_ned_m, speed_xy_m_s=vxy,
                       speed_up_m_s=vup, speed_down_m_s=vdn)
