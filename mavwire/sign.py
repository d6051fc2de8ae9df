"""The byte side of MAVLink 2 message signing (mavlink.io, "Message Signing"): signing one frame,
checking a signature, reading the signature's link id and timestamp. Replay rules and key files
belong to the endpoints that use these.

A signed frame has ``IFLAG_SIGNED`` set and 13 bytes after its checksum::

    link_id (1) | timestamp (6, little endian, 10 us units since 2015-01-01 UTC) | signature (6)
    signature = SHA-256(secret_key (32) + header + payload + checksum + link_id + timestamp)[:6]

The checksum covers the header *with* the flag set, so signing an unsigned frame rewrites byte 2
and the checksum.
"""

from __future__ import annotations

import hashlib
import hmac
import struct

from mavwire.crc import x25crc
from mavwire.foreign import FOREIGN_CRC_EXTRA_BYTE
from mavwire.frame import CRC_EXTRA_BYTE, HEADER_LEN_V2, IFLAG_SIGNED, SIGNATURE_LEN

__all__ = [
    "MAVLINK_EPOCH_UNIX_S", "NEW_STREAM_WINDOW", "TIMESTAMP_MAX", "TIMESTAMP_UNITS_PER_S",
    "sign_frame", "signature_fields", "signature_matches",
]

MAVLINK_EPOCH_UNIX_S = 1_420_070_400
"""2015-01-01T00:00:00Z as Unix seconds: timestamp 0 of MAVLink signing."""
TIMESTAMP_UNITS_PER_S = 100_000
"""The signing timestamp counts 10 us units."""
NEW_STREAM_WINDOW = 60 * TIMESTAMP_UNITS_PER_S
"""How much older than the receiver's own timestamp a new stream's first timestamp may be (1 min)."""
TIMESTAMP_MAX = (1 << 48) - 1

_SIG_TAIL = struct.Struct("<BQ")
_CRC = struct.Struct("<H")


def sign_frame(frame: bytes, secret: bytes, link_id: int, timestamp: int) -> bytes:
    """``frame`` (one whole MAVLink 2 frame of a dialect message, signed or not) signed with the
    32-byte ``secret`` as ``link_id`` (0..255) at ``timestamp`` (0..TIMESTAMP_MAX); an existing
    signature is replaced. Unchecked: callers validate frames they did not build."""
    body = frame[1:HEADER_LEN_V2 + frame[1]]  # header from byte 1 and payload: what the CRC covers
    if not body[1] & IFLAG_SIGNED:
        body = bytes((body[0], body[1] | IFLAG_SIGNED)) + body[2:]
    msg_id = frame[7] | frame[8] << 8 | frame[9] << 16
    crc_extra = CRC_EXTRA_BYTE.get(msg_id) or FOREIGN_CRC_EXTRA_BYTE[msg_id]
    signed = b"\xfd" + body + _CRC.pack(x25crc(body + crc_extra)) + _SIG_TAIL.pack(link_id, timestamp)[:7]
    return signed + hashlib.sha256(secret + signed).digest()[:6]


def signature_matches(frame: bytes, secret: bytes) -> bool:
    """Whether the last 6 bytes of ``frame`` (one whole signed frame) are its signature under
    ``secret`` (constant-time comparison)."""
    return hmac.compare_digest(hashlib.sha256(secret + frame[:-6]).digest()[:6], frame[-6:])


def signature_fields(frame: bytes) -> tuple[int, int]:
    """(link_id, timestamp) of one whole signed frame."""
    link_id, timestamp = _SIG_TAIL.unpack(frame[-SIGNATURE_LEN:-6] + b"\x00\x00")
    return link_id, timestamp
