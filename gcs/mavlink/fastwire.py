"""Fast MAVLink 2 wire paths for the hot messages: struct unpacking straight from the frame, and
frame building without pymavlink's per-message objects.

pymavlink builds a message object per frame (decode ~20 us, encode ~8 us in CPython 3.11); a
ground station at 10 Hz control and 25 telemetry frames per vehicle per second spends most of its
link time there. This module is pure and byte-exact with pymavlink, and ``gcs.mavlink.codec`` uses
it only after its own checks (frame bounds, flags, CRC with CRC_EXTRA, payload length):

- ``FAST_DECODERS[msg_id](frame, payload_len)`` -> typed message, for HEARTBEAT, SYS_STATUS,
  LOCAL_POSITION_NED, GLOBAL_POSITION_INT, COMMAND_ACK, BATTERY_STATUS and EXTENDED_SYS_STATE.
  A MAVLink 2 payload whose trailing zeros were truncated is padded back, as pymavlink does. A
  message whose wire layout in the installed pymavlink is not the one written here is left out
  (the codec then takes pymavlink's path for it).
- ``encode_frame(mav, msg_type, *wire_fields)``: the frame pymavlink's ``msg.pack(mav)`` builds
  (trailing payload zeros trimmed, at least one byte kept; seq from ``mav.seq``; unsigned).

Frame layout, checksum and CRC_EXTRA are ``mavwire``'s.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.mavlink.autopilots import (
    MAV_MODE_FLAG_SAFETY_ARMED,
    detect_autopilot,
    mode_name,
)
from gcs.mavlink.messages import (
    UINT16_MAX,
    BatteryStatus,
    CommandAck,
    ExtendedSysState,
    GlobalPosition,
    Heartbeat,
    LandedState,
    LocalPosition,
    Message,
    SysStatus,
    battery_pack_voltage_v,
)
from mavwire import CRC_EXTRA_BYTE, HEADER_LEN_V2, STX_V2, x25crc

__all__ = ["FAST_DECODERS", "encode_frame", "wire_layout_ok"]

_CRC = struct.Struct("<H")
_STX = bytes((STX_V2,))
_ZEROS = bytes(256)

_LANDED: dict[int, LandedState] = {int(s): s for s in LandedState}
_MODE_NAMES: dict[tuple[int, int], tuple[Any, str]] = {}
"""(autopilot, custom_mode) -> (AutopilotKind, mode name): both are pure functions of the pair."""


def wire_layout_ok(msg_id: int, fmt: str, names: tuple[str, ...]) -> bool:
    """True when pymavlink's wire layout of ``msg_id`` is ``fmt`` with fields ``names`` in wire order."""
    msg_type = mavlink2.mavlink_map.get(msg_id)
    if msg_type is None:
        return False
    return bool(msg_type.unpacker.format == fmt and tuple(msg_type.ordered_fieldnames) == names)


def _unpacker(msg_id: int) -> Callable[[bytes, int], tuple[Any, ...]]:
    """payload(frame, payload_len) -> the wire tuple, zero padded like pymavlink's decode."""
    st: struct.Struct = mavlink2.mavlink_map[msg_id].unpacker
    size = st.size
    unpack_from = st.unpack_from
    unpack = st.unpack

    def payload(frame: bytes, plen: int) -> tuple[Any, ...]:
        if plen == size:
            return unpack_from(frame, HEADER_LEN_V2)
        return unpack(frame[HEADER_LEN_V2:HEADER_LEN_V2 + plen] + _ZEROS[:size - plen])

    return payload


def _heartbeat(payload: Callable[[bytes, int], tuple[Any, ...]]) -> Callable[[bytes, int], Message]:
    def decode(frame: bytes, plen: int) -> Message:
        custom_mode, vtype, autopilot, base_mode, system_status, _version = payload(frame, plen)
        key = (autopilot, custom_mode)
        resolved = _MODE_NAMES.get(key)
        if resolved is None:
            kind = detect_autopilot(autopilot)
            resolved = (kind, mode_name(kind, custom_mode))
            if len(_MODE_NAMES) < 4096:
                _MODE_NAMES[key] = resolved
        return Heartbeat(frame[5], frame[6], vtype, autopilot, base_mode, custom_mode, system_status,
                         bool(base_mode & MAV_MODE_FLAG_SAFETY_ARMED), resolved[0], resolved[1])
    return decode


def _sys_status(payload: Callable[[bytes, int], tuple[Any, ...]]) -> Callable[[bytes, int], Message]:
    def decode(frame: bytes, plen: int) -> Message:
        t = payload(frame, plen)
        vb, cb, br = t[4], t[5], t[12]
        return SysStatus(frame[5], frame[6], None if vb == UINT16_MAX else vb / 1000.0,
                         None if cb == -1 else cb / 100.0, None if br == -1 else int(br), t[2], t[0], t[1])
    return decode


def _local(payload: Callable[[bytes, int], tuple[Any, ...]]) -> Callable[[bytes, int], Message]:
    def decode(frame: bytes, plen: int) -> Message:
        t_ms, x, y, z, vx, vy, vz = payload(frame, plen)
        return LocalPosition(frame[5], frame[6], t_ms, (x, y, z), (vx, vy, vz))
    return decode


def _global(payload: Callable[[bytes, int], tuple[Any, ...]]) -> Callable[[bytes, int], Message]:
    def decode(frame: bytes, plen: int) -> Message:
        t_ms, lat, lon, alt, rel, vx, vy, vz, hdg = payload(frame, plen)
        return GlobalPosition(frame[5], frame[6], t_ms, lat * 1e-7, lon * 1e-7, alt / 1000.0, rel / 1000.0,
                              (vx / 100.0, vy / 100.0, vz / 100.0), None if hdg == UINT16_MAX else hdg / 100.0)
    return decode


def _ack(payload: Callable[[bytes, int], tuple[Any, ...]]) -> Callable[[bytes, int], Message]:
    def decode(frame: bytes, plen: int) -> Message:
        return CommandAck(frame[5], frame[6], *payload(frame, plen))
    return decode


def _battery(payload: Callable[[bytes, int], tuple[Any, ...]]) -> Callable[[bytes, int], Message]:
    def decode(frame: bytes, plen: int) -> Message:
        t = payload(frame, plen)
        pack_v, cells_v, measured = battery_pack_voltage_v(list(t[3:13]), list(t[20:24]))
        cb, rem, temp = t[13], t[17], t[2]
        return BatteryStatus(frame[5], frame[6], t[14], pack_v, cells_v, measured,
                             None if cb == -1 else cb / 100.0, None if rem == -1 else int(rem),
                             None if temp == 32767 else temp / 100.0)
    return decode


def _ext_state(payload: Callable[[bytes, int], tuple[Any, ...]]) -> Callable[[bytes, int], Message]:
    def decode(frame: bytes, plen: int) -> Message:
        vtol, landed = payload(frame, plen)
        return ExtendedSysState(frame[5], frame[6], vtol, _LANDED.get(landed, LandedState.UNDEFINED))
    return decode


_LAYOUTS: tuple[tuple[int, str, tuple[str, ...], Callable[..., Callable[[bytes, int], Message]]], ...] = (
    (0, "<IBBBBB", ("custom_mode", "type", "autopilot", "base_mode", "system_status", "mavlink_version"),
     _heartbeat),
    (1, "<IIIHHhHHHHHHbIII", (
        "onboard_control_sensors_present", "onboard_control_sensors_enabled", "onboard_control_sensors_health",
        "load", "voltage_battery", "current_battery", "drop_rate_comm", "errors_comm", "errors_count1",
        "errors_count2", "errors_count3", "errors_count4", "battery_remaining",
        "onboard_control_sensors_present_extended", "onboard_control_sensors_enabled_extended",
        "onboard_control_sensors_health_extended"), _sys_status),
    (32, "<Iffffff", ("time_boot_ms", "x", "y", "z", "vx", "vy", "vz"), _local),
    (33, "<IiiiihhhH", ("time_boot_ms", "lat", "lon", "alt", "relative_alt", "vx", "vy", "vz", "hdg"), _global),
    (77, "<HBBiBB", ("command", "result", "progress", "result_param2", "target_system", "target_component"), _ack),
    (147, "<iih10HhBBBbiB4HBI", (
        "current_consumed", "energy_consumed", "temperature", "voltages", "current_battery", "id",
        "battery_function", "type", "battery_remaining", "time_remaining", "charge_state", "voltages_ext",
        "mode", "fault_bitmask"), _battery),
    (245, "<BB", ("vtol_state", "landed_state"), _ext_state),
)

FAST_DECODERS: dict[int, Callable[[bytes, int], Message]] = {
    msg_id: make(_unpacker(msg_id)) for msg_id, fmt, names, make in _LAYOUTS if wire_layout_ok(msg_id, fmt, names)
}
"""msg_id -> decode(frame, payload_len): the typed message of a checked, whole MAVLink 2 frame."""


def encode_frame(mav: Any, msg_type: Any, *wire_fields: Any) -> bytes:
    """The unsigned MAVLink 2 frame of ``msg_type`` (a pymavlink message class) from ``mav``'s
    ids and sequence number, fields in wire order; byte-identical to ``msg.pack(mav)``."""
    full: bytes = msg_type.unpacker.pack(*wire_fields)
    payload = full.rstrip(b"\x00") or full[:1]  # MAVLink 2 trims trailing zeros, keeps one byte
    msg_id = msg_type.id
    body = bytes((len(payload), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent,
                  msg_id & 0xFF, (msg_id >> 8) & 0xFF, msg_id >> 16)) + payload
    return _STX + body + _CRC.pack(x25crc(body + CRC_EXTRA_BYTE[msg_id]))
