"""The X.25 checksum: ``mavwire.x25crc`` (fastcrc when installed) and the pure-Python fallback
against pymavlink's bit-by-bit implementation (from the MAVLink C library's checksum.h) on seeded
random bytes, the catalogue check value, and the fallback taken when fastcrc cannot be imported."""

from __future__ import annotations

import importlib.util
import random
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

import mavwire
from mavwire import x25crc, x25crc_py

ROOT = Path(__file__).resolve().parents[2]
HAVE_FASTCRC = importlib.util.find_spec("fastcrc") is not None
HEARTBEAT = bytes(mavlink2.MAVLink_heartbeat_message(2, 3, 4, 4, 4, 3).pack(mavlink2.MAVLink(None, 1, 1)))


def _random_buffers(seed: int, count: int) -> list[bytes]:
    rng = random.Random(seed)
    return [rng.randbytes(rng.choice((0, 1, 2, 9, rng.randint(0, 300)))) for _ in range(count)]


def _reference(data: bytes) -> int:
    return int(mavlink2._x25crc_slow(data).crc)


def test_check_value_of_the_crc_catalogue() -> None:
    # CRC-16/MCRF4XX, "123456789" -> 0x6F91 (Greg Cook's catalogue of parametrised CRC algorithms)
    assert x25crc(b"123456789") == x25crc_py(b"123456789") == _reference(b"123456789") == 0x6F91
    assert x25crc(b"") == x25crc_py(b"") == 0xFFFF


def test_pure_python_crc_matches_pymavlink_on_random_bytes() -> None:
    for data in _random_buffers(seed=20250101, count=2000):
        assert x25crc_py(data) == _reference(data), data.hex()


def test_crc_in_use_matches_pymavlink_on_random_bytes() -> None:
    for data in _random_buffers(seed=20250102, count=2000):
        assert x25crc(data) == _reference(data), data.hex()


def test_pure_python_crc_continues_a_register() -> None:
    rng = random.Random(7)
    for _ in range(200):
        data = rng.randbytes(rng.randint(0, 80))
        cut = rng.randint(0, len(data))
        assert x25crc_py(data[cut:], x25crc_py(data[:cut])) == x25crc_py(data)


@pytest.mark.skipif(not HAVE_FASTCRC, reason="fastcrc is not installed: only the pure-Python CRC exists")
def test_fastcrc_and_pure_python_agree() -> None:
    assert mavwire.FASTCRC and x25crc is not x25crc_py
    for data in _random_buffers(seed=20250103, count=3000):
        assert x25crc(data) == x25crc_py(data), data.hex()


def test_without_fastcrc_the_pure_python_crc_is_used() -> None:
    code = (
        "import sys\n"
        "sys.modules['fastcrc'] = None\n"
        "sys.modules['fastcrc.crc16'] = None\n"
        "import mavwire\n"
        "assert not mavwire.FASTCRC and mavwire.x25crc is mavwire.x25crc_py\n"
        f"frame = bytes.fromhex({HEARTBEAT.hex()!r})\n"
        "print(mavwire.x25crc(b'123456789'), mavwire.check_v2(frame, 0), mavwire.check_v2(frame[:-1] + b'x', 0))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.strip() == f"{0x6F91} (21, None) (21, 'bad_crc')"
