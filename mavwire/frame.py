"""MAVLink 1 and 2 frame layout, and the per-message lookups of the ``ardupilotmega`` dialect.

A MAVLink 2 frame (``STX_V2`` 0xFD)::

    STX | len | incompat | compat | seq | sysid | compid | msgid (3, little endian) | payload (len)
        | checksum (2, little endian) | signature (13, when incompat & IFLAG_SIGNED)

a MAVLink 1 frame (``STX_V1`` 0xFE)::

    STX | len | seq | sysid | compid | msgid (1) | payload (len) | checksum (2)

The checksum is ``x25crc(frame[1:header + len] + bytes((CRC_EXTRA[msg_id],)))``. A MAVLink 2
sender trims trailing zero bytes of the payload (keeping at least one); a receiver pads the
payload back with zeros to ``PAYLOAD_LEN[msg_id]``. Offsets below are into the frame (``OFS_*``)
or into the payload (``TARGET_*_OFFSET``, in wire order: fields sorted by size, extensions last).
"""

from __future__ import annotations

from mavwire._dialect_data import DIALECT, GENERATED_FROM, MESSAGES

__all__ = [
    "CHECKSUM_LEN",
    "CRC_EXTRA",
    "CRC_EXTRA_BYTE",
    "DIALECT",
    "GENERATED_FROM",
    "HEADER_LEN_V1",
    "HEADER_LEN_V2",
    "IFLAG_SIGNED",
    "MAX_PAYLOAD_LEN",
    "MIN_FRAME_LEN_V1",
    "MIN_FRAME_LEN_V2",
    "OFS_LEN",
    "OFS_V1_COMPID",
    "OFS_V1_MSGID",
    "OFS_V1_SEQ",
    "OFS_V1_SYSID",
    "OFS_V2_COMPAT",
    "OFS_V2_COMPID",
    "OFS_V2_INCOMPAT",
    "OFS_V2_MSGID",
    "OFS_V2_SEQ",
    "OFS_V2_SYSID",
    "PAYLOAD_LEN",
    "SIGNATURE_LEN",
    "STX_V1",
    "STX_V2",
    "TARGET_COMPONENT_OFFSET",
    "TARGET_SYSTEM_OFFSET",
    "frame_len_v2",
    "msg_id_v2",
]

STX_V1 = 0xFE
STX_V2 = 0xFD
HEADER_LEN_V1 = 6
HEADER_LEN_V2 = 10
CHECKSUM_LEN = 2
SIGNATURE_LEN = 13
"""link_id (1) | timestamp (6) | signature (6)."""
IFLAG_SIGNED = 0x01
"""The one incompatibility flag MAVLink 2 defines: a signature follows the checksum."""
MIN_FRAME_LEN_V1 = HEADER_LEN_V1 + CHECKSUM_LEN
MIN_FRAME_LEN_V2 = HEADER_LEN_V2 + CHECKSUM_LEN
MAX_PAYLOAD_LEN = 255

OFS_LEN = 1
OFS_V2_INCOMPAT, OFS_V2_COMPAT, OFS_V2_SEQ, OFS_V2_SYSID, OFS_V2_COMPID, OFS_V2_MSGID = 2, 3, 4, 5, 6, 7
OFS_V1_SEQ, OFS_V1_SYSID, OFS_V1_COMPID, OFS_V1_MSGID = 2, 3, 4, 5

CRC_EXTRA: dict[int, int] = {msg_id: entry[0] for msg_id, entry in MESSAGES.items()}
"""msg_id -> CRC_EXTRA of every message the dialect defines (an id missing here is unknown)."""
CRC_EXTRA_BYTE: dict[int, bytes] = {msg_id: bytes((extra,)) for msg_id, extra in CRC_EXTRA.items()}
"""msg_id -> CRC_EXTRA as the one byte appended to the checksummed bytes."""
PAYLOAD_LEN: dict[int, int] = {msg_id: entry[1] for msg_id, entry in MESSAGES.items()}
"""msg_id -> payload length with every extension field (the longest a valid frame carries)."""
TARGET_SYSTEM_OFFSET: dict[int, int] = {m: e[2] for m, e in MESSAGES.items() if e[2] >= 0}
"""msg_id -> payload offset of ``target_system``, for the messages that have one."""
TARGET_COMPONENT_OFFSET: dict[int, int] = {m: e[3] for m, e in MESSAGES.items() if e[3] >= 0}
"""msg_id -> payload offset of ``target_component``, for the messages that have one."""


def msg_id_v2(data: bytes, i: int = 0) -> int:
    """The 24-bit message id of the MAVLink 2 frame starting at ``data[i]`` (header present)."""
    return data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16


def frame_len_v2(data: bytes, i: int = 0) -> int | None:
    """Bytes the MAVLink 2 frame at ``data[i]`` claims (header, payload, checksum, signature), or
    None when ``data[i]`` is not ``STX_V2`` or fewer than ``MIN_FRAME_LEN_V2`` bytes follow."""
    if len(data) - i < MIN_FRAME_LEN_V2 or data[i] != STX_V2:
        return None
    return HEADER_LEN_V2 + data[i + 1] + CHECKSUM_LEN + (SIGNATURE_LEN if data[i + 2] & IFLAG_SIGNED else 0)
