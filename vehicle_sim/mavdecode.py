"""Fast decoding of the few uplink messages that dominate a simulated vehicle's input.

A ground station flying a fleet sends mostly SET_POSITION_TARGET_LOCAL_NED (10 Hz per vehicle),
some COMMAND_LONG and HEARTBEAT; pymavlink's parser costs ~20 us per frame, this ~3 us.
`decode_single(datagram)` returns a message when the datagram is exactly one unsigned MAVLink 1 or
2 frame of a `FAST_MESSAGE_IDS` message with a valid CRC (CRC_EXTRA included; a MAVLink 2 payload
truncated of trailing zeros is zero-padded back), else None: the caller then hands the datagram to
pymavlink, which stays the reference for everything else (other messages, signed frames, bad CRCs,
several frames or garbage in one datagram). The message has the field attributes and the
`get_type`/`get_msgId`/`get_srcSystem`/`get_srcComponent`/`get_seq`/`get_msgbuf` methods of
pymavlink's, with the same values. Frame layout, CRC and CRC_EXTRA are `mavwire`'s.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

from mavwire import (
    CHECKSUM_LEN,
    CRC_EXTRA_BYTE,
    HEADER_LEN_V1,
    HEADER_LEN_V2,
    MIN_FRAME_LEN_V1,
    MIN_FRAME_LEN_V2,
    OFS_V1_SEQ,
    OFS_V1_SYSID,
    OFS_V2_SEQ,
    OFS_V2_SYSID,
    STX_V1,
    STX_V2,
    x25crc,
)
from vehicle_sim.mavframe import mavlink

__all__ = ["FAST_MESSAGE_IDS", "FastMessage", "decode_single"]

M = mavlink
FAST_MESSAGE_IDS: tuple[int, ...] = (
    M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_COMMAND_LONG,
    M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
)
_CRC = struct.Struct("<H")


class FastMessage:
    """Base of the decoded message classes (one per message type, fields as slots)."""

    __slots__ = ("_src_system", "_src_component", "_seq", "_msgbuf")
    _src_system: int
    _src_component: int
    _seq: int
    _msgbuf: bytes
    _type: str = ""
    _msg_id: int = -1

    def get_type(self) -> str:
        return self._type

    def get_msgId(self) -> int:  # noqa: N802 - pymavlink's name
        return self._msg_id

    def get_srcSystem(self) -> int:  # noqa: N802
        return self._src_system

    def get_srcComponent(self) -> int:  # noqa: N802
        return self._src_component

    def get_seq(self) -> int:
        return self._seq

    def get_msgbuf(self) -> bytes:
        return self._msgbuf

    def to_dict(self) -> dict[str, Any]:
        """Fields by name (declaration order), plus mavpackettype as in pymavlink."""
        return {"mavpackettype": self._type, **{n: getattr(self, n) for n in self.__slots__}}

    def __repr__(self) -> str:
        return f"{self._type} {self.to_dict()}"


class _Plan:
    """Per message type: payload size, CRC_EXTRA, and a generated payload -> message builder."""

    __slots__ = ("size", "crc_extra", "build")

    def __init__(self, cls: Any) -> None:
        lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
        types = dict(zip(cls.fieldnames, cls.fieldtypes))
        if any(lengths[n] for n in cls.fieldnames) or "char" in types.values():
            raise ValueError(f"{cls.msgname}: arrays and strings are left to pymavlink")
        self.size: int = cls.unpacker.size
        self.crc_extra = CRC_EXTRA_BYTE[cls.id]
        names = tuple(cls.fieldnames)
        msg_cls = type(f"Fast_{cls.msgname}", (FastMessage,),
                       {"__slots__": names, "_type": cls.msgname, "_msg_id": cls.id})
        wire = list(cls.ordered_fieldnames)
        body = "".join(f"    m.{n} = t[{wire.index(n)}]\n" for n in names)
        src = ("def build(payload, src_system, src_component, seq, msgbuf):\n"
               "    t = _unpack(payload)\n    m = _new(_cls)\n"
               "    m._src_system = src_system\n    m._src_component = src_component\n"
               "    m._seq = seq\n    m._msgbuf = msgbuf\n" + body + "    return m\n")
        namespace: dict[str, Any] = {"_unpack": cls.unpacker.unpack, "_new": object.__new__, "_cls": msg_cls}
        exec(src, namespace)  # noqa: S102
        self.build: Callable[[bytes, int, int, int, bytes], FastMessage] = namespace["build"]


_PLANS: dict[int, _Plan] = {mid: _Plan(M.mavlink_map[mid]) for mid in FAST_MESSAGE_IDS}


def decode_single(datagram: bytes) -> FastMessage | None:
    """The message if datagram is one valid unsigned frame of a fast message type, else None."""
    n = len(datagram)
    if n < MIN_FRAME_LEN_V1:
        return None
    magic = datagram[0]
    if magic == STX_V2:
        if n < MIN_FRAME_LEN_V2 or datagram[2] != 0 or n != MIN_FRAME_LEN_V2 + datagram[1]:
            return None  # short, signed / unknown incompat flags, or not exactly one frame
        plan = _PLANS.get(datagram[7] | (datagram[8] << 8) | (datagram[9] << 16))
        start, src, seq = HEADER_LEN_V2, OFS_V2_SYSID, OFS_V2_SEQ
    elif magic == STX_V1:
        if n != MIN_FRAME_LEN_V1 + datagram[1]:
            return None
        plan = _PLANS.get(datagram[5])
        start, src, seq = HEADER_LEN_V1, OFS_V1_SYSID, OFS_V1_SEQ
    else:
        return None
    if plan is None:
        return None
    frame = bytes(datagram)
    end = n - CHECKSUM_LEN
    payload = frame[start:end]
    if len(payload) > plan.size:
        return None  # longer than the message: pymavlink's call
    if x25crc(frame[1:end] + plan.crc_extra) != _CRC.unpack_from(frame, end)[0]:
        return None
    if len(payload) < plan.size:
        payload += bytes(plan.size - len(payload))
    return plan.build(payload, frame[src], frame[src + 1], frame[seq], frame)
