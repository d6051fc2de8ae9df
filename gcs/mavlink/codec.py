"""Pure MAVLink codec: datagrams -> typed telemetry, and the encoders the ground side sends.

Dialect ardupilotmega, MAVLink 2.0, imported explicitly from ``pymavlink.dialects.v20`` (no
environment variables). The decoder splits each datagram with ``mavwire.scan_frames``: bytes
that are not part of a valid MAVLink 2 frame are skipped and counted, never raised. Each maximal
run of skipped bytes counts once, under the reason of the first frame candidate in it
(``DECODE_REASONS``; see ``mavwire.scan``):

- ``not_mavlink``: no frame start in the run (boot banners, NMEA, noise);
- ``truncated``: a frame header whose frame runs past the end of the datagram;
- ``bad_header``: unknown incompatibility flags;
- ``bad_crc``: checksum mismatch (CRC_EXTRA included);
- ``bad_length``: valid checksum but a payload longer than the message allows;
- ``unknown_msg_id``: a message id the dialect does not define;
- ``decode_error``: pymavlink could not build the message.

Valid frames of the ids ``mavwire.foreign`` knows (messages PX4 sends that pymavlink's dialect
lacks: LINK_NODE_STATUS, EVENT, CURRENT_EVENT_SEQUENCE, TIME_ESTIMATE_TO_TARGET...) are frames,
not garbage: EVENT decodes to ``AutopilotEvent``, the others to ``OtherMessage``, and each is
counted per id in ``unknown_ids`` (not in ``counters``, whose skip reasons are the link's drops).
Valid MAVLink 1 frames are skipped and counted as ``mavlink1`` (the fleet speaks v2 only).
``skipped_bytes`` counts bytes; ``frames`` counts good frames. Signed frames decode like any
other, their signature kept in ``Frame.raw``; checking it (and signing what is sent) is
``gcs.mavlink.signing``'s, which ``GroundStation`` applies when ``link.signing`` is set.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.common import fastpaths
from gcs.mavlink.autopilots import (
    MAV_AUTOPILOT_INVALID,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_MODE_FLAG_SAFETY_ARMED,
    Params7,
    detect_autopilot,
    mode_name,
)
from gcs.mavlink.fastwire import FAST_DECODERS, encode_frame
from gcs.mavlink.messages import (
    UINT16_MAX,
    AutopilotEvent,
    AutopilotVersion,
    BatteryStatus,
    CommandAck,
    ExtendedSysState,
    GlobalPosition,
    Heartbeat,
    HomePosition,
    LandedState,
    LocalPosition,
    Message,
    MissionAck,
    MissionRequest,
    OtherMessage,
    ParamValue,
    StatusText,
    SysStatus,
    battery_pack_voltage_v,
)
from mavwire import (
    CHECKSUM_LEN,
    CRC_EXTRA_BYTE,
    HEADER_LEN_V2,
    IFLAG_SIGNED,
    MIN_FRAME_LEN_V2,
    PAYLOAD_LEN,
    SCAN_REASONS,
    SIGNATURE_LEN,
    STX_V2,
    scan_frames,
    x25crc,
)
from mavwire.foreign import EVENT_ID, FOREIGN_MESSAGES, decode_event_payload

MAV_TYPE_GCS = 6
MAV_COMP_ID_MISSIONPLANNER = 190
MAV_COMP_ID_AUTOPILOT1 = 1
MAV_FRAME_LOCAL_NED = 1
MAV_STATE_ACTIVE = 4

TYPE_MASK_VELOCITY_ONLY = 0x0DC7
"""SET_POSITION_TARGET_LOCAL_NED: ignore position, acceleration, yaw and yaw rate (3527)."""
TYPE_MASK_POSITION_VELOCITY = 0x0DC0
"""SET_POSITION_TARGET_LOCAL_NED: position and velocity used; acceleration, yaw, yaw rate not."""

DECODE_REASONS = (*SCAN_REASONS, "decode_error")

_MAP: dict[int, Any] = mavlink2.mavlink_map


@dataclass(frozen=True, slots=True)
class Frame:
    """One valid frame of a datagram: its exact bytes and its typed message."""

    raw: bytes
    msg_id: int
    message: Message


_FAST_SIZES: dict[int, tuple[int, bytes, Callable[[bytes, int], Message]]] = {
    msg_id: (PAYLOAD_LEN[msg_id], CRC_EXTRA_BYTE[msg_id], decode) for msg_id, decode in FAST_DECODERS.items()
}
"""msg_id -> (full payload size, CRC_EXTRA byte, fast decoder) of the hot messages."""
_SET_POSITION_TARGET_LOCAL_NED = _MAP[mavlink2.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED]
_HEARTBEAT = _MAP[mavlink2.MAVLINK_MSG_ID_HEARTBEAT]
_COMMAND_LONG = _MAP[mavlink2.MAVLINK_MSG_ID_COMMAND_LONG]


def _text(value: Any) -> str:
    if isinstance(value, (bytes, bytearray)):
        return bytes(value).split(b"\x00", 1)[0].decode("utf-8", errors="replace")
    return str(value).split("\x00", 1)[0]


def _to_heartbeat(m: Any, sysid: int, compid: int) -> Heartbeat:
    kind = detect_autopilot(m.autopilot)
    return Heartbeat(
        sysid, compid, m.type, m.autopilot, m.base_mode, m.custom_mode, m.system_status,
        bool(m.base_mode & MAV_MODE_FLAG_SAFETY_ARMED), kind, mode_name(kind, m.custom_mode),
    )


def _to_battery(m: Any, sysid: int, compid: int) -> BatteryStatus:
    pack_v, cells_v, measured = battery_pack_voltage_v(list(m.voltages), list(m.voltages_ext))
    return BatteryStatus(
        sysid, compid, m.id, pack_v, cells_v, measured,
        None if m.current_battery == -1 else m.current_battery / 100.0,
        None if m.battery_remaining == -1 else int(m.battery_remaining),
        None if m.temperature == 32767 else m.temperature / 100.0,
    )


def _to_sys_status(m: Any, sysid: int, compid: int) -> SysStatus:
    return SysStatus(
        sysid, compid,
        None if m.voltage_battery == UINT16_MAX else m.voltage_battery / 1000.0,
        None if m.current_battery == -1 else m.current_battery / 100.0,
        None if m.battery_remaining == -1 else int(m.battery_remaining),
        m.onboard_control_sensors_health, m.onboard_control_sensors_present, m.onboard_control_sensors_enabled,
    )


def _to_global(m: Any, sysid: int, compid: int) -> GlobalPosition:
    return GlobalPosition(
        sysid, compid, m.time_boot_ms, m.lat * 1e-7, m.lon * 1e-7, m.alt / 1000.0,
        m.relative_alt / 1000.0, (m.vx / 100.0, m.vy / 100.0, m.vz / 100.0),
        None if m.hdg == UINT16_MAX else m.hdg / 100.0,
    )


def _to_local(m: Any, sysid: int, compid: int) -> LocalPosition:
    return LocalPosition(
        sysid, compid, m.time_boot_ms, (float(m.x), float(m.y), float(m.z)),
        (float(m.vx), float(m.vy), float(m.vz)),
    )


def _to_ext_state(m: Any, sysid: int, compid: int) -> ExtendedSysState:
    landed = m.landed_state if m.landed_state in LandedState._value2member_map_ else 0
    return ExtendedSysState(sysid, compid, m.vtol_state, LandedState(landed))


def _to_ack(m: Any, sysid: int, compid: int) -> CommandAck:
    return CommandAck(
        sysid, compid, m.command, m.result, m.progress, m.result_param2, m.target_system,
        m.target_component,
    )


def _to_home(m: Any, sysid: int, compid: int) -> HomePosition:
    return HomePosition(
        sysid, compid, m.latitude * 1e-7, m.longitude * 1e-7, m.altitude / 1000.0,
        (float(m.x), float(m.y), float(m.z)), int(m.time_usec),
    )


_CONVERTERS: dict[int, Callable[[Any, int, int], Message]] = {
    mavlink2.MAVLINK_MSG_ID_HEARTBEAT: _to_heartbeat,
    mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS: _to_battery,
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS: _to_sys_status,
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: _to_global,
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: _to_local,
    mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: _to_ext_state,
    mavlink2.MAVLINK_MSG_ID_COMMAND_ACK: _to_ack,
    mavlink2.MAVLINK_MSG_ID_STATUSTEXT: lambda m, s, c: StatusText(s, c, m.severity, _text(m.text)),
    mavlink2.MAVLINK_MSG_ID_HOME_POSITION: _to_home,
    mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION: lambda m, s, c: AutopilotVersion(
        s, c, m.capabilities, m.flight_sw_version, m.uid
    ),
    mavlink2.MAVLINK_MSG_ID_PARAM_VALUE: lambda m, s, c: ParamValue(
        s, c, _text(m.param_id), float(m.param_value), m.param_type, m.param_index, m.param_count
    ),
    mavlink2.MAVLINK_MSG_ID_MISSION_REQUEST: lambda m, s, c: MissionRequest(s, c, m.seq, m.mission_type, False),
    mavlink2.MAVLINK_MSG_ID_MISSION_REQUEST_INT: lambda m, s, c: MissionRequest(s, c, m.seq, m.mission_type, True),
    mavlink2.MAVLINK_MSG_ID_MISSION_ACK: lambda m, s, c: MissionAck(s, c, m.type, m.mission_type),
}


def _foreign(raw: bytes, msg_id: int) -> Message:
    """A checked frame of a ``mavwire.foreign`` id -> AutopilotEvent (EVENT) or OtherMessage."""
    sysid, compid = raw[5], raw[6]
    if msg_id == EVENT_ID:
        f = decode_event_payload(raw[HEADER_LEN_V2:HEADER_LEN_V2 + raw[1]])
        return AutopilotEvent(sysid, compid, f.event_id, f.time_boot_ms, f.sequence, f.log_levels & 0x0F,
                              f.arguments)
    return OtherMessage(sysid, compid, msg_id, FOREIGN_MESSAGES[msg_id][2])


class MavlinkCodec:
    """Bytes <-> typed messages for one ground endpoint (our system and component id).

    Pure: no I/O and no clock. Stateful only in the outgoing sequence number and the
    ``counters`` of what ``decode`` skipped.
    """

    def __init__(self, src_system: int = 255, src_component: int = MAV_COMP_ID_MISSIONPLANNER) -> None:
        if not 1 <= src_system <= 255 or not 0 <= src_component <= 255:
            raise ValueError(f"bad source ids system={src_system} component={src_component}")
        self._mav = mavlink2.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        self._mav.robust_parsing = True
        self.src_system = src_system
        self.src_component = src_component
        self.counters: Counter[str] = Counter()
        self.unknown_ids: Counter[int] = Counter()
        """Valid frames of ids outside pymavlink's dialect (``mavwire.foreign``), per id."""
        self._fast_decoders = _FAST_SIZES if fastpaths.ENABLED else {}
        """msg_id -> (payload size, CRC_EXTRA, decoder) taken without pymavlink ({}: pymavlink only)."""

    # ----------------------------------------------------------------- decoding
    def decode(self, datagram: bytes) -> list[Message]:
        """Typed messages of every valid MAVLink 2 frame in ``datagram``; never raises."""
        return [frame.message for frame in self.decode_frames(datagram)]

    def decode_frames(self, datagram: bytes) -> list[Frame]:
        """Like :meth:`decode`, keeping each frame's exact bytes (for the .tlog)."""
        data = bytes(datagram)
        n = len(data)
        # Fast path: the datagram is exactly one valid frame of a hot message (a vehicle sends one
        # frame per datagram). Anything else, or any doubt, takes the scan, which counts it.
        if n >= MIN_FRAME_LEN_V2 and data[0] == STX_V2:
            plen, incompat = data[1], data[2]
            end = HEADER_LEN_V2 + plen
            if (n == end + CHECKSUM_LEN or (incompat == IFLAG_SIGNED and n == end + CHECKSUM_LEN + SIGNATURE_LEN)) \
                    and incompat <= IFLAG_SIGNED:
                msg_id = data[7] | data[8] << 8 | data[9] << 16
                fast = self._fast_decoders.get(msg_id)
                if fast is not None and plen <= fast[0] \
                        and x25crc(data[1:end] + fast[1]) == data[end] | data[end + 1] << 8:
                    try:
                        message = fast[2](data, plen)
                    except Exception:  # noqa: BLE001 - let the scan (pymavlink) decide and count
                        pass
                    else:
                        self.counters["frames"] += 1
                        return [Frame(data, msg_id, message)]
        frames, _ = self._scan(data, keep_tail=False)
        return frames

    def _scan(self, data: bytes, keep_tail: bool) -> tuple[list[Frame], bytes]:
        """Frames of ``data``; with ``keep_tail`` an incomplete trailing frame is returned, not
        counted, so a byte stream can complete it with the next chunk."""
        return scan_frames(data, self._build, self.counters, keep_tail)

    def _build(self, raw: bytes) -> Frame | str:
        """A typed frame from checked bytes, or the reason it failed."""
        msg_id = raw[7] | raw[8] << 8 | raw[9] << 16
        fast = self._fast_decoders.get(msg_id)
        if fast is not None:
            try:
                return Frame(raw, msg_id, fast[2](raw, raw[1]))
            except Exception:  # noqa: BLE001 - pymavlink below decides
                pass
        if msg_id in FOREIGN_MESSAGES:
            self.unknown_ids[msg_id] += 1
            return Frame(raw, msg_id, _foreign(raw, msg_id))
        try:
            m = self._mav.decode(bytearray(raw))
            header = m.get_header()
            convert = _CONVERTERS.get(header.msgId)
            if convert is None:
                message: Message = OtherMessage(
                    header.srcSystem, header.srcComponent, header.msgId, m.get_type()
                )
            else:
                message = convert(m, header.srcSystem, header.srcComponent)
        except Exception:  # noqa: BLE001 - decode never raises: any failure is a counted bad frame
            return "decode_error"
        return Frame(raw, header.msgId, message)

    # ----------------------------------------------------------------- encoding
    def _pack(self, msg: Any) -> bytes:
        data = bytes(msg.pack(self._mav))
        self._mav.seq = (self._mav.seq + 1) % 256  # pymavlink advances seq only in send()
        self.counters["encoded"] += 1
        return data

    def _frame(self, msg_type: Any, *wire_fields: Any) -> bytes:
        """Like :meth:`_pack` without a pymavlink message object (fields in wire order)."""
        if not fastpaths.ENABLED:  # the reference: pymavlink's message object
            return self._pack(msg_type(**dict(zip(msg_type.ordered_fieldnames, wire_fields))))
        mav = self._mav
        data = encode_frame(mav, msg_type, *wire_fields)
        mav.seq = (mav.seq + 1) % 256
        self.counters["encoded"] += 1
        return data

    def encode_heartbeat(self) -> bytes:
        """GCS HEARTBEAT (type GCS 6, autopilot INVALID 8), to send at 1 Hz."""
        return self._frame(_HEARTBEAT, 0, MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, MAV_STATE_ACTIVE, 3)

    def encode_velocity_setpoint(
        self, target_system: int, vel_ned_m_s: ArrayLike, time_boot_ms: int,
        target_component: int = MAV_COMP_ID_AUTOPILOT1,
    ) -> bytes:
        """SET_POSITION_TARGET_LOCAL_NED (84), MAV_FRAME_LOCAL_NED, velocity only (0x0DC7).

        vel_ned_m_s : (3,) float (north, east, down) m/s. ``time_boot_ms``: our time.
        """
        vel = _vector3(vel_ned_m_s, "vel_ned_m_s")
        return self._frame(_SET_POSITION_TARGET_LOCAL_NED,
                           _u32(time_boot_ms), 0.0, 0.0, 0.0, vel[0], vel[1], vel[2], 0.0, 0.0, 0.0, 0.0, 0.0,
                           TYPE_MASK_VELOCITY_ONLY, target_system, target_component, MAV_FRAME_LOCAL_NED)

    def encode_position_velocity_setpoint(
        self, target_system: int, pos_ned_m: ArrayLike, vel_ned_m_s: ArrayLike, time_boot_ms: int,
        target_component: int = MAV_COMP_ID_AUTOPILOT1,
    ) -> bytes:
        """SET_POSITION_TARGET_LOCAL_NED with position and velocity (0x0DC0).

        For altitude hold: ArduPilot needs all three position axes when any is used, so the
        caller passes a full position (e.g. the current horizontal position, down = -altitude)
        in the vehicle's LOCAL_NED frame, plus the velocity feed-forward. Both (3,) float.
        """
        pos = _vector3(pos_ned_m, "pos_ned_m")
        vel = _vector3(vel_ned_m_s, "vel_ned_m_s")
        return self._pack(self._mav.set_position_target_local_ned_encode(
            _u32(time_boot_ms), target_system, target_component, MAV_FRAME_LOCAL_NED,
            TYPE_MASK_POSITION_VELOCITY, pos[0], pos[1], pos[2], vel[0], vel[1], vel[2],
            0.0, 0.0, 0.0, 0.0, 0.0,
        ))

    def encode_command_long(
        self, target_system: int, command: int, params: Sequence[float] = (),
        confirmation: int = 0, target_component: int = MAV_COMP_ID_AUTOPILOT1,
    ) -> bytes:
        """COMMAND_LONG (76); ``params`` up to 7 floats, the rest zero."""
        p = _params7(params)
        return self._frame(_COMMAND_LONG, *p, command, target_system, target_component, confirmation & 0xFF)

    def encode_set_message_interval(
        self, target_system: int, msg_id: int, rate_hz: float, confirmation: int = 0,
        target_component: int = MAV_COMP_ID_AUTOPILOT1,
    ) -> bytes:
        """MAV_CMD_SET_MESSAGE_INTERVAL (511) as COMMAND_LONG; ``rate_hz <= 0`` disables."""
        return self.encode_command_long(
            target_system, MAV_CMD_SET_MESSAGE_INTERVAL, set_message_interval_params(msg_id, rate_hz),
            confirmation, target_component,
        )

    def encode_request_data_stream(
        self, target_system: int, stream_id: int, rate_hz: float, start: bool = True,
        target_component: int = MAV_COMP_ID_AUTOPILOT1,
    ) -> bytes:
        """REQUEST_DATA_STREAM (66), the legacy stream request (no acknowledgement)."""
        rate = int(max(0, min(0xFFFF, round(rate_hz))))
        return self._pack(self._mav.request_data_stream_encode(
            target_system, target_component, stream_id, rate, 1 if start else 0
        ))

    def encode_set_mode(self, target_system: int, custom_mode: int, base_mode: int = 1) -> bytes:
        """SET_MODE (11) message: no acknowledgement; verify by HEARTBEAT.custom_mode."""
        return self._pack(self._mav.set_mode_encode(target_system, base_mode, _u32(custom_mode)))


    def encode_param_request_read(self, target_system: int, name: str,
                                  target_component: int = MAV_COMP_ID_AUTOPILOT1) -> bytes:
        """PARAM_REQUEST_READ (20) by name (param_index -1); the vehicle answers PARAM_VALUE."""
        return self._pack(self._mav.param_request_read_encode(target_system, target_component,
                                                              name.encode("ascii"), -1))

    def encode_param_set(self, target_system: int, name: str, wire_value: float, param_type: int,
                         target_component: int = MAV_COMP_ID_AUTOPILOT1) -> bytes:
        """PARAM_SET (23); ``wire_value`` already in the firmware's encoding (``gcs.mavlink.params``)."""
        return self._pack(self._mav.param_set_encode(target_system, target_component, name.encode("ascii"),
                                                     float(wire_value), param_type))

    def encode_mission_count(self, target_system: int, count: int, mission_type: int,
                             target_component: int = MAV_COMP_ID_AUTOPILOT1) -> bytes:
        """MISSION_COUNT (44): starts an upload of ``count`` items of plan ``mission_type``."""
        return self._pack(self._mav.mission_count_encode(target_system, target_component, count, mission_type))

    def encode_mission_item_int(
        self, target_system: int, seq: int, frame: int, command: int, params4: Sequence[float],
        x: int, y: int, z: float, mission_type: int, target_component: int = MAV_COMP_ID_AUTOPILOT1,
    ) -> bytes:
        """MISSION_ITEM_INT (73): ``x``, ``y`` int degE7 in global frames, ``z`` metres."""
        p = [float(v) for v in params4] + [0.0] * (4 - len(params4))
        return self._pack(self._mav.mission_item_int_encode(
            target_system, target_component, seq, frame, command, 0, 1, p[0], p[1], p[2], p[3],
            int(x), int(y), float(z), mission_type))


class MavlinkStreamDecoder:
    """Decoder for byte streams (TCP, serial) where frames may be split across reads.

    Keeps an incomplete trailing frame (at most one frame, < 280 bytes) until the next chunk;
    everything else is decoded and counted exactly as :meth:`MavlinkCodec.decode_frames` does.
    """

    def __init__(self, codec: MavlinkCodec) -> None:
        self.codec = codec
        self._tail = b""

    def feed(self, chunk: bytes) -> list[Frame]:
        """Frames completed by ``chunk``."""
        frames, self._tail = self.codec._scan(self._tail + bytes(chunk), keep_tail=True)
        return frames

    @property
    def pending_bytes(self) -> int:
        return len(self._tail)


def set_message_interval_params(msg_id: int, rate_hz: float) -> Params7:
    """MAV_CMD_SET_MESSAGE_INTERVAL params: p1 message id, p2 interval us (-1 disables)."""
    interval_us = 1e6 / rate_hz if rate_hz > 0 else -1.0
    return (float(msg_id), float(interval_us), 0.0, 0.0, 0.0, 0.0, 0.0)


def _params7(params: Sequence[float]) -> Params7:
    values = [float(p) for p in params]
    if len(values) > 7:
        raise ValueError(f"COMMAND_LONG takes at most 7 params, got {len(values)}")
    values += [0.0] * (7 - len(values))
    return (values[0], values[1], values[2], values[3], values[4], values[5], values[6])


def _vector3(value: ArrayLike, name: str) -> tuple[float, float, float]:
    if isinstance(value, tuple) and len(value) == 3:
        x, y, z = value
        if type(x) is float and type(y) is float and type(z) is float and _finite(x) and _finite(y) and _finite(z):
            return x, y, z
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite (3,) vector, got {arr!r}")
    return float(arr[0]), float(arr[1]), float(arr[2])


def _finite(x: float) -> bool:
    return x - x == 0.0  # False for inf and NaN


def _u32(value: int) -> int:
    return int(value) & 0xFFFFFFFF
