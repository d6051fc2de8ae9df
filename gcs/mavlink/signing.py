"""MAVLink 2 message signing, pure: keys, sign/verify one frame, replay protection, timestamps.

The MAVLink 2 signing spec (mavlink.io, "Message Signing"): a signed frame has incompatibility flag
0x01 and 13 bytes after its CRC::

    link_id (1) | timestamp (6, little endian, 10 us units since 2015-01-01 UTC) | signature (6)
    signature = SHA-256(secret_key (32) + header + payload + CRC + link_id + timestamp)[:6]

The CRC is computed over the header *with* the signed flag set, so signing an unsigned frame
rewrites byte 2 and the CRC. Replay protection is per stream (system id, component id, link id):
a timestamp must be strictly greater than the last accepted one of its stream, and a stream seen
for the first time must not be more than one minute older than the receiver's own timestamp.
Unlike pymavlink, a stream's timestamp advances only once the signature has been checked, so a
forged frame cannot push a genuine stream into "replay".

Key file contents (``SigningKey.from_bytes``; ``gcs.config.files.read_signing_key`` reads the
file), the formats MAVProxy, QGroundControl and Mission Planner produce or accept:

- exactly 32 bytes: the raw secret key;
- 64 hexadecimal digits (surrounding whitespace and a trailing newline allowed): the key in hex;
- anything else: a passphrase (UTF-8, the trailing line ending removed), the key being
  SHA-256(passphrase) as MAVProxy's ``signing setup PASSPHRASE`` and QGC derive it. A passphrase
  of exactly 32 bytes with no newline reads as a raw key: end the file with a newline.

Nothing here reads a file or a clock: timestamps come from ``timestamp_from_unix_s(now)`` with
the caller's time.
"""

from __future__ import annotations

import hashlib
import string
from collections import Counter
from dataclasses import dataclass, field

from mavwire import CRC_EXTRA, IFLAG_SIGNED, frame_len_v2, signature_matches
from mavwire import sign_frame as _sign
from mavwire import signature_fields as _signature_tail
from mavwire.sign import MAVLINK_EPOCH_UNIX_S, NEW_STREAM_WINDOW, TIMESTAMP_MAX, TIMESTAMP_UNITS_PER_S

KEY_LEN = 32

REASONS = ("unsigned", "bad_signature", "replay", "old_stream", "malformed")
"""Why a frame is rejected: no signature; a signature that does not match the key (wrong key or
tampered bytes); a timestamp not above its stream's last one; a new stream's timestamp more than a
minute behind ours; not a whole MAVLink 2 frame."""


@dataclass(frozen=True)
class SigningKey:
    """A 32-byte MAVLink signing secret; ``fmt`` says how it was read. The repr hides the secret."""

    secret: bytes = field(repr=False)
    fmt: str = "raw"

    def __post_init__(self) -> None:
        if len(self.secret) != KEY_LEN:
            raise ValueError(f"a signing key is {KEY_LEN} bytes, got {len(self.secret)}")

    @classmethod
    def from_passphrase(cls, passphrase: str) -> SigningKey:
        """SHA-256 of the UTF-8 passphrase (MAVProxy ``signing setup``, QGroundControl)."""
        if not passphrase:
            raise ValueError("empty passphrase")
        return cls(hashlib.sha256(passphrase.encode("utf-8")).digest(), "passphrase")

    @classmethod
    def from_bytes(cls, data: bytes) -> SigningKey:
        """A key file's contents: 32 raw bytes, 64 hex digits, or a passphrase (module docstring)."""
        if len(data) == KEY_LEN:
            return cls(bytes(data), "raw")
        text = data.strip()
        if len(text) == 2 * KEY_LEN and all(chr(c) in string.hexdigits for c in text):
            return cls(bytes.fromhex(text.decode("ascii")), "hex")
        try:
            passphrase = data.decode("utf-8").rstrip("\r\n")
        except UnicodeDecodeError:
            raise ValueError(f"not 32 raw bytes, 64 hex digits or a UTF-8 passphrase ({len(data)} bytes)") from None
        if not passphrase.strip():
            raise ValueError("the file is empty (expected 32 raw bytes, 64 hex digits or a passphrase)")
        return cls.from_passphrase(passphrase)


def timestamp_from_unix_s(unix_s: float) -> int:
    """The signing timestamp (10 us units since 2015-01-01 UTC) of a Unix time in seconds."""
    ts = int((unix_s - MAVLINK_EPOCH_UNIX_S) * TIMESTAMP_UNITS_PER_S)
    return min(max(ts, 0), TIMESTAMP_MAX)


def frame_length(frame: bytes) -> int | None:
    """Length a MAVLink 2 frame at the start of ``frame`` claims (with its signature), or None."""
    return frame_len_v2(frame)


def signature_fields(frame: bytes) -> tuple[int, int] | None:
    """(link_id, timestamp) of a signed frame, None if it is not one whole signed frame."""
    if frame_length(frame) != len(frame) or not frame[2] & IFLAG_SIGNED:
        return None
    return _signature_tail(frame)


def sign_frame(frame: bytes, key: SigningKey, link_id: int, timestamp: int) -> bytes:
    """``frame`` (one MAVLink 2 frame, signed or not) signed with ``key`` at ``timestamp``.

    Sets the signed flag, recomputes the CRC (it covers the flag) and appends the 13 bytes;
    an existing signature is replaced. Raises ValueError for anything but one whole v2 frame."""
    n = frame_length(frame)
    if n is None or n != len(frame):
        raise ValueError(f"not one whole MAVLink 2 frame ({len(frame)} bytes)")
    if not 0 <= link_id <= 255 or not 0 <= timestamp <= TIMESTAMP_MAX:
        raise ValueError(f"link_id {link_id} or timestamp {timestamp} out of range")
    if (frame[7] | frame[8] << 8 | frame[9] << 16) not in CRC_EXTRA:
        raise ValueError(f"unknown message id {frame[7] | frame[8] << 8 | frame[9] << 16}")
    return _sign(frame, key.secret, link_id, timestamp)


def verify_frame(frame: bytes, key: SigningKey) -> tuple[bool, str]:
    """Whether ``frame``'s signature is ``key``'s: (True, 'ok') or (False, reason).

    Reasons: 'malformed' (not one whole v2 frame), 'unsigned', 'bad_signature'. The CRC is the
    decoder's business; timestamps are :class:`ReplayGuard`'s."""
    n = frame_length(frame)
    if n is None or n != len(frame):
        return False, "malformed"
    if not frame[2] & IFLAG_SIGNED:
        return False, "unsigned"
    if not signature_matches(frame, key.secret):
        return False, "bad_signature"
    return True, "ok"


class ReplayGuard:
    """Per-stream last accepted timestamps, keyed (system id, component id, link id)."""

    def __init__(self) -> None:
        self.last: dict[tuple[int, int, int], int] = {}

    def check(self, stream: tuple[int, int, int], timestamp: int, own_timestamp: int) -> str | None:
        """None if ``timestamp`` is acceptable on ``stream``, else 'replay' or 'old_stream'."""
        last = self.last.get(stream)
        if last is None:
            return "old_stream" if timestamp + NEW_STREAM_WINDOW < own_timestamp else None
        return "replay" if timestamp <= last else None

    def accept(self, stream: tuple[int, int, int], timestamp: int) -> None:
        """Record ``timestamp`` as the stream's last (call once the signature is verified)."""
        self.last[stream] = timestamp


@dataclass
class LinkSigner:
    """One endpoint's signing state: signs what it sends, authenticates what it receives.

    ``timestamp`` is the last one used or accepted; each signed frame gets
    ``max(timestamp + 1, timestamp_from_unix_s(now_unix_s))`` (strictly increasing, and never
    behind an accepted peer: the spec's rules). ``require``: unsigned frames are rejected;
    without it they pass (counted ``unsigned_accepted``), a wrongly signed one never does.
    """

    key: SigningKey
    link_id: int = 0
    require: bool = True
    timestamp: int = 0
    guard: ReplayGuard = field(default_factory=ReplayGuard)
    counters: Counter[str] = field(default_factory=Counter)

    def next_timestamp(self, now_unix_s: float) -> int:
        ts = max(self.timestamp + 1, timestamp_from_unix_s(now_unix_s))
        self.timestamp = ts
        return ts

    def sign(self, frame: bytes, now_unix_s: float) -> bytes:
        """``frame`` signed with the next timestamp."""
        self.counters["signed"] += 1
        return sign_frame(frame, self.key, self.link_id, self.next_timestamp(now_unix_s))

    def sign_all(self, frames: list[bytes], now_unix_s: float) -> list[bytes]:
        """Each frame (one MAVLink 2 frame our encoders built) signed, timestamps consecutive."""
        ts = max(self.timestamp, timestamp_from_unix_s(now_unix_s) - 1)
        secret, link_id = self.key.secret, self.link_id
        out = []
        for frame in frames:
            ts += 1
            out.append(_sign(frame, secret, link_id, ts))
        self.timestamp = ts
        self.counters["signed"] += len(frames)
        return out

    def authenticate(self, frame: bytes, now_unix_s: float) -> str | None:
        """None if ``frame`` (one whole v2 frame) is to be accepted, else the rejection reason."""
        if len(frame) > 2 and not frame[2] & IFLAG_SIGNED:
            if self.require:
                self.counters["unsigned"] += 1
                return "unsigned"
            self.counters["unsigned_accepted"] += 1
            return None
        ok, reason = verify_frame(frame, self.key)
        if not ok:
            self.counters[reason] += 1
            return reason
        link_id, ts = _signature_tail(frame)
        stream = (frame[5], frame[6], link_id)
        own = max(self.timestamp, timestamp_from_unix_s(now_unix_s))
        reason_ts = self.guard.check(stream, ts, own)
        if reason_ts is not None:
            self.counters[reason_ts] += 1
            return reason_ts
        self.guard.accept(stream, ts)
        if ts > self.timestamp:
            self.timestamp = ts
        self.counters["verified"] += 1
        return None
