"""The MAVLink wire layer shared by the ground station (``gcs``) and the simulator
(``vehicle_sim``): frame layout and constants, the X.25 checksum (``fastcrc`` when installed),
the per-message CRC_EXTRA, payload lengths and target offsets of the ``ardupilotmega`` dialect,
frame iteration over a datagram with counted reasons for garbage, and the byte side of signing.

Imports the standard library only (and ``fastcrc``, optionally); never ``gcs``, ``vehicle_sim``
or pymavlink, which both sides still use for message payloads. Pure: bytes in, bytes out.

- ``frame``: STX bytes, header/checksum/signature lengths, field offsets, ``CRC_EXTRA``,
  ``PAYLOAD_LEN``, ``TARGET_SYSTEM_OFFSET``/``TARGET_COMPONENT_OFFSET`` (from ``_dialect_data``,
  generated from pymavlink and checked against it by the tests);
- ``crc``: ``x25crc`` and its pure-Python fallback ``x25crc_py``;
- ``scan``: ``scan_frames`` and the single-candidate checks ``check_v1``/``check_v2``;
- ``sign``: ``sign_frame``, ``signature_matches``, ``signature_fields`` and the timestamp units.
"""

from mavwire.crc import FASTCRC, x25crc, x25crc_py
from mavwire.frame import (
    CHECKSUM_LEN,
    CRC_EXTRA,
    CRC_EXTRA_BYTE,
    DIALECT,
    HEADER_LEN_V1,
    HEADER_LEN_V2,
    IFLAG_SIGNED,
    MAX_PAYLOAD_LEN,
    MIN_FRAME_LEN_V1,
    MIN_FRAME_LEN_V2,
    OFS_LEN,
    OFS_V1_COMPID,
    OFS_V1_MSGID,
    OFS_V1_SEQ,
    OFS_V1_SYSID,
    OFS_V2_COMPAT,
    OFS_V2_COMPID,
    OFS_V2_INCOMPAT,
    OFS_V2_MSGID,
    OFS_V2_SEQ,
    OFS_V2_SYSID,
    PAYLOAD_LEN,
    SIGNATURE_LEN,
    STX_V1,
    STX_V2,
    TARGET_COMPONENT_OFFSET,
    TARGET_SYSTEM_OFFSET,
    frame_len_v2,
    msg_id_v2,
)
from mavwire.scan import SCAN_REASONS, check_v1, check_v2, scan_frames
from mavwire.sign import sign_frame, signature_fields, signature_matches

__all__ = [
    "CHECKSUM_LEN", "CRC_EXTRA", "CRC_EXTRA_BYTE", "DIALECT", "FASTCRC", "HEADER_LEN_V1", "HEADER_LEN_V2",
    "IFLAG_SIGNED", "MAX_PAYLOAD_LEN", "MIN_FRAME_LEN_V1", "MIN_FRAME_LEN_V2", "OFS_LEN", "OFS_V1_COMPID",
    "OFS_V1_MSGID", "OFS_V1_SEQ", "OFS_V1_SYSID", "OFS_V2_COMPAT", "OFS_V2_COMPID", "OFS_V2_INCOMPAT",
    "OFS_V2_MSGID", "OFS_V2_SEQ", "OFS_V2_SYSID", "PAYLOAD_LEN", "SCAN_REASONS",
    "SIGNATURE_LEN", "STX_V1", "STX_V2", "TARGET_COMPONENT_OFFSET", "TARGET_SYSTEM_OFFSET", "check_v1",
    "check_v2", "frame_len_v2", "msg_id_v2", "scan_frames", "sign_frame", "signature_fields",
    "signature_matches", "x25crc", "x25crc_py",
]
