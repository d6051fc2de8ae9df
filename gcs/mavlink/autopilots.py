"""Autopilot personalities: ArduPilot vs PX4 mode tables, mode commands and flows.

Tables follow pymavlink's ``mavutil.mode_mapping_acm`` (ArduCopter) and ``mavutil.px4_map`` /
PX4's ``px4_custom_mode.h``; ``tests/mavlink/test_autopilots.py`` checks them against pymavlink.

- ArduPilot: ``custom_mode`` is the flight mode number (Copter GUIDED 4, LAND 9, RTL 6, BRAKE 17).
  Mode via MAV_CMD_DO_SET_MODE (176) p1 = 1 (custom mode enabled), p2 = custom mode. Velocity
  setpoints fly in GUIDED and stop the vehicle after 3 s without a new one.
- PX4: ``custom_mode = main << 16 | sub << 24``. DO_SET_MODE p1 = 1, p2 = main, p3 = sub.
  Setpoints fly in OFFBOARD (main 6); they must stream (> 2 Hz) before the switch and while in it;
  offboard is lost after COM_OF_LOSS_T (1 s by default).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Mapping

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_AUTOPILOT_INVALID = 8

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128

MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512

ARM_FORCE_MAGIC = 21196.0
"""COMPONENT_ARM_DISARM p2 that forces arming/disarming past pre-arm checks (both stacks)."""

Params7 = tuple[float, float, float, float, float, float, float]


class AutopilotKind(enum.Enum):
    """Which firmware family a vehicle runs, from HEARTBEAT.autopilot."""

    ARDUPILOT = "ardupilot"
    PX4 = "px4"
    UNKNOWN = "unknown"


def detect_autopilot(heartbeat_autopilot: int) -> AutopilotKind:
    """Personality from HEARTBEAT.autopilot (MAV_AUTOPILOT)."""
    if heartbeat_autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return AutopilotKind.ARDUPILOT
    if heartbeat_autopilot == MAV_AUTOPILOT_PX4:
        return AutopilotKind.PX4
    return AutopilotKind.UNKNOWN


ARDUCOPTER_MODES: Mapping[str, int] = {
    "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6,
    "CIRCLE": 7, "POSITION": 8, "LAND": 9, "OF_LOITER": 10, "DRIFT": 11, "SPORT": 13, "FLIP": 14,
    "AUTOTUNE": 15, "POSHOLD": 16, "BRAKE": 17, "THROW": 18, "AVOID_ADSB": 19,
    "GUIDED_NOGPS": 20, "SMART_RTL": 21, "FLOWHOLD": 22, "FOLLOW": 23, "ZIGZAG": 24,
    "SYSTEMID": 25, "AUTOROTATE": 26, "AUTO_RTL": 27, "TURTLE": 28, "RATE_ACRO": 29,
}
"""ArduCopter flight modes: name -> HEARTBEAT.custom_mode."""

PX4_MAIN_MANUAL, PX4_MAIN_ALTCTL, PX4_MAIN_POSCTL, PX4_MAIN_AUTO = 1, 2, 3, 4
PX4_MAIN_ACRO, PX4_MAIN_OFFBOARD, PX4_MAIN_STABILIZED, PX4_MAIN_RATTITUDE = 5, 6, 7, 8
PX4_SUB_AUTO_READY, PX4_SUB_AUTO_TAKEOFF, PX4_SUB_AUTO_LOITER, PX4_SUB_AUTO_MISSION = 1, 2, 3, 4
PX4_SUB_AUTO_RTL, PX4_SUB_AUTO_LAND, PX4_SUB_AUTO_RTGS, PX4_SUB_AUTO_FOLLOW_TARGET = 5, 6, 7, 8
PX4_SUB_AUTO_PRECLAND = 9

PX4_MODES: Mapping[str, tuple[int, int]] = {
    "MANUAL": (PX4_MAIN_MANUAL, 0),
    "ALTCTL": (PX4_MAIN_ALTCTL, 0),
    "POSCTL": (PX4_MAIN_POSCTL, 0),
    "ACRO": (PX4_MAIN_ACRO, 0),
    "OFFBOARD": (PX4_MAIN_OFFBOARD, 0),
    "STABILIZED": (PX4_MAIN_STABILIZED, 0),
    "RATTITUDE": (PX4_MAIN_RATTITUDE, 0),
    "READY": (PX4_MAIN_AUTO, PX4_SUB_AUTO_READY),
    "TAKEOFF": (PX4_MAIN_AUTO, PX4_SUB_AUTO_TAKEOFF),
    "LOITER": (PX4_MAIN_AUTO, PX4_SUB_AUTO_LOITER),
    "MISSION": (PX4_MAIN_AUTO, PX4_SUB_AUTO_MISSION),
    "RTL": (PX4_MAIN_AUTO, PX4_SUB_AUTO_RTL),
    "LAND": (PX4_MAIN_AUTO, PX4_SUB_AUTO_LAND),
    "RTGS": (PX4_MAIN_AUTO, PX4_SUB_AUTO_RTGS),
    "FOLLOWME": (PX4_MAIN_AUTO, PX4_SUB_AUTO_FOLLOW_TARGET),
    "PRECLAND": (PX4_MAIN_AUTO, PX4_SUB_AUTO_PRECLAND),
}
"""PX4 modes: name -> (main mode, sub mode)."""


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """PX4 HEARTBEAT.custom_mode from main and sub mode (``main << 16 | sub << 24``)."""
    return (main_mode & 0xFF) << 16 | (sub_mode & 0xFF) << 24


def px4_main_sub(custom_mode: int) -> tuple[int, int]:
    """(main mode, sub mode) from a PX4 HEARTBEAT.custom_mode."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


@dataclass(frozen=True)
class AutopilotProfile:
    """What the ground side needs to know to fly one firmware family with velocity setpoints.

    ``guided_mode``: the mode in which SET_POSITION_TARGET_LOCAL_NED velocity setpoints fly.
    ``setpoint_timeout_s``: vehicle time after the last setpoint at which the autopilot stops
    following (ArduPilot: stops after 3 s; PX4: leaves offboard after COM_OF_LOSS_T).
    ``stream_setpoints_before_mode``: PX4 rejects OFFBOARD unless setpoints already stream.
    """

    kind: AutopilotKind
    guided_mode: str
    land_mode: str
    rtl_mode: str
    hold_mode: str
    setpoint_timeout_s: float
    stream_setpoints_before_mode: bool
    min_setpoint_rate_hz: float

    def mode_number(self, name: str) -> int:
        """HEARTBEAT.custom_mode of the named mode; raises KeyError naming the mode."""
        key = name.upper()
        if self.kind is AutopilotKind.PX4:
            if key not in PX4_MODES:
                raise KeyError(f"unknown PX4 mode {name!r}")
            return px4_custom_mode(*PX4_MODES[key])
        if key not in ARDUCOPTER_MODES:
            raise KeyError(f"unknown ArduCopter mode {name!r}")
        return ARDUCOPTER_MODES[key]

    def mode_name(self, custom_mode: int) -> str:
        """Mode name of a HEARTBEAT.custom_mode, or ``"MODE(<n>)"`` when unknown."""
        return mode_name(self.kind, custom_mode)

    def set_mode_params(self, name: str) -> Params7:
        """MAV_CMD_DO_SET_MODE (176) params for the named mode."""
        if self.kind is AutopilotKind.PX4:
            main, sub = px4_main_sub(self.mode_number(name))
            return (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub), 0.0, 0.0, 0.0, 0.0)
        return (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(self.mode_number(name)), 0.0, 0.0, 0.0, 0.0, 0.0)

    def takeoff_params(self, altitude_rel_m: float, home_amsl_m: float | None = None) -> Params7:
        """MAV_CMD_NAV_TAKEOFF (22) params.

        ArduPilot takes p7 as altitude above home; PX4 as AMSL altitude (NaN: its default
        MIS_TAKEOFF_ALT), so PX4 needs the home altitude to climb to ``altitude_rel_m``.
        """
        if self.kind is AutopilotKind.PX4:
            p7 = math.nan if home_amsl_m is None else home_amsl_m + altitude_rel_m
            return (0.0, 0.0, 0.0, math.nan, math.nan, math.nan, p7)
        return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, float(altitude_rel_m))


def arm_params(arm: bool, force: bool = False) -> Params7:
    """MAV_CMD_COMPONENT_ARM_DISARM (400) params."""
    return (1.0 if arm else 0.0, ARM_FORCE_MAGIC if force else 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


ARDUPILOT_PROFILE = AutopilotProfile(
    kind=AutopilotKind.ARDUPILOT, guided_mode="GUIDED", land_mode="LAND", rtl_mode="RTL",
    hold_mode="BRAKE", setpoint_timeout_s=3.0, stream_setpoints_before_mode=False,
    min_setpoint_rate_hz=1.0,
)
PX4_PROFILE = AutopilotProfile(
    kind=AutopilotKind.PX4, guided_mode="OFFBOARD", land_mode="LAND", rtl_mode="RTL",
    hold_mode="LOITER", setpoint_timeout_s=1.0, stream_setpoints_before_mode=True,
    min_setpoint_rate_hz=2.0,
)


def profile_for(kind: AutopilotKind) -> AutopilotProfile:
    """The profile of a personality; UNKNOWN is flown as ArduPilot (the common MAVLink subset)."""
    return PX4_PROFILE if kind is AutopilotKind.PX4 else ARDUPILOT_PROFILE


_ARDUCOPTER_BY_NUMBER = {number: name for name, number in ARDUCOPTER_MODES.items()}
_PX4_BY_MAIN_SUB = {main_sub: name for name, main_sub in PX4_MODES.items()}


def mode_name(kind: AutopilotKind, custom_mode: int) -> str:
    """Mode name of HEARTBEAT.custom_mode for a personality; ``"MODE(<n>)"`` when unknown."""
    if kind is AutopilotKind.PX4:
        main, sub = px4_main_sub(custom_mode)
        name = _PX4_BY_MAIN_SUB.get((main, sub))
        if name is None and main != PX4_MAIN_AUTO:
            name = _PX4_BY_MAIN_SUB.get((main, 0))
        return name if name is not None else f"MODE({custom_mode})"
    if kind is AutopilotKind.ARDUPILOT:
        return _ARDUCOPTER_BY_NUMBER.get(custom_mode, f"MODE({custom_mode})")
    return f"MODE({custom_mode})"
