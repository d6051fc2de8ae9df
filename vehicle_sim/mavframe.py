"""Fast MAVLink 2 frame building for the simulator's outgoing traffic (byte-identical to pymavlink).

pymavlink builds a message object per frame (~6 us); a fleet simulated for hours sends millions of
frames, so `FrameEncoder.encode(msg_class, *fields)` packs the payload with the message's own
`struct.Struct`, trims trailing zeros as MAVLink 2 requires and appends the X.25 CRC with the
message's CRC_EXTRA. Fields are passed in declaration order (as pymavlink's `*_encode` takes them),
arrays as sequences, char fields as bytes or str. A fast path: with `vehicle_sim.fastpaths` off,
pymavlink's message object packs the frame. The dialect is fixed here: pymavlink's MAVLink 2
`ardupilotmega` (a superset of `common`).
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavwire import CRC_EXTRA_BYTE, STX_V2, x25crc
from vehicle_sim import fastpaths

__all__ = ["mavlink", "FrameEncoder", "new_parser", "crc16"]

_CRC = struct.Struct("<H")
_HEAD = struct.Struct("<BxxB")  # len, incompat 0, compat 0, seq
_STX = bytes((STX_V2,))

crc16 = x25crc  # mavwire's X.25 (MCRF4XX) CRC of MAVLink frames: crc16(header[1:] + payload + crc_extra)


def _as_bytes(v: Any) -> bytes:
    return v.encode("utf-8") if isinstance(v, str) else v


class _Plan:
    """Per message type: a generated function packing declaration-order fields into the payload."""

    __slots__ = ("msg_id", "crc_extra", "pack_fields", "id_bytes")

    def __init__(self, cls: Any) -> None:
        self.msg_id: int = cls.id
        self.crc_extra = CRC_EXTRA_BYTE[cls.id]
        names = list(cls.fieldnames)
        lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
        types = dict(zip(cls.fieldnames, cls.fieldtypes))
        args = []
        for name in cls.ordered_fieldnames:
            i = names.index(name)
            if types[name] == "char":
                args.append(f"_b(f[{i}])")
            elif lengths[name] > 0:
                args.append(f"*f[{i}]")
            else:
                args.append(f"f[{i}]")
        namespace: dict[str, Any] = {"_pack": cls.unpacker.pack, "_b": _as_bytes}
        exec(f"def pack_fields(f):\n    return _pack({', '.join(args)})\n", namespace)  # noqa: S102
        self.pack_fields: Callable[[tuple[Any, ...]], bytes] = namespace["pack_fields"]
        self.id_bytes = struct.pack("<I", cls.id)[:3]


_PLANS: dict[Any, _Plan] = {}


class FrameEncoder:
    """Builds MAVLink 2 frames from one (system, component), with its own sequence counter."""

    def __init__(self, system_id: int, component_id: int) -> None:
        self.system_id = system_id
        self.component_id = component_id
        self.seq = 0
        self._tails: dict[Any, tuple[Callable[[tuple[Any, ...]], bytes], bytes, bytes]] = {}
        self._reference: Any = None  # pymavlink's encoder, once fast paths are off

    def encode(self, cls: Any, *fields: Any) -> bytes:
        """One frame of message class cls (e.g. mavlink.MAVLink_heartbeat_message)."""
        if not fastpaths.ENABLED:
            return self._encode_reference(cls, fields)
        entry = self._tails.get(cls)
        if entry is None:
            entry = self._tail(cls)
        pack_fields, tail, crc_extra = entry
        payload = pack_fields(fields).rstrip(b"\x00") or b"\x00"
        seq = self.seq
        self.seq = (seq + 1) & 0xFF
        body = _HEAD.pack(len(payload), seq) + tail + payload
        return _STX + body + _CRC.pack(x25crc(body + crc_extra))

    def encode_payload(self, msg_id: int, payload: bytes, crc_extra: bytes) -> bytes:
        """One frame of a message pymavlink's dialect lacks (``mavwire.foreign``): its full
        payload, trimmed of trailing zeros here, and its CRC_EXTRA byte."""
        payload = payload.rstrip(b"\x00") or b"\x00"
        seq = self.seq
        self.seq = (seq + 1) & 0xFF
        body = (_HEAD.pack(len(payload), seq) + bytes((self.system_id, self.component_id))
                + struct.pack("<I", msg_id)[:3] + payload)
        return _STX + body + _CRC.pack(x25crc(body + crc_extra))

    def _encode_reference(self, cls: Any, fields: tuple[Any, ...]) -> bytes:
        """``encode`` by pymavlink's message object and ``pack`` (the reference; fast paths off)."""
        mav = self._reference
        if mav is None:
            mav = self._reference = new_parser()
        mav.srcSystem, mav.srcComponent, mav.seq = self.system_id, self.component_id, self.seq
        self.seq = (self.seq + 1) & 0xFF
        return bytes(cls(*(_as_bytes(f) if isinstance(f, str) else f for f in fields)).pack(mav))

    def _tail(self, cls: Any) -> tuple[Callable[[tuple[Any, ...]], bytes], bytes, bytes]:
        """(payload packer, system/component/message-id header bytes, CRC_EXTRA) of cls, cached."""
        plan = _PLANS.get(cls)
        if plan is None:
            plan = _PLANS[cls] = _Plan(cls)
        entry = self._tails[cls] = (plan.pack_fields, bytes((self.system_id, self.component_id)) + plan.id_bytes,
                                    plan.crc_extra)
        return entry


def new_parser(system_id: int = 0, component_id: int = 0) -> Any:
    """A pymavlink MAVLink 2 parser/encoder object (no file), robust to garbage bytes."""
    mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    mav.robust_parsing = True
    return mav
