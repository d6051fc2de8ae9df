"""Wire facts of messages the firmwares send that pymavlink 2.4.50's ``ardupilotmega`` dialect
lacks (PX4 v1.14 streams them unasked; PROTOCOL_VERSION answers REQUEST_PROTOCOL_VERSION), and the
byte form of the one the ground side reads.

``FOREIGN_MESSAGES``: msg_id -> (CRC_EXTRA, payload length, name), from the definitions in
mavlink/mavlink's ``common.xml`` / ``development.xml`` (checked by the tests against pymavlink's
own generator run on those field lists, and EVENT against a published C header: CRC 160, 53 bytes).
A frame of one of these ids is checked like a dialect frame (``mavwire.scan``): valid ones are
frames of an id the dialect does not decode, not garbage.

EVENT (410) payload, in wire order: id u32, event_time_boot_ms u32, sequence u16,
destination_component u8, destination_system u8, log_levels u8 (low nibble: external level,
high nibble: internal; 0 emergency .. 7 debug), arguments u8[40].
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

__all__ = ["EVENT_ID", "FOREIGN_CRC_EXTRA_BYTE", "FOREIGN_MESSAGES", "FOREIGN_PAYLOAD_LEN", "EventFields",
           "decode_event_payload", "encode_event_payload"]

FOREIGN_MESSAGES: dict[int, tuple[int, int, str]] = {
    8: (117, 36, "LINK_NODE_STATUS"),
    300: (217, 22, "PROTOCOL_VERSION"),
    380: (232, 20, "TIME_ESTIMATE_TO_TARGET"),
    410: (160, 53, "EVENT"),
    411: (106, 3, "CURRENT_EVENT_SEQUENCE"),
    412: (33, 6, "REQUEST_EVENT"),
    413: (77, 7, "RESPONSE_EVENT_ERROR"),
}
FOREIGN_CRC_EXTRA_BYTE: dict[int, bytes] = {m: bytes((e[0],)) for m, e in FOREIGN_MESSAGES.items()}
FOREIGN_PAYLOAD_LEN: dict[int, int] = {m: e[1] for m, e in FOREIGN_MESSAGES.items()}
EVENT_ID = 410

_EVENT = struct.Struct("<IIHBBB40s")


@dataclass(frozen=True, slots=True)
class EventFields:
    """The fields of one EVENT (410); ``arguments``: the 40 argument bytes."""

    event_id: int
    time_boot_ms: int
    sequence: int
    log_levels: int
    arguments: bytes


def encode_event_payload(event_id: int, time_boot_ms: int, sequence: int, log_levels: int,
                         arguments: bytes = b"", destination_system: int = 0, destination_component: int = 0) -> bytes:
    """The full 53-byte EVENT payload (the caller trims trailing zeros as MAVLink 2 does)."""
    return _EVENT.pack(event_id & 0xFFFFFFFF, time_boot_ms & 0xFFFFFFFF, sequence & 0xFFFF,
                       destination_component, destination_system, log_levels, arguments[:40])


def decode_event_payload(payload: bytes) -> EventFields:
    """An EVENT payload (possibly trimmed of trailing zeros) -> its fields."""
    full = payload[:_EVENT.size].ljust(_EVENT.size, b"\x00")
    event_id, t_ms, seq, _dc, _ds, levels, args = _EVENT.unpack(full)
    return EventFields(event_id, t_ms, seq, levels, args)
