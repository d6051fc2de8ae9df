"""Frame iteration (``mavwire.scan_frames``) against pymavlink's parser on seeded datagrams made of
valid frames (MAVLink 1 and 2, signed and unsigned, zero-trimmed payloads), frames cut short and
garbage: every intact frame is found, in order, and nothing else; every byte is a frame's or
counted skipped; pymavlink's frames are a subsequence of ours (its parser skips a bad candidate's
whole claimed length, ours resumes one byte later) and equal to ours when no frame is cut and no
garbage byte is an STX. Then the fuzzer's datagrams, stream chunking, and each skip reason."""

from __future__ import annotations

import random
from collections import Counter
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from wire_helpers import default_message, pack

from gcs.mavlink.fuzz import MavlinkFuzzer
from mavwire import CRC_EXTRA, IFLAG_SIGNED, SIGNATURE_LEN, STX_V1, STX_V2, scan_frames, x25crc

SECRET = bytes(range(32))


def _identity(raw: bytes) -> bytes:
    return raw


def _signed(msg: Any, link_id: int, timestamp: int) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=4, srcComponent=1)
    mav.signing.secret_key = SECRET
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = timestamp
    return bytes(msg.pack(mav))


def _pool() -> list[bytes]:
    rng = random.Random(11)
    mav = mavlink2.MAVLink(None, srcSystem=2, srcComponent=1)
    msgs = [
        mav.heartbeat_encode(2, 3, 81, 4, 4),
        mav.command_long_encode(1, 1, 400, 0, 1.0, 21196.0, 0, 0, 0, 0, 0),
        mav.set_position_target_local_ned_encode(0, 1, 1, 1, 0x0DC7, 0, 0, 0, 5.0, -5.0, 0.5, 0, 0, 0, 0, 0),
        mav.param_set_encode(1, 1, b"SYSID_THISMAV", 77.0, 9),
        mav.battery_status_encode(0, 0, 1, 2500, [4000, 4000, 4000] + [65535] * 7, -1, -1, -1, 50),
        mav.global_position_int_encode(1000, 473977000, 85456000, 500, 2000, 0, 0, 0, 0),
        mav.statustext_encode(4, b"battery low"),
    ]
    classes = [cls for _, cls in sorted(mavlink2.mavlink_map.items())]
    msgs += [default_message(cls) for cls in rng.sample(classes, 40)]
    frames = [pack(m, system_id=rng.randint(1, 255)) for m in msgs]
    frames += [pack(m, mavlink1=True) for m in msgs if m.get_msgId() < 256]
    frames += [_signed(m, rng.randint(0, 255), rng.randint(0, 1 << 40)) for m in msgs[:10]]
    return frames


POOL = _pool()


def _garbage(rng: random.Random, with_stx: bool) -> bytes:
    data = rng.randbytes(rng.randint(1, 40))
    if not with_stx:
        return bytes(b for b in data if b not in (STX_V1, STX_V2)) or b"\x00"
    return bytes((rng.choice((STX_V1, STX_V2)),)) + data


def _datagram(rng: random.Random) -> tuple[bytes, list[bytes], bool]:
    """(datagram, its intact frames in order, whether pymavlink must find exactly those)."""
    pieces: list[bytes] = []
    intact: list[bytes] = []
    clean = True
    for _ in range(rng.randint(1, 6)):
        kind = rng.choices(("frame", "garbage", "stx_garbage", "cut"), (50, 20, 10, 20))[0]
        if kind == "frame":
            frame = rng.choice(POOL)
            pieces.append(frame)
            intact.append(frame)
        elif kind == "cut":
            frame = rng.choice(POOL)  # cut before its checksum ends (a signature is not checked)
            signed = frame[0] == STX_V2 and frame[2] & IFLAG_SIGNED
            pieces.append(frame[:rng.randint(1, len(frame) - 1 - (SIGNATURE_LEN if signed else 0))])
            clean = False
        else:
            pieces.append(_garbage(rng, kind == "stx_garbage"))
            clean = clean and kind == "garbage"
    return b"".join(pieces), intact, clean


def _pymavlink_frames(data: bytes) -> list[bytes]:
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    msgs = parser.parse_buffer(data) or []
    return [bytes(m.get_msgbuf()) for m in msgs
            if m.get_type() != "BAD_DATA" and not m.get_type().startswith("UNKNOWN")]


def _is_subsequence(short: list[bytes], long: list[bytes]) -> bool:
    it = iter(long)
    return all(any(x == y for y in it) for x in short)


def test_scan_finds_the_intact_frames_and_agrees_with_pymavlink() -> None:
    rng = random.Random(20250301)
    clean_cases = 0
    for _ in range(1500):
        data, intact, clean = _datagram(rng)
        counters: Counter[str] = Counter()
        ours, tail = scan_frames(data, _identity, counters, keep_v1=True)
        assert ours == intact and tail == b"", data.hex()
        assert counters["frames"] == len(ours)
        assert counters["skipped_bytes"] == len(data) - sum(map(len, ours))
        theirs = _pymavlink_frames(data)
        assert _is_subsequence(theirs, ours), data.hex()
        if clean:
            clean_cases += 1
            assert theirs == ours, data.hex()
    assert clean_cases > 300


def test_mavlink1_frames_are_counted_and_skipped_by_default() -> None:
    rng = random.Random(20250302)
    for _ in range(500):
        data, intact, _ = _datagram(rng)
        counters: Counter[str] = Counter()
        ours, _ = scan_frames(data, _identity, counters)
        assert ours == [f for f in intact if f[0] == STX_V2]
        assert counters["mavlink1"] == sum(f[0] == STX_V1 for f in intact)


def test_a_stream_cut_in_chunks_gives_the_frames_of_the_whole() -> None:
    rng = random.Random(20250303)
    for _ in range(500):
        data = b"".join(_datagram(rng)[0] for _ in range(3))
        whole, _ = scan_frames(data, _identity, Counter(), keep_v1=True)
        got: list[bytes] = []
        tail = b""
        cuts = sorted(rng.sample(range(1, len(data)), min(len(data) - 1, rng.randint(1, 8))))
        for a, b in zip([0, *cuts], [*cuts, len(data)]):
            frames, tail = scan_frames(tail + data[a:b], _identity, Counter(), keep_tail=True, keep_v1=True)
            got += frames
        assert got == whole, data.hex()


def test_fuzzer_datagrams_hold_no_frame_but_the_benign_ones() -> None:
    fuzzer = MavlinkFuzzer(seed=5)
    benign = set(fuzzer.benign)
    for data in fuzzer.datagrams(3000):
        ours, _ = scan_frames(data, _identity, Counter(), keep_v1=True)
        assert ours == ([data] if data in benign else []), data.hex()


def test_build_can_reject_a_frame_which_then_counts_as_garbage() -> None:
    def reject(raw: bytes) -> bytes | str:
        return "decode_error"

    frame = POOL[0]
    counters: Counter[str] = Counter()
    ours, _ = scan_frames(b"ab" + frame + frame, reject, counters)
    assert ours == [] and counters == Counter({"decode_error": 1, "skipped_bytes": 2 + 2 * len(frame)})


def _v2(msg_id: int, payload: bytes, incompat: int = 0, crc_extra: int | None = None) -> bytes:
    body = bytes((len(payload), incompat, 0, 0, 1, 1, msg_id & 0xFF, msg_id >> 8 & 0xFF, msg_id >> 16)) + payload
    extra = CRC_EXTRA.get(msg_id, 0) if crc_extra is None else crc_extra
    return b"\xfd" + body + x25crc(body + bytes((extra,))).to_bytes(2, "little")


@pytest.mark.parametrize(("data", "reason"), [
    (b"$GPGGA,boot banner\r\n", "not_mavlink"),
    (_v2(0, bytes(9))[:15], "truncated"),
    (b"\xfd\x09", "truncated"),
    (_v2(0, bytes(9), incompat=0x02), "bad_header"),
    (_v2(0, bytes(9), crc_extra=0), "bad_crc"),
    (_v2(0, bytes(12)), "bad_length"),
    (_v2(60000, bytes(4)), "unknown_msg_id"),
    (b"xx" + _v2(0, bytes(9), crc_extra=0) + b"\xfe\x01junk" + _v2(60000, b"\x01"), "bad_crc"),
])
def test_each_run_of_garbage_counts_once_under_its_first_reason(data: bytes, reason: str) -> None:
    counters: Counter[str] = Counter()
    assert scan_frames(data, _identity, counters) == ([], b"")
    assert counters == Counter({reason: 1, "skipped_bytes": len(data)})


def test_a_truncated_tail_is_kept_for_the_next_chunk_and_not_counted() -> None:
    frame = _v2(0, bytes(9))
    counters: Counter[str] = Counter()
    assert scan_frames(b"zz" + frame + frame[:7], _identity, counters, keep_tail=True) == ([frame], frame[:7])
    assert counters == Counter({"not_mavlink": 1, "skipped_bytes": 2, "frames": 1})


def test_the_signature_is_not_the_scanners_business() -> None:
    signed = next(f for f in POOL if f[0] == STX_V2 and f[2] & IFLAG_SIGNED)
    forged = signed[:-6] + b"forged"
    assert scan_frames(forged, _identity, Counter()) == ([forged], b"")
