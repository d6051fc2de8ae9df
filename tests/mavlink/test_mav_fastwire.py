"""The codec's fast wire paths agree with pymavlink: every fast-decoded message type (full and
zero-truncated payloads, signed frames), bad CRCs still counted and skipped, a seeded fuzz of
fast against slow decoding, and encoders byte-identical to pymavlink's ``pack``."""

from __future__ import annotations

import random
import struct
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.common import fastpaths
from gcs.mavlink import codec as codec_module
from gcs.mavlink.codec import MavlinkCodec, MavlinkStreamDecoder
from gcs.mavlink.fastwire import FAST_DECODERS, encode_frame

HOT_IDS = (0, 1, 32, 33, 77, 147, 245)


@pytest.fixture
def no_fast() -> Callable[[], MavlinkCodec]:
    """A codec factory with the fast paths switched off (pymavlink decodes everything)."""
    def make() -> MavlinkCodec:
        codec = MavlinkCodec()
        codec._fast_decoders = {}
        return codec
    return make


def test_codec_uses_the_fast_decoders() -> None:
    assert set(MavlinkCodec()._fast_decoders) == set(codec_module._FAST_SIZES) == set(HOT_IDS)


def _random_fields(msg_type: Any, rng: random.Random, zero_tail: bool) -> list[Any]:
    """Declaration-order field values over each field's range (floats exact in float32)."""
    lengths = dict(zip(msg_type.ordered_fieldnames, msg_type.array_lengths))

    def one(ftype: str) -> Any:
        if ftype == "float":
            return struct.unpack("<f", struct.pack("<f", rng.gauss(0.0, 100.0)))[0]
        bits = int(ftype.replace("uint", "").replace("int", "").replace("_t", ""))
        if ftype.startswith("u"):
            return rng.randrange(2**bits)
        return rng.randrange(-(2 ** (bits - 1)), 2 ** (bits - 1))

    values: list[Any] = []
    for name, ftype in zip(msg_type.fieldnames, msg_type.fieldtypes):
        n = lengths[name]
        values.append([one(ftype) for _ in range(n)] if n else one(ftype))
    if zero_tail:  # zero the last wire fields so MAVLink 2 truncates the payload
        names = list(msg_type.fieldnames)
        for wire_name in msg_type.ordered_fieldnames[len(msg_type.ordered_fieldnames) // 2:]:
            i = names.index(wire_name)
            values[i] = [0] * len(values[i]) if isinstance(values[i], list) else type(values[i])(0)
    return values


def _frames(msg_id: int, count: int, seed: int, zero_tail: bool = False) -> list[bytes]:
    rng = random.Random(seed)
    msg_type = mavlink2.mavlink_map[msg_id]
    mav = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
    out = []
    for _ in range(count):
        msg = msg_type(*_random_fields(msg_type, rng, zero_tail))
        out.append(bytes(msg.pack(mav)))
        mav.seq = (mav.seq + 1) % 256
    return out


def test_every_hot_message_has_a_fast_decoder() -> None:
    assert set(FAST_DECODERS) == set(HOT_IDS)


@pytest.mark.parametrize("zero_tail", [False, True], ids=["full", "truncated"])
@pytest.mark.parametrize("msg_id", HOT_IDS)
def test_fast_decode_equals_pymavlink(msg_id: int, zero_tail: bool, no_fast: Callable[[], MavlinkCodec]) -> None:
    frames = _frames(msg_id, 200, seed=msg_id, zero_tail=zero_tail)
    if zero_tail:
        size = mavlink2.mavlink_map[msg_id].unpacker.size
        assert any(f[1] < size for f in frames)  # the payloads really are truncated
    fast = MavlinkCodec()
    fast_out = [fast.decode_frames(f) for f in frames]
    slow = no_fast()
    slow_out = [slow.decode_frames(f) for f in frames]
    assert fast_out == slow_out
    assert fast.counters == slow.counters and fast.counters["frames"] == len(frames)
    # the same frames back to back take the scan, whose builder also uses the fast decoders
    assert MavlinkCodec().decode_frames(b"".join(frames)) == [f for out in slow_out for f in out]


def test_fast_decode_of_signed_frames(no_fast: Callable[[], MavlinkCodec]) -> None:
    mav = mavlink2.MAVLink(None, srcSystem=3, srcComponent=1)
    mav.signing.secret_key = bytes(32)
    mav.signing.sign_outgoing = True
    mav.signing.link_id = 1
    frames = [bytes(mav.global_position_int_encode(i, 473977000 + i, 85456000, 500, 2000, 1, -2, 3, 65535).pack(mav))
              for i in range(5)]
    assert all(f[2] & 1 for f in frames)
    assert [MavlinkCodec().decode_frames(f) for f in frames] == [no_fast().decode_frames(f) for f in frames]


@pytest.mark.parametrize("msg_id", HOT_IDS)
def test_bad_crc_counted_and_skipped(msg_id: int) -> None:
    good = _frames(msg_id, 2, seed=1)
    bad = bytearray(good[0])
    bad[-2] ^= 0x01
    codec = MavlinkCodec()
    assert codec.decode_frames(bytes(bad)) == []
    assert codec.counters["bad_crc"] == 1 and codec.counters["skipped_bytes"] == len(bad)
    assert [f.raw for f in codec.decode_frames(bytes(bad) + good[1])] == [good[1]]
    assert codec.counters["bad_crc"] == 2 and codec.counters["frames"] == 1


def test_overlong_payload_with_valid_crc_is_bad_length() -> None:
    size = mavlink2.mavlink_map[33].unpacker.size
    payload = bytes(range(size + 3))
    header = bytes([0xFD, len(payload), 0, 0, 0, 7, 1, 33, 0, 0])
    crc = mavlink2.x25crc(header[1:] + payload + bytes([mavlink2.mavlink_map[33].crc_extra])).crc
    codec = MavlinkCodec()
    assert codec.decode(header + payload + bytes([crc & 0xFF, crc >> 8])) == []
    assert codec.counters["bad_length"] == 1


def test_seeded_fuzz_fast_and_slow_agree(no_fast: Callable[[], MavlinkCodec]) -> None:
    """Mutated hot frames (flipped bytes, cut, joined, junk around): same frames, same counters."""
    rng = np.random.default_rng(20261213)
    pool = [f for msg_id in HOT_IDS for f in _frames(msg_id, 20, seed=100 + msg_id)]
    pool += [f for msg_id in HOT_IDS for f in _frames(msg_id, 10, seed=200 + msg_id, zero_tail=True)]
    fast, slow = MavlinkCodec(), no_fast()
    fast_stream, slow_stream = MavlinkStreamDecoder(fast), MavlinkStreamDecoder(slow)
    for _ in range(4000):
        data = bytearray(pool[int(rng.integers(len(pool)))])
        roll = rng.random()
        if roll < 0.3:
            data[int(rng.integers(len(data)))] ^= int(rng.integers(1, 256))
        elif roll < 0.4:
            data = data[:int(rng.integers(len(data)))]
        elif roll < 0.5:
            data += pool[int(rng.integers(len(pool)))]
        elif roll < 0.6:
            data = bytearray(rng.integers(0, 256, int(rng.integers(0, 8)), dtype=np.uint8).tobytes()) + data
        elif roll < 0.65:
            data[1] = int(rng.integers(256))  # a lying length byte
        blob = bytes(data)
        assert fast.decode_frames(blob) == slow.decode_frames(blob), blob.hex()
        assert fast_stream.feed(blob) == slow_stream.feed(blob)
    assert fast.counters == slow.counters
    assert fast.counters["frames"] > 1000 and fast.counters["bad_crc"] > 300


# ------------------------------------------------------------------ encoders
def test_encode_frame_equals_pymavlink_pack() -> None:
    rng = random.Random(5)
    for msg_id in (0, 11, 66, 76, 84, 33, 147):
        msg_type = mavlink2.mavlink_map[msg_id]
        for zero_tail in (False, True):
            mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
            mav.seq = rng.randrange(256)
            msg = msg_type(*_random_fields(msg_type, rng, zero_tail))
            wire = [getattr(msg, n) for n in msg_type.ordered_fieldnames]
            flat = [x for v in wire for x in (v if isinstance(v, list) else [v])]
            assert encode_frame(mav, msg_type, *flat) == bytes(msg.pack(mav))


@pytest.mark.parametrize("fast", [True, False])
def test_codec_encoders_equal_pymavlink_pack(fast: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(fastpaths, "ENABLED", fast)  # off: pymavlink's objects from the wire-order fields
    codec = MavlinkCodec(src_system=255)
    ref = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)

    def packed(msg: Any) -> bytes:
        data = bytes(msg.pack(ref))
        ref.seq = (ref.seq + 1) % 256
        return data

    rng = np.random.default_rng(9)
    for k in range(300):
        vel = tuple(float(x) for x in rng.normal(0.0, 2.0, 3))
        if k % 7 == 0:
            vel = (0.0, 0.0, 0.0)
        t_ms = int(rng.integers(0, 2**33))
        assert codec.encode_velocity_setpoint(k % 250 + 1, vel, t_ms) == packed(
            ref.set_position_target_local_ned_encode(t_ms & 0xFFFFFFFF, k % 250 + 1, 1, 1, 0x0DC7, 0.0, 0.0, 0.0,
                                                     *vel, 0.0, 0.0, 0.0, 0.0, 0.0))
        assert codec.encode_velocity_setpoint(3, np.array(vel), t_ms) == packed(
            ref.set_position_target_local_ned_encode(t_ms & 0xFFFFFFFF, 3, 1, 1, 0x0DC7, 0.0, 0.0, 0.0,
                                                     *vel, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert codec.encode_heartbeat() == packed(ref.heartbeat_encode(6, 8, 0, 0, 4))
    params = (1.0, -2.5, 0.0, 4.0, 0.0, 0.0, 7.0)
    assert codec.encode_command_long(4, 400, params, confirmation=258) == packed(
        ref.command_long_encode(4, 1, 400, 2, *params))
    assert codec.encode_command_long(4, 511, ()) == packed(ref.command_long_encode(4, 1, 511, 0, *([0.0] * 7)))
    assert codec.counters["encoded"] == 603


@pytest.mark.parametrize("bad", [(1.0, float("nan"), 0.0), (float("inf"), 0.0, 0.0), (1.0, 2.0), (1, 2, 3, 4)])
def test_velocity_setpoint_still_rejects_bad_vectors(bad: tuple[float, ...]) -> None:
    with pytest.raises(ValueError, match="vel_ned_m_s"):
        MavlinkCodec().encode_velocity_setpoint(1, bad, 0)
