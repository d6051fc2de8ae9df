"""A seeded MAVLink datagram fuzzer (pure): random bytes, mutated valid frames, floods.

Used by the bad-input tests and ``benchmarks/fuzz_links.py`` against the service's and the
simulator's UDP ports. ``MavlinkFuzzer(seed).datagrams(n)`` yields ``n`` datagrams, each one of:

- ``random``: 1..300 random bytes (sometimes starting with a MAVLink magic byte);
- ``bad_crc`` / ``truncated`` / ``bad_length`` / ``unknown_id`` / ``flipped``: a valid MAVLink 1
  or 2 frame (heartbeat, COMMAND_LONG arm / set mode / takeoff, SET_POSITION_TARGET, PARAM_SET,
  BATTERY_STATUS, GLOBAL_POSITION_INT, MISSION_ITEM...) with its checksum broken, cut short, its
  length byte wrong, its message id set to one no dialect knows, or bytes flipped;
- ``concatenated``: several of the above back to back in one datagram (a flood in one packet);
- ``benign``: an intact frame that must change nothing (a heartbeat or telemetry of a system id
  outside the fleet, a PARAM_REQUEST_READ).

Apart from the benign ones no datagram holds a frame with a valid checksum (each is checked with
pymavlink's parser and redrawn in the rare case a mutation left one intact), so a correct
receiver changes no state. The same seed gives the same datagrams.
"""

from __future__ import annotations

import random
import struct
from collections import Counter
from collections.abc import Iterator
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from mavwire import CRC_EXTRA, IFLAG_SIGNED, SIGNATURE_LEN, STX_V1, STX_V2

_KINDS = ("random", "bad_crc", "truncated", "bad_length", "unknown_id", "flipped", "concatenated", "benign")
_WEIGHTS = (15, 20, 15, 10, 10, 15, 5, 10)
UNKNOWN_V1_IDS = tuple(i for i in range(256) if i not in CRC_EXTRA)
"""Message ids (0..255) the ardupilotmega dialect does not define."""
STRANGER_SYSTEM_ID = 201
"""The system id of the benign frames: outside every fleet the tests fly."""


def _frames(system_id: int, target_system: int, mavlink1: bool) -> list[bytes]:
    """Valid frames from ``system_id`` (commands aimed at ``target_system``)."""
    mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=1)
    t = target_system
    msgs: list[Any] = [
        mav.heartbeat_encode(2, 3, 0, 4, 3, 3),
        mav.command_long_encode(t, 1, 400, 0, 1.0, 21196.0, 0, 0, 0, 0, 0),  # arm (forced)
        mav.command_long_encode(t, 1, 176, 0, 1.0, 4.0, 0, 0, 0, 0, 0),  # set mode GUIDED
        mav.command_long_encode(t, 1, 22, 0, 0, 0, 0, 0, 0, 0, 10.0),  # take off
        mav.set_mode_encode(t, 1, 4),
        mav.set_position_target_local_ned_encode(0, t, 1, 1, 0b110111000111, 0, 0, 0, 5.0, 5.0, -1.0,
                                                 0, 0, 0, 0, 0),
        mav.param_set_encode(t, 1, b"SYSID_THISMAV", 77.0, 9),
        mav.battery_status_encode(0, 0, 1, 2500, [4000, 4000, 4000] + [65535] * 7, -1, -1, -1, 50),
        mav.global_position_int_encode(1000, 473977000, 85456000, 500, 2000, 0, 0, 0, 0),
        mav.mission_item_int_encode(t, 1, 0, 3, 16, 0, 1, 0, 0, 0, 0, 473977000, 85456000, 10.0),
    ]
    return [m.pack(mav, force_mavlink1=mavlink1) for m in msgs]


class MavlinkFuzzer:
    """Seeded bad-input generator; ``counts`` tallies the kinds produced."""

    def __init__(self, seed: int, fleet_system_ids: tuple[int, ...] = (1, 2, 3), gcs_system_id: int = 255) -> None:
        self.rng = random.Random(seed)
        self.seeds: list[bytes] = []
        for mavlink1 in (False, True):
            for sid in (*fleet_system_ids, gcs_system_id):
                for target in fleet_system_ids:
                    self.seeds += _frames(sid, target, mavlink1)
        self.benign: list[bytes] = []
        stranger = mavlink2.MAVLink(None, srcSystem=STRANGER_SYSTEM_ID, srcComponent=1)
        self.benign.append(stranger.heartbeat_encode(2, 3, 0, 4, 3, 3).pack(stranger))
        self.benign.append(stranger.global_position_int_encode(10, 1, 1, 1, 1, 0, 0, 0, 0).pack(stranger))
        self.benign.append(stranger.param_request_read_encode(fleet_system_ids[0], 1, b"SYSID_THISMAV", -1).pack(stranger))
        self.counts: Counter[str] = Counter()

    def _valid_frames(self, data: bytes) -> bool:
        """Whether pymavlink (MAVLink 1 and 2, every dialect message) finds a valid frame in ``data``."""
        parser = mavlink2.MAVLink(None)
        parser.robust_parsing = True
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - a parser that chokes found nothing valid
            return False
        # an id the dialect does not define comes back as UNKNOWN_<id>: nobody can act on it
        return any(m.get_type() != "BAD_DATA" and not m.get_type().startswith("UNKNOWN") for m in msgs)

    def datagrams(self, n: int) -> Iterator[bytes]:
        """``n`` datagrams (see the module docstring)."""
        rng, choices = self.rng, self.rng.choices
        kinds = choices(_KINDS, _WEIGHTS, k=n)
        check = self._valid_frames
        for kind in kinds:
            self.counts[kind] += 1
            if kind == "benign":
                yield rng.choice(self.benign)
                continue
            while True:
                if kind == "concatenated":
                    data = b"".join(self._one(rng.choice(_KINDS[:6]), rng) for _ in range(rng.randint(2, 6)))
                else:
                    data = self._one(kind, rng)
                if not check(data):  # a mutation that left a frame valid (1 in ~10^4): draw again
                    break
                self.counts["redrawn"] += 1
            yield data

    def _one(self, kind: str, rng: random.Random) -> bytes:
        if kind == "random":
            head = bytes([rng.choice((STX_V1, STX_V2))]) if rng.random() < 0.5 else b""
            return head + rng.randbytes(rng.randint(1, 300))
        frame = bytearray(rng.choice(self.seeds))
        v2 = frame[0] == STX_V2
        if kind == "bad_crc":  # the checksum's high byte
            frame[-1 if not v2 or not frame[2] & IFLAG_SIGNED else -1 - SIGNATURE_LEN] ^= rng.randint(1, 255)
        elif kind == "truncated":
            del frame[rng.randint(1, len(frame) - 1):]
        elif kind == "bad_length":
            frame[1] = (frame[1] + rng.randint(1, 255)) & 0xFF
        elif kind == "unknown_id":
            if v2:
                frame[7:10] = struct.pack("<I", rng.randint(60000, 0xFFFFFF))[:3]
            else:
                frame[5] = rng.choice(UNKNOWN_V1_IDS)
        else:  # flipped: 1..4 distinct bytes after the magic byte
            for i in rng.sample(range(1, len(frame)), min(len(frame) - 1, rng.randint(1, 4))):
                frame[i] ^= 1 << rng.randint(0, 7)
        return bytes(frame)
