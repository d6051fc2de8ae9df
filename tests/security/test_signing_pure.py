"""MAVLink 2 signing, pure: sign/verify against pymavlink's own implementation, every rejection
reason, replay protection, timestamps and key files (formats and permissions)."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.config.files import SigningKeyError, read_signing_key
from gcs.mavlink.codec import MavlinkCodec
from gcs.mavlink.signing import (
    MAVLINK_EPOCH_UNIX_S,
    NEW_STREAM_WINDOW,
    LinkSigner,
    ReplayGuard,
    SigningKey,
    sign_frame,
    signature_fields,
    timestamp_from_unix_s,
    verify_frame,
)
from vehicle_sim import signing as simsign
from vehicle_sim.params import SigningParams

KEY = SigningKey.from_passphrase("correct horse battery staple")
OTHER = SigningKey.from_passphrase("wrong key")
NOW_UNIX_S = 1_780_000_000.0


def pymavlink_signer(key: SigningKey, link_id: int, timestamp: int, src_system: int = 1) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=src_system, srcComponent=1)
    mav.signing.secret_key = key.secret
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = timestamp
    return mav


def pymavlink_receiver(key: SigningKey, timestamp: int = 0) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None)
    mav.signing.secret_key = key.secret
    mav.signing.timestamp = timestamp
    return mav


def unsigned_heartbeat(seq: int = 0) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.seq = seq
    return bytes(mav.heartbeat_encode(2, 3, 81, 4, 4).pack(mav))


def unsigned_command() -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    return bytes(mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav))


@pytest.mark.parametrize("link_id", [0, 7, 255])
def test_frame_signed_by_pymavlink_verifies_with_ours_and_is_byte_identical(link_id: int) -> None:
    ts = timestamp_from_unix_s(NOW_UNIX_S)
    mav = pymavlink_signer(KEY, link_id, ts)
    theirs = bytes(mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav))
    assert verify_frame(theirs, KEY) == (True, "ok")
    assert signature_fields(theirs) == (link_id, ts)
    ours = sign_frame(unsigned_heartbeat(), KEY, link_id, ts)
    mav2 = pymavlink_signer(KEY, link_id, ts)
    assert ours == bytes(mav2.heartbeat_encode(2, 3, 81, 4, 4).pack(mav2))
    assert simsign.sign_frame(unsigned_heartbeat(), KEY.secret, link_id, ts) == ours


@pytest.mark.parametrize("frame", [unsigned_heartbeat(), unsigned_command()])
def test_frame_signed_by_us_decodes_with_pymavlink_signature_check(frame: bytes) -> None:
    ts = timestamp_from_unix_s(NOW_UNIX_S)
    rx = pymavlink_receiver(KEY, ts)
    msg = rx.decode(bytearray(sign_frame(frame, KEY, 3, ts)))
    assert rx.signing.goodsig_count == 1 and msg.get_msgId() == frame[7]
    rx_wrong = pymavlink_receiver(OTHER, ts)
    with pytest.raises(mavlink2.MAVError, match="signature"):
        rx_wrong.decode(bytearray(sign_frame(frame, KEY, 3, ts + 1)))


def test_codec_decodes_signed_frames_and_keeps_their_bytes() -> None:
    signed = sign_frame(unsigned_heartbeat(), KEY, 0, 5)
    frames = MavlinkCodec().decode_frames(signed + sign_frame(unsigned_heartbeat(1), KEY, 0, 6))
    assert [f.raw for f in frames][0] == signed and len(frames) == 2


def test_wrong_key_and_tampered_bytes_are_bad_signatures() -> None:
    signed = sign_frame(unsigned_heartbeat(), KEY, 0, 1000)
    assert verify_frame(signed, OTHER) == (False, "bad_signature")
    for index in (4, 12, len(signed) - 13 - 2, len(signed) - 10, len(signed) - 1):  # seq, payload, crc, ts, sig
        tampered = bytearray(signed)
        tampered[index] ^= 0x01
        assert verify_frame(bytes(tampered), KEY) == (False, "bad_signature"), index
    assert verify_frame(unsigned_heartbeat(), KEY) == (False, "unsigned")
    assert verify_frame(signed[:-1], KEY) == (False, "malformed")
    assert verify_frame(b"\xfe\x09" + bytes(15), KEY) == (False, "malformed")


def test_replay_guard_per_stream_and_new_stream_window() -> None:
    guard = ReplayGuard()
    own = 10 * NEW_STREAM_WINDOW
    stream = (1, 1, 0)
    assert guard.check(stream, own - NEW_STREAM_WINDOW - 1, own) == "old_stream"
    assert guard.check(stream, own - NEW_STREAM_WINDOW, own) is None
    guard.accept(stream, own)
    assert guard.check(stream, own, own) == "replay"
    assert guard.check(stream, own - 1, own) == "replay"
    assert guard.check(stream, own + 1, own) is None
    assert guard.check((1, 1, 1), own, own) is None  # another link id is another stream
    assert guard.check((2, 1, 0), own, own) is None


@pytest.mark.parametrize("impl", ["gcs", "vehicle_sim"])
def test_link_signers_reject_each_reason_and_accept_genuine_frames(impl: str) -> None:
    ts0 = timestamp_from_unix_s(NOW_UNIX_S)
    if impl == "gcs":
        receiver = LinkSigner(KEY, require=True)
        check = lambda frame: receiver.authenticate(frame, NOW_UNIX_S)  # noqa: E731
    else:
        sim = simsign.VehicleSigner(SigningParams(key=KEY.secret), epoch_unix_s=NOW_UNIX_S)
        check = lambda frame: sim.check(frame, 0.0)  # noqa: E731
    genuine = sign_frame(unsigned_command(), KEY, 0, ts0)
    assert check(unsigned_command()) == "unsigned"
    assert check(sign_frame(unsigned_command(), OTHER, 0, ts0)) == "bad_signature"
    assert check(genuine) is None
    assert check(genuine) == "replay"
    assert check(sign_frame(unsigned_command(), KEY, 0, ts0 - 1)) == "replay"
    assert check(sign_frame(unsigned_command(), KEY, 0, ts0 + 1)) is None
    old = ts0 - NEW_STREAM_WINDOW - 100
    assert check(sign_frame(unsigned_command(), KEY, 9, old)) == "old_stream"  # link 9: a new stream
    # A forged frame does not move its stream on: the genuine next one still passes.
    assert check(sign_frame(unsigned_command(), OTHER, 0, ts0 + 100)) == "bad_signature"
    assert check(sign_frame(unsigned_command(), KEY, 0, ts0 + 2)) is None


def test_unsigned_accepted_without_require_but_wrong_signature_never() -> None:
    receiver = LinkSigner(KEY, require=False)
    assert receiver.authenticate(unsigned_heartbeat(), NOW_UNIX_S) is None
    assert receiver.counters["unsigned_accepted"] == 1
    assert receiver.authenticate(sign_frame(unsigned_heartbeat(), OTHER, 0, 10), NOW_UNIX_S) == "bad_signature"
    sim = simsign.VehicleSigner(SigningParams(key=KEY.secret, require=False))
    assert sim.check(unsigned_command(), 0.0) is None


def test_timestamps_increase_strictly_and_follow_the_clock_handed_in() -> None:
    assert timestamp_from_unix_s(MAVLINK_EPOCH_UNIX_S + 1.5) == 150_000
    assert timestamp_from_unix_s(0.0) == 0
    signer = LinkSigner(KEY)
    stamps = [signature_fields(signer.sign(unsigned_heartbeat(), NOW_UNIX_S))[1] for _ in range(3)]  # type: ignore[index]
    assert stamps == [stamps[0], stamps[0] + 1, stamps[0] + 2] and stamps[0] == timestamp_from_unix_s(NOW_UNIX_S)
    later = signature_fields(signer.sign(unsigned_heartbeat(), NOW_UNIX_S + 10.0))
    assert later is not None and later[1] == timestamp_from_unix_s(NOW_UNIX_S + 10.0)
    # An accepted peer timestamp ahead of ours moves ours on (the spec's rule).
    ahead = timestamp_from_unix_s(NOW_UNIX_S + 3600.0)
    assert signer.authenticate(sign_frame(unsigned_command(), KEY, 0, ahead), NOW_UNIX_S) is None
    assert signature_fields(signer.sign(unsigned_heartbeat(), NOW_UNIX_S))[1] == ahead + 1  # type: ignore[index]
    sim = simsign.VehicleSigner(SigningParams(key=KEY.secret), epoch_unix_s=NOW_UNIX_S)
    frames = sim.sign_all([unsigned_heartbeat(), unsigned_heartbeat(1)], 2.0)
    assert [signature_fields(f)[1] for f in frames] == [timestamp_from_unix_s(NOW_UNIX_S + 2.0) + i for i in (0, 1)]  # type: ignore[index]


def write_key(path: Path, data: bytes, mode: int = 0o600) -> Path:
    path.write_bytes(data)
    os.chmod(path, mode)
    return path


@pytest.mark.parametrize(("data", "fmt"), [
    (bytes(range(32)), "raw"),
    (bytes(range(32)).hex().encode() + b"\n", "hex"),
    (b"correct horse battery staple\n", "passphrase"),
])
def test_key_file_formats(tmp_path: Path, data: bytes, fmt: str) -> None:
    key = read_signing_key(write_key(tmp_path / "k", data))
    expected = hashlib.sha256(b"correct horse battery staple").digest() if fmt == "passphrase" else bytes(range(32))
    assert key.secret == expected and key.fmt == fmt
    assert simsign.load_key_file(tmp_path / "k") == expected
    assert expected.hex() not in repr(key)


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604])
def test_key_file_readable_by_others_is_refused_naming_path_and_fix(tmp_path: Path, mode: int) -> None:
    path = write_key(tmp_path / "fleet.key", b"passphrase\n", mode)
    with pytest.raises(SigningKeyError, match=r"chmod 600") as info:
        read_signing_key(path)
    assert str(path) in str(info.value)
    with pytest.raises(ValueError, match=r"chmod 600"):
        simsign.load_key_file(path)


def test_key_file_0600_accepted_missing_and_empty_refused(tmp_path: Path) -> None:
    assert read_signing_key(write_key(tmp_path / "ok", b"pass\n", 0o600)).fmt == "passphrase"
    assert read_signing_key(write_key(tmp_path / "ro", b"pass\n", 0o400)).fmt == "passphrase"
    with pytest.raises(SigningKeyError, match="does not exist"):
        read_signing_key(tmp_path / "missing")
    with pytest.raises(SigningKeyError, match="empty"):
        read_signing_key(write_key(tmp_path / "empty", b"\n"))


def test_sign_all_matches_sign_frame_with_consecutive_timestamps() -> None:
    signer = LinkSigner(KEY, link_id=4)
    frames = [unsigned_heartbeat(i) for i in range(3)] + [unsigned_command()]
    ts0 = timestamp_from_unix_s(NOW_UNIX_S)
    out = signer.sign_all(frames, NOW_UNIX_S)
    assert out == [sign_frame(f, KEY, 4, ts0 + i) for i, f in enumerate(frames)]
    assert signer.timestamp == ts0 + 3 and signer.counters["signed"] == 4
    again = signer.sign_all(frames[:1], NOW_UNIX_S)  # the clock has not moved: still increasing
    assert signature_fields(again[0]) == (4, ts0 + 4)
    with pytest.raises(ValueError, match="whole MAVLink 2 frame"):
        sign_frame(frames[0] + frames[1], KEY, 0, 1)
