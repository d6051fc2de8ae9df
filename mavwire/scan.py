"""Frame iteration over a datagram or a stream chunk: every valid frame, and the garbage between
frames skipped and counted, never raised.

A candidate frame starts at an STX byte. A MAVLink 2 candidate is valid when its header is
whole, its incompatibility flags are known (only ``IFLAG_SIGNED``), the whole frame is present,
its message id is in the dialect, its checksum (CRC_EXTRA included) matches and its payload is no
longer than the message's; a MAVLink 1 candidate when it is whole, of a known id, with a matching
checksum. The search resumes one byte after the STX of an invalid candidate, so a valid frame
inside a bad one's claimed length is still found. Each maximal run of skipped bytes counts once,
under the reason of the first MAVLink 2 candidate in it (an invalid MAVLink 1 candidate is a
stray byte):

- ``not_mavlink``: no MAVLink 2 candidate in the run (boot banners, NMEA, noise);
- ``truncated``: a frame header whose frame runs past the end of the data;
- ``bad_header``: unknown incompatibility flags;
- ``unknown_msg_id``: a message id neither the dialect nor ``mavwire.foreign`` defines (a frame of
  a ``foreign`` id is checked as a dialect frame is, and a valid one is kept);
- ``bad_crc``: checksum mismatch;
- ``bad_length``: valid checksum but a payload longer than the message allows;
- or the reason the caller's ``build`` gave for a frame it could not use.

``skipped_bytes`` counts the bytes of those runs, ``frames`` the frames kept. Valid MAVLink 1
frames are counted ``mavlink1`` and skipped unless ``keep_v1`` is set; without it a MAVLink 1
frame cut by the end of a stream chunk is not kept for the next chunk either (it is garbage).
The scanner checks no signature: a signed frame is whole once its 13 signature bytes are there.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from typing import TypeVar

from mavwire.crc import x25crc
from mavwire.foreign import FOREIGN_CRC_EXTRA_BYTE, FOREIGN_PAYLOAD_LEN
from mavwire.frame import (
    CHECKSUM_LEN,
    CRC_EXTRA_BYTE,
    HEADER_LEN_V1,
    HEADER_LEN_V2,
    IFLAG_SIGNED,
    MIN_FRAME_LEN_V1,
    MIN_FRAME_LEN_V2,
    PAYLOAD_LEN,
    SIGNATURE_LEN,
    STX_V1,
    STX_V2,
)

__all__ = ["SCAN_REASONS", "check_v1", "check_v2", "scan_frames"]

SCAN_REASONS = ("not_mavlink", "truncated", "bad_header", "bad_crc", "bad_length", "unknown_msg_id")
"""The reasons a skipped run counts under (besides those a ``build`` callback returns)."""

T = TypeVar("T")


def check_v2(data: bytes, i: int) -> tuple[int, str | None]:
    """Length of the MAVLink 2 candidate at ``data[i]`` (0 when its header is cut) and why it is not
    a valid frame (None when it is)."""
    if len(data) - i < MIN_FRAME_LEN_V2:
        return 0, "truncated"
    payload_len, incompat = data[i + 1], data[i + 2]
    if incompat & ~IFLAG_SIGNED:
        return 0, "bad_header"
    end = i + HEADER_LEN_V2 + payload_len + CHECKSUM_LEN
    total = end - i + (SIGNATURE_LEN if incompat & IFLAG_SIGNED else 0)
    if i + total > len(data):
        return total, "truncated"
    msg_id = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
    crc_extra = CRC_EXTRA_BYTE.get(msg_id)
    if crc_extra is None:
        crc_extra = FOREIGN_CRC_EXTRA_BYTE.get(msg_id)
        if crc_extra is None:
            return total, "unknown_msg_id"
    if x25crc(data[i + 1:end - CHECKSUM_LEN] + crc_extra) != data[end - 2] | data[end - 1] << 8:
        return total, "bad_crc"
    limit = PAYLOAD_LEN.get(msg_id)
    if payload_len > (FOREIGN_PAYLOAD_LEN[msg_id] if limit is None else limit):
        return total, "bad_length"
    return total, None


def check_v1(data: bytes, i: int) -> tuple[int, str | None]:
    """Like :func:`check_v2` for the MAVLink 1 candidate at ``data[i]``."""
    if len(data) - i < MIN_FRAME_LEN_V1:
        return 0, "truncated"
    total = HEADER_LEN_V1 + data[i + 1] + CHECKSUM_LEN
    crc_extra = CRC_EXTRA_BYTE.get(data[i + 5])
    if i + total > len(data) or crc_extra is None:
        return total, "truncated" if crc_extra is not None else "unknown_msg_id"
    end = i + total
    if x25crc(data[i + 1:end - CHECKSUM_LEN] + crc_extra) != data[end - 2] | data[end - 1] << 8:
        return total, "bad_crc"
    return total, None


def scan_frames(data: bytes, build: Callable[[bytes], T | str], counters: Counter[str],
                keep_tail: bool = False, keep_v1: bool = False) -> tuple[list[T], bytes]:
    """``build(raw)`` of every valid frame of ``data`` in order, and the tail kept for the next chunk.

    ``build`` gets the exact bytes of one valid frame and returns what to keep, or a reason string
    when the frame is unusable (it then counts as garbage, and the search goes on one byte after
    its STX). ``counters`` is incremented as the module docstring says. With ``keep_tail`` a frame
    cut by the end of ``data`` is returned (not counted) so that a byte stream can complete it
    with its next chunk; otherwise the tail is ``b""``."""
    frames: list[T] = []
    n = len(data)
    i = 0
    run_start = 0
    run_reason: str | None = None
    run_reason_at = 0
    truncated_at: int | None = None

    def flush(end: int, reason: str | None) -> None:
        if end > run_start:
            counters[reason or "not_mavlink"] += 1
            counters["skipped_bytes"] += end - run_start

    while i < n:
        byte = data[i]
        if byte == STX_V2:
            length, reason = check_v2(data, i)
        elif byte == STX_V1:
            length, reason = check_v1(data, i)
            if reason is not None:
                if keep_v1 and reason == "truncated" and truncated_at is None:
                    truncated_at = i
                i += 1  # a 0xFE that starts no good v1 frame is just a stray byte
                continue
            if not keep_v1:
                flush(i, run_reason)
                counters["mavlink1"] += 1
                i += length
                run_start, run_reason, truncated_at = i, None, None
                continue
        else:
            i += 1
            continue
        if reason is None:
            frame = build(data[i:i + length])
            if not isinstance(frame, str):
                flush(i, run_reason)
                frames.append(frame)
                counters["frames"] += 1
                i += length
                run_start, run_reason, truncated_at = i, None, None
                continue
            reason = frame
        if byte == STX_V2:
            if run_reason is None:
                run_reason, run_reason_at = reason, i
            if reason == "truncated" and truncated_at is None:
                truncated_at = i
        i += 1
    if keep_tail and truncated_at is not None:
        flush(truncated_at, run_reason if run_reason_at < truncated_at else None)
        return frames, data[truncated_at:]
    flush(n, run_reason)
    return frames, b""
