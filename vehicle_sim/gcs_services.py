"""What a ground station asks of a vehicle at connect, beside the streams and the plans: the
handlers the vehicle's dispatch tables take in (`COMMANDS`, `AFTER_ACK`, `MESSAGES`).

- REQUEST_PROTOCOL_VERSION -> PROTOCOL_VERSION (300; pymavlink's dialect lacks it, encoded from
  ``mavwire.foreign``): version 200, min 100, max 200, hashes zero; sent before the ack, as PX4 does.
- GET_MESSAGE_INTERVAL (p1 message id) -> MESSAGE_INTERVAL before the ack, with the rate of the
  link that asked (rates are per peer): interval_us > 0 streaming, -1 a streamable message not
  streamed, 0 one that cannot be streamed.
- DO_SET_HOME: p1 = 1 the current position, else p5 lat, p6 lon (deg), p7 alt (m; AMSL, above the
  reported home in a RELATIVE_ALT frame); lat/lon out of range or both 0 DENIED. HOME_POSITION follows
  the ack. The reported home (HOME_POSITION, ArduCopter's mission item 0) and the point RTL returns
  to and lands at move (both firmwares return to their home); the fences, the relative altitudes
  and the ground crew's pad stay on the boot origin. PX4 also moves its home by itself
  (`px4_commander`: where it arms, through `set_home_at`) unless a DO_SET_HOME at coordinates
  pinned it.
- PREFLIGHT_REBOOT_SHUTDOWN p1 = 1: reboot, landed and disarmed only, after the ack.
- TIMESYNC: a request (tc1 0) is answered with the time since boot (ns) and its ts1.
- FILE_TRANSFER_PROTOCOL (MAVFTP, 110): no file system, every request NAKed at once so that a client
  falls back (MAVProxy's `param fetch` to PARAM_REQUEST_LIST): a request naming a path FileNotFound,
  one on a session InvalidSession, ResetSessions ACKed (there are none), anything else
  UnknownCommand. The reply has the request's seq + 1, its session and req_opcode (MAVFTP spec).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import Any, Protocol

from mavwire import foreign
from vehicle_sim.autopilot.machine import Autopilot
from vehicle_sim.autopilot.mission_protocol import MissionProtocol
from vehicle_sim.autopilot.personality import ACCEPTED, DENIED, UNSUPPORTED
from vehicle_sim.geo import latlon_to_ned, ned_to_latlon
from vehicle_sim.mavframe import FrameEncoder, mavlink
from vehicle_sim.params import VehicleParams
from vehicle_sim.physics.dynamics import DynState
from vehicle_sim.protocol import STREAMABLE_MESSAGES
from vehicle_sim.telemetry import Telemetry

__all__ = ["AFTER_ACK", "COMMANDS", "FTP_ERRORS", "MESSAGES", "PROTOCOL_VERSION_ID", "ServedVehicle"]

M = mavlink
_US = 1_000_000
PROTOCOL_VERSION_ID = 300
_PROTOCOL_VERSION = struct.pack("<HHH8s8s", 200, 100, 200, bytes(8), bytes(8))

# MAVFTP (mavlink.io/en/services/ftp.html): payload header, opcodes, error codes.
_FTP_HEADER = struct.Struct("<HBBBBBxI")  # seq, session, opcode, size, req_opcode, burst_complete, offset
_FTP_ACK, _FTP_NAK = 128, 129
_ERR_INVALID_SESSION, _ERR_UNKNOWN_COMMAND, _ERR_FILE_NOT_FOUND = 4, 7, 10
_TERMINATE, _RESET_SESSIONS = 1, 2
_PATH_OPCODES = frozenset({3, 4, 6, 8, 9, 10, 11, 12, 13, 14})  # list, open RO, create, remove, ..., CRC32
_SESSION_OPCODES = frozenset({_TERMINATE, 5, 7, 15})               # terminate, read, write, burst read
FTP_ERRORS = {**{op: _ERR_FILE_NOT_FOUND for op in _PATH_OPCODES},
              **{op: _ERR_INVALID_SESSION for op in _SESSION_OPCODES}}
"""Request opcode -> the MAVFTP error of its NAK (others: UnknownCommand; ResetSessions is ACKed)."""
_RELATIVE_FRAMES = frozenset({M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})


class ServedVehicle(Protocol):
    """What these handlers see of a vehicle (`SimVehicle`)."""

    @property
    def params(self) -> VehicleParams: ...

    @property
    def autopilot(self) -> Autopilot: ...

    @property
    def state(self) -> DynState: ...

    @property
    def encoder(self) -> FrameEncoder: ...

    @property
    def telemetry(self) -> Telemetry: ...

    @property
    def missions(self) -> MissionProtocol: ...

    @property
    def time_s(self) -> float: ...

    def stream_rates_hz(self, link: int | None = None) -> dict[int, float]: ...

    def reply(self, frame: bytes) -> None: ...

    def reboot(self, now_s: float) -> None: ...


CommandHandler = Callable[[ServedVehicle, tuple[float, ...], int, float], int]
AfterAck = Callable[[ServedVehicle, tuple[float, ...], int], None]
MessageHandler = Callable[[ServedVehicle, Any, float], None]


def handle_request_protocol_version(v: ServedVehicle, p: tuple[float, ...], frame: int, now_s: float) -> int:
    v.reply(v.encoder.encode_payload(PROTOCOL_VERSION_ID, _PROTOCOL_VERSION,
                                     foreign.FOREIGN_CRC_EXTRA_BYTE[PROTOCOL_VERSION_ID]))
    return ACCEPTED


def handle_get_message_interval(v: ServedVehicle, p: tuple[float, ...], frame: int, now_s: float) -> int:
    msg_id = int(p[0])
    rate_hz = v.stream_rates_hz().get(msg_id, 0.0)
    interval_us = round(_US / rate_hz) if rate_hz > 0.0 else (-1 if msg_id in STREAMABLE_MESSAGES else 0)
    v.reply(v.encoder.encode(M.MAVLink_message_interval_message, msg_id, interval_us))
    return ACCEPTED


def set_home_at(v: ServedVehicle, pos_ned_m: tuple[float, float, float]) -> None:
    """The reported home and the point RTL returns to, at a local NED position (of the boot origin)."""
    vp = v.params
    lat, lon = ned_to_latlon(vp.home_lat_deg, vp.home_lon_deg, pos_ned_m[0], pos_ned_m[1],
                             math.cos(math.radians(vp.home_lat_deg)))
    _set_home(v, lat, lon, vp.home_alt_m - pos_ned_m[2])


def _set_home(v: ServedVehicle, lat_deg: float, lon_deg: float, alt_m: float) -> None:
    """The reported home and the point RTL returns to, at (lat, lon, AMSL altitude)."""
    v.missions.set_home(round(lat_deg * 1e7), round(lon_deg * 1e7), alt_m)
    vp = v.params
    v.autopilot.home_ned_m = latlon_to_ned(vp.home_lat_deg, vp.home_lon_deg, lat_deg, lon_deg)


def handle_do_set_home(v: ServedVehicle, p: tuple[float, ...], frame: int, now_s: float) -> int:
    px4 = v.autopilot.px4
    if int(p[0]) == 1:
        if px4 is not None:
            px4.manual_home = False  # commander's setHomePosition(force): automatic again
        pos = v.state.pos_ned_m
        set_home_at(v, (pos[0], pos[1], pos[2]))
        return ACCEPTED
    lat, lon, alt_m = p[4], p[5], p[6]
    if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt_m)) \
            or abs(lat) > 90.0 or abs(lon) > 180.0 or (lat == 0.0 and lon == 0.0):
        return DENIED
    if frame in _RELATIVE_FRAMES:
        alt_m += v.missions.home.z
    if px4 is not None:
        px4.manual_home = True  # HomePosition::setManually: no home on arming or takeoff any more
    _set_home(v, lat, lon, alt_m)
    return ACCEPTED


def _send_home(v: ServedVehicle, p: tuple[float, ...], t_us: int) -> None:
    v.reply(v.telemetry.build(M.MAVLINK_MSG_ID_HOME_POSITION, v, t_us))  # type: ignore[arg-type]


def handle_reboot(v: ServedVehicle, p: tuple[float, ...], frame: int, now_s: float) -> int:
    """PREFLIGHT_REBOOT_SHUTDOWN p1 = 1 reboots the autopilot, landed and disarmed only."""
    if int(p[0]) != 1:
        return UNSUPPORTED
    ap = v.autopilot
    return ACCEPTED if ap.landed and not ap.armed else DENIED


def _reboot_after_ack(v: ServedVehicle, p: tuple[float, ...], t_us: int) -> None:
    v.reboot(v.time_s)


def handle_timesync(v: ServedVehicle, msg: Any, now_s: float) -> None:
    if msg.tc1 == 0:  # a request: answer with our time since boot (ns) and echo theirs
        t_us = round(now_s * _US)  # now_s is the vehicle's time grid in seconds: exact in us
        v.reply(v.encoder.encode(M.MAVLink_timesync_message, max(1, (t_us - v.telemetry.boot_us) * 1000), msg.ts1))


def handle_file_transfer_protocol(v: ServedVehicle, msg: Any, now_s: float) -> None:
    """A MAVFTP request -> its NAK (or ResetSessions' ACK); see the module docstring."""
    payload = bytes(msg.payload).ljust(_FTP_HEADER.size, b"\x00")
    seq, session, opcode, _size, _req, _burst, _offset = _FTP_HEADER.unpack_from(payload)
    if opcode in (_FTP_ACK, _FTP_NAK):
        return  # a reply, not a request
    if opcode == _RESET_SESSIONS:
        reply_op, data = _FTP_ACK, b""
    else:
        reply_op, data = _FTP_NAK, bytes((FTP_ERRORS.get(opcode, _ERR_UNKNOWN_COMMAND),))
    body = _FTP_HEADER.pack((seq + 1) & 0xFFFF, session, reply_op, len(data), opcode, 0, 0) + data
    v.reply(v.encoder.encode(M.MAVLink_file_transfer_protocol_message, 0, msg.get_srcSystem(),
                             msg.get_srcComponent(), list(body.ljust(251, b"\x00"))))


COMMANDS: dict[int, CommandHandler] = {
    M.MAV_CMD_REQUEST_PROTOCOL_VERSION: handle_request_protocol_version,
    M.MAV_CMD_GET_MESSAGE_INTERVAL: handle_get_message_interval,
    M.MAV_CMD_DO_SET_HOME: handle_do_set_home,
    M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: handle_reboot,
}
"""MAV_CMD -> handler(vehicle, p1..p7, frame, now_s) -> MAV_RESULT."""
AFTER_ACK: dict[int, AfterAck] = {
    M.MAV_CMD_DO_SET_HOME: _send_home,
    M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: _reboot_after_ack,
}
"""MAV_CMD -> what follows an ACCEPTED ack: handler(vehicle, p1..p7, t_us)."""
MESSAGES: dict[int, MessageHandler] = {
    M.MAVLINK_MSG_ID_TIMESYNC: handle_timesync,
    M.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL: handle_file_transfer_protocol,
}
"""Message id -> handler(vehicle, msg, now_s)."""
