"""Typed, decoded telemetry: one frozen dataclass per MAVLink message the ground side uses.

Every message carries the sender's ``system_id`` and ``component_id``; messages that have a
vehicle time carry it as ``time_boot_ms`` (milliseconds since the vehicle booted). Units are in
the field names; "unknown" sentinels of the wire format become ``None``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from gcs.mavlink.autopilots import AutopilotKind

UINT16_MAX = 65535
MAV_SYS_STATUS_PREARM_CHECK = 0x10000000
"""SYS_STATUS sensor bit: the autopilot's pre-arm checks (MAV_SYS_STATUS_SENSOR)."""


class LandedState(enum.IntEnum):
    """MAV_LANDED_STATE of EXTENDED_SYS_STATE."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class MavResult(enum.IntEnum):
    """MAV_RESULT of COMMAND_ACK (SPEC §7)."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
    CANCELLED = 6


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """HEARTBEAT (0). ``mode_name`` is resolved with the personality's mode table."""

    system_id: int
    component_id: int
    vehicle_type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int
    armed: bool
    autopilot_kind: AutopilotKind
    mode_name: str


@dataclass(frozen=True, slots=True)
class BatteryStatus:
    """BATTERY_STATUS (147), pack voltage per SPEC §7.

    ``voltage_v``: sum of the valid entries of voltages[10] (UINT16_MAX = unused) and of
    voltages_ext[4] (0 = not supported); when cells are not measured the pack total sits in
    voltages[0], spilling into voltages[1] above 65534 mV, and the same sum recovers it.
    ``None`` when no entry is valid. ``cells_measured`` is False for that pack-total encoding.
    """

    system_id: int
    component_id: int
    battery_id: int
    voltage_v: float | None
    cell_voltages_v: tuple[float, ...]
    cells_measured: bool
    current_a: float | None
    remaining_pct: int | None
    temperature_c: float | None


@dataclass(frozen=True, slots=True)
class SysStatus:
    """SYS_STATUS (1): the pack voltage fallback (``voltage_battery`` mV, UINT16_MAX unknown) and
    the sensor bitmasks (``prearm_ok`` reads the pre-arm one)."""

    system_id: int
    component_id: int
    voltage_v: float | None
    current_a: float | None
    remaining_pct: int | None
    sensors_health: int
    sensors_present: int = 0
    sensors_enabled: int = 0

    @property
    def prearm_ok(self) -> bool | None:
        """The autopilot's pre-arm checks pass (MAV_SYS_STATUS_PREARM_CHECK healthy); None when it
        does not report that bit as present and enabled. ArduCopter clears it until it could arm
        (measured on 4.5.4 SITL: the first ~40 s after boot, waiting for its position estimate)."""
        if not self.sensors_present & self.sensors_enabled & MAV_SYS_STATUS_PREARM_CHECK:
            return None
        return bool(self.sensors_health & MAV_SYS_STATUS_PREARM_CHECK)


@dataclass(frozen=True, slots=True)
class GlobalPosition:
    """GLOBAL_POSITION_INT (33): lat/lon from degE7, altitudes from mm, velocity from cm/s."""

    system_id: int
    component_id: int
    time_boot_ms: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    relative_alt_m: float
    vel_ned_m_s: tuple[float, float, float]
    heading_deg: float | None


@dataclass(frozen=True, slots=True)
class LocalPosition:
    """LOCAL_POSITION_NED (32), relative to the vehicle's own EKF origin."""

    system_id: int
    component_id: int
    time_boot_ms: int
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class ExtendedSysState:
    """EXTENDED_SYS_STATE (245): the landed state."""

    system_id: int
    component_id: int
    vtol_state: int
    landed_state: LandedState


@dataclass(frozen=True, slots=True)
class CommandAck:
    """COMMAND_ACK (77)."""

    system_id: int
    component_id: int
    command: int
    result: int
    progress: int
    result_param2: int
    target_system: int
    target_component: int


@dataclass(frozen=True, slots=True)
class StatusText:
    """STATUSTEXT (253)."""

    system_id: int
    component_id: int
    severity: int
    text: str


@dataclass(frozen=True, slots=True)
class HomePosition:
    """HOME_POSITION (242). ``time_usec`` is 0 when the sender leaves the extension out."""

    system_id: int
    component_id: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    pos_ned_m: tuple[float, float, float]
    time_usec: int


@dataclass(frozen=True, slots=True)
class AutopilotVersion:
    """AUTOPILOT_VERSION (148)."""

    system_id: int
    component_id: int
    capabilities: int
    flight_sw_version: int
    uid: int


@dataclass(frozen=True, slots=True)
class ParamValue:
    """PARAM_VALUE (22)."""

    system_id: int
    component_id: int
    name: str
    value: float
    param_type: int
    index: int
    count: int


@dataclass(frozen=True, slots=True)
class MissionRequest:
    """MISSION_REQUEST (40) or MISSION_REQUEST_INT (51): the vehicle asks for item ``seq``."""

    system_id: int
    component_id: int
    seq: int
    mission_type: int
    is_int: bool


@dataclass(frozen=True, slots=True)
class MissionAck:
    """MISSION_ACK (47): ``result`` is MAV_MISSION_RESULT (0 accepted)."""

    system_id: int
    component_id: int
    result: int
    mission_type: int


@dataclass(frozen=True, slots=True)
class AutopilotEvent:
    """EVENT (410, PX4's events interface; not in pymavlink's dialect, ``mavwire.foreign``):
    ``event_id`` names the event in the firmware's event metadata, ``log_level`` 0 emergency ..
    7 debug (the external level), ``arguments`` its 40 argument bytes; ``event_time_ms`` its
    time since boot (not used as the vehicle's clock)."""

    system_id: int
    component_id: int
    event_id: int
    event_time_ms: int
    sequence: int
    log_level: int
    arguments: bytes


@dataclass(frozen=True, slots=True)
class OtherMessage:
    """A valid frame of a message id the ground side has no typed form for (its dialect name, or
    the firmware dialect's name of a ``mavwire.foreign`` id)."""

    system_id: int
    component_id: int
    msg_id: int
    msg_type: str


Message = (Heartbeat | BatteryStatus | SysStatus | GlobalPosition | LocalPosition | ExtendedSysState
           | CommandAck | StatusText | HomePosition | AutopilotVersion | ParamValue | MissionRequest | MissionAck
           | AutopilotEvent | OtherMessage)


def battery_pack_voltage_v(voltages_mv: list[int], voltages_ext_mv: list[int]) -> tuple[float | None, tuple[float, ...], bool]:
    """Pack voltage from BATTERY_STATUS cell arrays (SPEC §7).

    Returns ``(pack_v or None, valid entries in volts, cells_measured)``.
    """
    valid_mv = [v for v in voltages_mv if v != UINT16_MAX]
    valid_mv += [v for v in voltages_ext_mv if v not in (0, UINT16_MAX)]
    if not valid_mv:
        return None, (), False
    others_unused = all(v == UINT16_MAX for v in voltages_mv[2:]) and not any(
        v not in (0, UINT16_MAX) for v in voltages_ext_mv
    )
    pack_total_only = others_unused and (
        voltages_mv[1] == UINT16_MAX or voltages_mv[0] == UINT16_MAX - 1
    )
    return sum(valid_mv) / 1000.0, tuple(v / 1000.0 for v in valid_mv), not pack_total_only


MESSAGE_IDS: dict[type, int] = {
    Heartbeat: 0, SysStatus: 1, ParamValue: 22, LocalPosition: 32, GlobalPosition: 33,
    CommandAck: 77, BatteryStatus: 147, AutopilotVersion: 148, HomePosition: 242,
    ExtendedSysState: 245, StatusText: 253, MissionAck: 47, AutopilotEvent: 410,
}
"""MAVLink message id of each typed message class."""


def message_id(message: Message) -> int:
    """MAVLink message id of a typed message."""
    if isinstance(message, OtherMessage):
        return message.msg_id
    if isinstance(message, MissionRequest):
        return 51 if message.is_int else 40
    return MESSAGE_IDS[type(message)]


def time_boot_ms_of(message: Message) -> int | None:
    """The vehicle time a message carries, or None."""
    return getattr(message, "time_boot_ms", None)
