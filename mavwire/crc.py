"""The X.25 checksum of MAVLink frames (CRC-16/MCRF4XX: polynomial 0x1021 reflected, initial 0xFFFF,
no final XOR), over bytes 1.. of a frame up to its checksum followed by the message's CRC_EXTRA.

``x25crc(data) -> int`` is the C implementation of the optional ``fastcrc`` package when it is
installed (pymavlink depends on it) and :func:`x25crc_py`, a table-driven pure-Python
implementation of the same function, otherwise; ``FASTCRC`` says which one is in use.
"""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["FASTCRC", "x25crc", "x25crc_py"]


def _table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


_TABLE = _table()
"""CRC of each byte value from a zero register (0x8408: 0x1021 bit-reversed)."""


def x25crc_py(data: bytes, crc: int = 0xFFFF) -> int:
    """X.25 CRC of ``data`` (bytes-like) continuing from register ``crc`` (0xFFFF: a fresh one)."""
    table = _TABLE
    for byte in data:
        crc = (crc >> 8) ^ table[(crc ^ byte) & 0xFF]
    return crc


x25crc: Callable[[bytes], int]
try:
    from fastcrc.crc16 import mcrf4xx as _mcrf4xx
except ImportError:  # the tests import mavwire with fastcrc blocked to take this branch
    FASTCRC = False
    x25crc = x25crc_py
else:
    FASTCRC = True
    x25crc = _mcrf4xx  # the builtin itself: no Python frame on the hot path
