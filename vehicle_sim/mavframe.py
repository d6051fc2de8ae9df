"""Fast MAVLink 2 frame building for the simulator's outgoing traffic (byte-identical to pymavlink).

pymavlink builds a message object per frame (~6 us); a fleet simulated for hours sends millions of
frames, so `FrameEncoder.encode(msg_class, *fields)` packs the payload with the message's own
`struct.Struct`, trims trailing zeros as MAVLink 2 requires and appends the X.25 CRC with the
message's CRC_EXTRA. Fields are passed in declaration order (as pymavlink's `*_encode` takes them),
arrays as sequences, char fields as bytes or str. The dialect is fixed here: pymavlink's MAVLink 2
`ardupilotmega` (a superset of `common`).
"""

from __future__ import annotations

import struct
from typing import Any, Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

__all__ = ["mavlink", "FrameEncoder", "new_parser"]

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_crc_fn: Callable[[bytes], int]

try:  # pymavlink's own fast path (fastcrc is a pymavlink dependency)
    import fastcrc as _fastcrc

    _mcrf4xx = _fastcrc.crc16.mcrf4xx

    def _crc_fn(data: bytes) -> int:
        return _mcrf4xx(data)
except ImportError:  # pragma: no cover - fallback to pymavlink's implementation
    def _crc_fn(data: bytes) -> int:
        return mavlink.x25crc(data).crc


class _Plan:
    __slots__ = ("msg_id", "crc_extra", "packer", "order", "arrays", "chars")

    def __init__(self, cls: Any) -> None:
        self.msg_id: int = cls.id
        self.crc_extra: int = cls.crc_extra
        self.packer: struct.Struct = cls.unpacker
        names = list(cls.fieldnames)
        wire = list(cls.ordered_fieldnames)
        self.order = tuple(names.index(n) for n in wire)
        lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
        types = dict(zip(cls.fieldnames, cls.fieldtypes))
        self.chars = tuple(types[n] == "char" for n in wire)
        self.arrays = tuple(lengths[n] > 0 and types[n] != "char" for n in wire)


class FrameEncoder:
    """Builds MAVLink 2 frames from one (system, component), with its own sequence counter."""

    def __init__(self, system_id: int, component_id: int) -> None:
        self.system_id = system_id
        self.component_id = component_id
        self.seq = 0
        self._plans: dict[Any, _Plan] = {}

    def encode(self, cls: Any, *fields: Any) -> bytes:
        """One frame of message class cls (e.g. mavlink.MAVLink_heartbeat_message)."""
        plan = self._plans.get(cls)
        if plan is None:
            plan = self._plans[cls] = _Plan(cls)
        values: list[Any] = []
        for wire_pos, idx in enumerate(plan.order):
            v = fields[idx]
            if plan.arrays[wire_pos]:
                values.extend(v)
            elif plan.chars[wire_pos] and isinstance(v, str):
                values.append(v.encode("utf-8"))
            else:
                values.append(v)
        payload = plan.packer.pack(*values)
        n = len(payload)
        while n > 1 and payload[n - 1] == 0:
            n -= 1
        msg_id = plan.msg_id
        header = _HEADER.pack(0xFD, n, 0, 0, self.seq, self.system_id, self.component_id,
                              msg_id & 0xFFFF, msg_id >> 16)
        self.seq = (self.seq + 1) & 0xFF
        body = header[1:] + payload[:n]
        crc = _crc_fn(body + bytes((plan.crc_extra,)))
        return header[:1] + body + _CRC.pack(crc)


def new_parser(system_id: int = 0, component_id: int = 0) -> Any:
    """A pymavlink MAVLink 2 parser/encoder object (no file), robust to garbage bytes."""
    mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    mav.robust_parsing = True
    return mav
