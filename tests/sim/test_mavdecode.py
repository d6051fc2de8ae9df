"""The fast uplink decoder (`vehicle_sim.mavdecode`) agrees with pymavlink's parser exactly.

Frames are built by pymavlink (MAVLink 1 and 2, payloads truncated of trailing zeros, signed ones)
and then damaged (bad CRC, cut short, extended, two frames in one datagram). Whatever the fast path
takes must be what pymavlink parses, field for field; whatever it declines goes to pymavlink, so a
vehicle with the fast path and one without see the same messages and answer with the same bytes.
"""

from __future__ import annotations

import math
import random
import struct
from typing import Any

import pytest

from vehicle_sim import fastpaths
from vehicle_sim.mavdecode import FAST_MESSAGE_IDS, decode_single
from vehicle_sim.mavframe import mavlink as M
from vehicle_sim.mavframe import new_parser
from vehicle_sim.params import VehicleParams
from vehicle_sim.vehicle import SimVehicle

KEY = bytes(range(32))


def _sender(v1: bool = False, signed: bool = False) -> Any:
    mav = new_parser(255, 190)
    mav.v1 = v1  # read by _pack
    if signed:
        mav.signing.secret_key = KEY
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 3
        mav.signing.timestamp = 1234567
    return mav


def _pack(msg: Any, mav: Any) -> bytes:
    return bytes(msg.pack(mav, force_mavlink1=mav.v1))


def _float(rng: random.Random) -> float:
    return rng.choice([0.0, -0.0, 1.5, -2.25, math.inf, -math.inf, math.nan, rng.uniform(-1e3, 1e3)])


def _messages(rng: random.Random, target: int) -> list[Any]:
    f = [_float(rng) for _ in range(11)]
    return [
        M.MAVLink_set_position_target_local_ned_message(rng.randrange(1 << 32), target, rng.choice([0, 1]),
                                                        rng.choice([1, 7, 8, 9, 21]), rng.randrange(1 << 16),
                                                        *f),
        # All-zero tail fields: MAVLink 2 truncates the payload, the decoder pads it back.
        M.MAVLink_set_position_target_local_ned_message(0, target, 0, 1, 0x0DC7, 0, 0, 0, 1.0, 0, 0,
                                                        0, 0, 0, 0, 0),
        M.MAVLink_command_long_message(target, rng.choice([0, 1]), rng.choice([400, 176, 511, 21, 22]),
                                       rng.randrange(256), *[_float(rng) for _ in range(7)]),
        M.MAVLink_command_long_message(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0),  # payload truncated to one byte
        M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3),
        M.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 0),
        M.MAVLink_timesync_message(0, 77),  # not a fast message: always pymavlink's
    ]


def _frames(seed: int) -> list[bytes]:
    """Valid frames of every kind, then damaged copies of each."""
    rng = random.Random(seed)
    valid = []
    for target in (0, 1, 2):
        for v1, signed in ((False, False), (True, False), (False, True)):
            mav = _sender(v1, signed)
            valid += [_pack(msg, mav) for msg in _messages(rng, target)]
    out = list(valid)
    for frame in valid:
        bad_crc = bytearray(frame)
        bad_crc[-1] ^= 0x5A
        bad_byte = bytearray(frame)
        bad_byte[rng.randrange(1, len(frame))] ^= 1 << rng.randrange(8)
        out += [bytes(bad_crc), bytes(bad_byte), frame[:-1], frame[:rng.randrange(1, len(frame))],
                frame + b"\x00", frame + frame, b"\x55" + frame, frame[:1] + bytes((frame[1] + 1,)) + frame[2:]]
    return out


def _fields(msg: Any) -> dict[str, Any]:
    return {name: struct.pack("<d", value) if isinstance(value, float) else value
            for name, value in ((n, getattr(msg, n)) for n in msg.get_fieldnames())}


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_fast_decoder_takes_only_what_pymavlink_parses_and_gives_the_same_values(seed: int) -> None:
    taken = 0
    for frame in _frames(seed):
        fast = decode_single(frame)
        ref = [m for m in new_parser().parse_buffer(frame) or []]
        if fast is None:
            continue
        taken += 1
        assert len(ref) == 1 and ref[0].get_type() != "BAD_DATA"
        msg = ref[0]
        assert msg.get_msgId() in FAST_MESSAGE_IDS
        assert not msg._signed and len(msg.get_msgbuf()) == len(frame)
        assert (fast.get_type(), fast.get_msgId(), fast.get_srcSystem(), fast.get_srcComponent(), fast.get_seq()) \
            == (msg.get_type(), msg.get_msgId(), msg.get_srcSystem(), msg.get_srcComponent(), msg.get_seq())
        assert bytes(fast.get_msgbuf()) == bytes(msg.get_msgbuf())
        assert {n: struct.pack("<d", v) if isinstance(v, float) else v
                for n, v in ((n, getattr(fast, n)) for n in msg.get_fieldnames())} == _fields(msg)
        assert getattr(fast, "target_system", 0) == getattr(msg, "target_system", 0)
        assert getattr(fast, "target_component", 0) == getattr(msg, "target_component", 0)
    assert taken > 0


def test_fast_decoder_takes_unsigned_v1_v2_and_truncated_frames_and_declines_the_rest() -> None:
    rng = random.Random(9)
    for v1 in (False, True):
        mav = _sender(v1)
        for msg in _messages(rng, 1)[:-1]:
            frame = _pack(msg, mav)
            assert (frame[0] == 0xFE) == v1
            assert decode_single(frame) is not None, (v1, msg)
            assert decode_single(frame[:-1]) is None
            assert decode_single(frame[:-1] + bytes((frame[-1] ^ 1,))) is None
            assert decode_single(frame + frame) is None
    truncated = bytes(M.MAVLink_command_long_message(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0).pack(_sender()))
    assert truncated[1] < M.MAVLink_command_long_message.unpacker.size and decode_single(truncated) is not None
    signed = bytes(_messages(rng, 1)[0].pack(_sender(signed=True)))
    assert signed[2] & 0x01 and decode_single(signed) is None
    timesync = bytes(M.MAVLink_timesync_message(0, 1).pack(_sender()))
    assert decode_single(timesync) is None


def _run(datagrams: list[bytes], fast: bool, personality: str, monkeypatch: pytest.MonkeyPatch) -> tuple:
    monkeypatch.setattr(fastpaths, "ENABLED", fast)  # off: pymavlink parses and packs every frame
    v = SimVehicle(VehicleParams(system_id=1, personality=personality), seed=3)
    out: list[bytes] = []
    for i, datagram in enumerate(datagrams):
        v.receive(datagram, 0.05 * i)
        out += v.advance(0.05 * i + 0.01)
    monkeypatch.undo()
    return out, v.counters.as_dict(), v.state, v.mode_name, v.armed, v.last_gcs_heartbeat_s


@pytest.mark.parametrize("personality", ["arducopter", "px4"])
def test_vehicle_answers_the_same_with_and_without_the_fast_path(personality: str,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    mav = _sender()
    script = [
        M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3),
        M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4 if personality == "arducopter" else 6,
                                       0, 0, 0, 0, 0),
        M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
        M.MAVLink_command_long_message(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 2.0),
        M.MAVLink_command_long_message(2, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0),
        M.MAVLink_command_long_message(1, 5, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0),
    ]
    datagrams = [bytes(m.pack(mav)) for m in script]
    rng = random.Random(4)
    for i in range(200):
        sp = M.MAVLink_set_position_target_local_ned_message(i, rng.choice([0, 1, 1, 2]), 0, rng.choice([1, 7, 8]),
                                                             rng.choice([0x0DF8, 0x0DC7, 0]),
                                                             rng.uniform(-5, 5), rng.uniform(-5, 5), -2.0,
                                                             rng.uniform(-1, 1), 0, 0, 0, 0, 0,
                                                             rng.choice([0.0, math.nan]), 0)
        frame = _pack(sp, mav if i % 3 else _sender(v1=True))
        datagrams.append(frame if i % 17 else frame[:-1] + bytes((frame[-1] ^ 1,)))
        if i % 50 == 0:
            datagrams.append(bytes(script[0].pack(mav)))
    assert _run(datagrams, True, personality, monkeypatch) == _run(datagrams, False, personality, monkeypatch)
