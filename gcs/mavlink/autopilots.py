"""Autopilot identities and mode tables: the ``AutopilotKind`` enum (from the config and from
HEARTBEAT.autopilot), ArduCopter's and PX4's flight modes, and the MAV_CMD ids the ground side
sends. What the ground side does with them per firmware is ``gcs.mavlink.profiles``.

Tables follow pymavlink's ``mavutil.mode_mapping_acm`` (ArduCopter) and ``mavutil.px4_map`` /
PX4's ``px4_custom_mode.h``; ``tests/mavlink/test_mav_geo_autopilots.py`` checks them against
pymavlink.

- ArduCopter: ``custom_mode`` is the flight mode number (GUIDED 4, LAND 9, RTL 6, BRAKE 17).
- PX4: ``custom_mode = main << 16 | sub << 24`` (OFFBOARD: main 6; AUTO.LOITER: main 4, sub 3).
"""

from __future__ import annotations

import enum
from collections.abc import Mapping

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_AUTOPILOT_INVALID = 8

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128

MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_NAV_LAND = 21
MAV_CMD_SET_MESSAGE_INTERVAL = 511

Params7 = tuple[float, float, float, float, float, float, float]


class AutopilotKind(enum.Enum):
    """Which firmware a vehicle runs: the config's ``autopilot`` (its value is the config's
    spelling), and what a HEARTBEAT.autopilot says (UNKNOWN: neither of the two).

    ArduPilot's MAV_AUTOPILOT (3) is shared by its vehicle types; the ground side flies
    multicopters, so it reads as ArduCopter (its mode table)."""

    ARDUCOPTER = "arducopter"
    PX4 = "px4"
    UNKNOWN = "unknown"


def detect_autopilot(heartbeat_autopilot: int) -> AutopilotKind:
    """Personality from HEARTBEAT.autopilot (MAV_AUTOPILOT)."""
    if heartbeat_autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return AutopilotKind.ARDUCOPTER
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
    if kind is AutopilotKind.ARDUCOPTER:
        return _ARDUCOPTER_BY_NUMBER.get(custom_mode, f"MODE({custom_mode})")
    return f"MODE({custom_mode})"
