"""MAVLink 2 message signing for the simulated vehicles (the spec as ``gcs.mavlink.signing`` has it;
vehicle_sim does not import gcs, and tests check both against pymavlink's implementation). The
bytes (signing a frame, checking a signature) are ``mavwire.sign``'s, shared with the ground side.

A signed frame carries incompatibility flag 0x01 and, after its CRC, link_id (1 byte), a 48-bit
timestamp (10 us units since 2015-01-01 UTC) and SHA-256(key + frame up to the timestamp)[:6].
``VehicleSigner`` signs every frame a vehicle sends and authenticates every frame it receives:
with ``require`` an unsigned frame is rejected ('unsigned'); a wrong signature ('bad_signature'),
a timestamp not above its (system, component, link) stream's last ('replay') or a new stream more
than a minute behind the vehicle's own timestamp ('old_stream') always are.

Key files: 32 raw bytes, 64 hex digits, or a passphrase (key = SHA-256 of it, as MAVProxy and
QGroundControl derive it); a file readable by group or others is refused (``chmod 600``).
"""

from __future__ import annotations

import hashlib
import stat
import string
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from mavwire import (
    IFLAG_SIGNED,
    MIN_FRAME_LEN_V2,
    SIGNATURE_LEN,
    STX_V2,
    sign_frame,
    signature_fields,
    signature_matches,
)
from mavwire.sign import MAVLINK_EPOCH_UNIX_S, NEW_STREAM_WINDOW, TIMESTAMP_UNITS_PER_S
from vehicle_sim.params import SigningParams

__all__ = ["DEFAULT_EPOCH_UNIX_S", "KEY_LEN", "VehicleSigner", "key_from_bytes", "load_key_file", "sign_frame",
           "timestamp_from_unix_s"]

KEY_LEN = 32
DEFAULT_EPOCH_UNIX_S = 1_767_225_600.0
"""Unix time at vehicle time 0 unless the runner sets the real one (2026-01-01T00:00:00Z)."""


def key_from_bytes(data: bytes) -> bytes:
    """The 32-byte secret of a key file's contents (raw, hex or passphrase); ValueError if none."""
    if len(data) == KEY_LEN:
        return bytes(data)
    text = data.strip()
    if len(text) == 2 * KEY_LEN and all(chr(c) in string.hexdigits for c in text):
        return bytes.fromhex(text.decode("ascii"))
    try:
        passphrase = data.decode("utf-8").rstrip("\r\n")
    except UnicodeDecodeError:
        raise ValueError("not 32 raw bytes, 64 hex digits or a UTF-8 passphrase") from None
    if not passphrase.strip():
        raise ValueError("empty key file")
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def load_key_file(path: str | Path) -> bytes:
    """The secret in ``path``; ValueError naming the path (missing, group/world readable, empty)."""
    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise ValueError(f"signing key file {p}: cannot open ({exc.strerror or exc})") from None
    if st.st_mode & 0o077:
        raise ValueError(f"signing key file {p} is readable by group or others "
                         f"(mode {stat.S_IMODE(st.st_mode):04o}); run 'chmod 600 {p}'")
    try:
        return key_from_bytes(p.read_bytes())
    except (OSError, ValueError) as exc:
        raise ValueError(f"signing key file {p}: {exc}") from None


def timestamp_from_unix_s(unix_s: float) -> int:
    return max(0, int((unix_s - MAVLINK_EPOCH_UNIX_S) * TIMESTAMP_UNITS_PER_S))


@dataclass
class VehicleSigner:
    """Signing state of one vehicle: its timestamp, the streams it has accepted, counters.

    Times passed in are the vehicle's caller clock (``now_s``); signing time is
    ``epoch_unix_s + now_s * unix_s_per_s`` Unix seconds (a fixed date at the vehicle clock's pace
    in virtual time; the UDP runner sets the wall clock's date and pace), as 10 us units since
    2015, never decreasing."""

    params: SigningParams
    epoch_unix_s: float = DEFAULT_EPOCH_UNIX_S
    unix_s_per_s: float = 1.0
    timestamp: int = 0
    streams: dict[tuple[int, int, int], int] = field(default_factory=dict)
    counters: Counter[str] = field(default_factory=Counter)

    def sign_all(self, frames: list[bytes], now_s: float) -> list[bytes]:
        """Each frame (one MAVLink 2 frame each) signed with the next timestamp."""
        ts = max(self.timestamp, timestamp_from_unix_s(self.epoch_unix_s + now_s * self.unix_s_per_s) - 1)
        key, link_id = self.params.key, self.params.link_id
        out = []
        for frame in frames:
            ts += 1
            out.append(sign_frame(frame, key, link_id, ts))
        self.timestamp = ts
        self.counters["signed"] += len(frames)
        return out

    def check(self, frame: bytes, now_s: float) -> str | None:
        """None to accept ``frame`` (its exact bytes), else why it is rejected (counted)."""
        reason = self._reason(frame, now_s)
        self.counters[reason or "verified"] += 1
        return reason

    def _reason(self, frame: bytes, now_s: float) -> str | None:
        if len(frame) < MIN_FRAME_LEN_V2 or frame[0] != STX_V2 or not frame[2] & IFLAG_SIGNED:
            return "unsigned" if self.params.require else None
        if len(frame) != MIN_FRAME_LEN_V2 + frame[1] + SIGNATURE_LEN:
            return "bad_signature"
        if not signature_matches(frame, self.params.key):
            return "bad_signature"
        link_id, ts = signature_fields(frame)
        stream = (frame[5], frame[6], link_id)
        last = self.streams.get(stream)
        if last is None:
            own = max(self.timestamp, timestamp_from_unix_s(self.epoch_unix_s + now_s * self.unix_s_per_s))
            if ts + NEW_STREAM_WINDOW < own:
                return "old_stream"
        elif ts <= last:
            return "replay"
        self.streams[stream] = ts
        if ts > self.timestamp:
            self.timestamp = ts
        return None
