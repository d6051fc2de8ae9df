"""Sans-I/O parameter client: read (PARAM_REQUEST_READ -> PARAM_VALUE), set (PARAM_SET -> the
PARAM_VALUE echo) and verify by a read-back, with timeouts and retries in mission time.

A job per (vehicle, parameter). ``ensure(system_id, name, wanted, now_s)``: read; if the value read
is the one wanted the job is VERIFIED at once, else PARAM_SET, then a fresh PARAM_REQUEST_READ
whose answer decides: VERIFIED, or MISMATCH (the vehicle holds another value: it refused, clamped
or someone else set it). A read-back that differs sets and reads again: MISMATCH needs
``MISMATCH_READS`` differing read-backs in a row (a reordered PARAM_SET applied after its read-back,
or a duplicated PARAM_VALUE from before the set, carries the old value, and one such frame must not
refuse a vehicle its launch). ``read(system_id, name, now_s)`` only reads. A request without an
answer within ``timeout_s`` is sent again, ``retries`` times, then the job ends TIMEOUT.

Wire values follow the firmware (``ParamEncoding``): ArduPilot sends every parameter as the float
of its value; PX4 sends integer parameters bytewise (the int32's bits in param_value's float, as
PX4's ``param_value`` and ``vehicle_sim.autopilot.personality.Personality.encode_param`` do).
Pure: no clock, no I/O; ``handle_message`` and ``poll`` are handed ``now_s``, ``take_outbox`` gives
``[(system_id, datagram)]``.
"""

from __future__ import annotations

import enum
import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass

from gcs.mavlink.codec import MavlinkCodec
from gcs.mavlink.messages import Message, ParamValue

MAV_PARAM_TYPE_UINT8, MAV_PARAM_TYPE_INT8, MAV_PARAM_TYPE_UINT16, MAV_PARAM_TYPE_INT16 = 1, 2, 3, 4
MAV_PARAM_TYPE_UINT32, MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32 = 5, 6, 9
_INTEGER_TYPES = frozenset({MAV_PARAM_TYPE_UINT8, MAV_PARAM_TYPE_INT8, MAV_PARAM_TYPE_UINT16,
                            MAV_PARAM_TYPE_INT16, MAV_PARAM_TYPE_UINT32, MAV_PARAM_TYPE_INT32})
MISMATCH_READS = 3
"""Differing read-backs in a row that make a MISMATCH."""
REAL_REL_TOL = 1e-6
"""Relative tolerance of a REAL32 read-back (float32 keeps ~7 digits)."""


@dataclass(frozen=True, slots=True)
class ParamEncoding:
    """How one firmware puts values in PARAM_VALUE / PARAM_SET: the MAV_PARAM_TYPE of each
    parameter the ground side sets, and whether integers go bytewise (PX4)."""

    types: Mapping[str, int]
    bytewise_ints: bool

    def param_type(self, name: str) -> int:
        """MAV_PARAM_TYPE of ``name``; KeyError naming it when this firmware has no such parameter."""
        if name not in self.types:
            raise KeyError(f"no parameter {name!r} in this firmware's table")
        return self.types[name]

    def is_integer(self, name: str) -> bool:
        return self.param_type(name) in _INTEGER_TYPES

    def encode(self, name: str, value: float) -> float:
        """Value -> param_value on the wire."""
        if not self.is_integer(name):
            return float(value)
        iv = round(value)
        if self.bytewise_ints:
            return float(struct.unpack("<f", struct.pack("<i", iv))[0])
        return float(iv)

    def decode(self, name: str, wire_value: float) -> float:
        """param_value on the wire -> value (NaN stays NaN: a bytewise int may look like one)."""
        if self.is_integer(name) and self.bytewise_ints:
            return float(struct.unpack("<i", struct.pack("<f", wire_value))[0])
        return float(wire_value)

    def same(self, name: str, a: float, b: float) -> bool:
        """Whether two values are equal as this parameter stores them."""
        if not (math.isfinite(a) and math.isfinite(b)):
            return False
        if self.is_integer(name):
            return round(a) == round(b)
        return math.isclose(a, b, rel_tol=REAL_REL_TOL, abs_tol=1e-6)


class ParamOutcome(enum.Enum):
    PENDING = "pending"
    VERIFIED = "verified"     # ensure: the read-back equals the value wanted
    READ = "read"             # read: a value came back
    MISMATCH = "mismatch"     # ensure: the read-back differs
    TIMEOUT = "timeout"       # no answer after the retries


@dataclass
class ParamJob:
    """One read or ensure of one parameter of one vehicle. ``read_value``: the last value read."""

    system_id: int
    name: str
    wanted: float | None
    outcome: ParamOutcome = ParamOutcome.PENDING
    stage: str = "read"               # read -> set -> verify (ensure); read (read)
    initial_value: float | None = None
    read_value: float | None = None
    attempts: int = 0
    deadline_s: float = 0.0
    differing_reads: int = 0

    @property
    def done(self) -> bool:
        return self.outcome is not ParamOutcome.PENDING


class ParamClient:
    """Parameter jobs of every vehicle (see the module docstring). ``encodings`` by system id."""

    def __init__(self, codec: MavlinkCodec, encodings: Mapping[int, ParamEncoding],
                 timeout_s: float = 1.0, retries: int = 3) -> None:
        if timeout_s <= 0.0 or retries < 0:
            raise ValueError("timeout_s must be > 0 and retries >= 0")
        self.codec = codec
        self.encodings = dict(encodings)
        self.timeout_s = timeout_s
        self.retries = retries
        self._jobs: dict[tuple[int, str], ParamJob] = {}
        self._outbox: list[tuple[int, bytes]] = []

    def ensure(self, system_id: int, name: str, wanted: float, now_s: float) -> ParamJob:
        """Read, set if different, verify by read-back."""
        return self._start(ParamJob(system_id, name, float(wanted)), now_s)

    def read(self, system_id: int, name: str, now_s: float) -> ParamJob:
        return self._start(ParamJob(system_id, name, None), now_s)

    def _start(self, job: ParamJob, now_s: float) -> ParamJob:
        self.encodings[job.system_id].param_type(job.name)  # KeyError now, not on the wire
        self._jobs[(job.system_id, job.name)] = job
        self._send(job, now_s)
        return job

    def _send(self, job: ParamJob, now_s: float) -> None:
        job.attempts += 1
        job.deadline_s = now_s + self.timeout_s
        if job.stage == "set":
            assert job.wanted is not None
            enc = self.encodings[job.system_id]
            data = self.codec.encode_param_set(job.system_id, job.name, enc.encode(job.name, job.wanted),
                                               enc.param_type(job.name))
        else:
            data = self.codec.encode_param_request_read(job.system_id, job.name)
        self._outbox.append((job.system_id, data))

    def handle_message(self, message: Message, now_s: float) -> ParamJob | None:
        """Fold in a PARAM_VALUE; the job it finished, if any."""
        if not isinstance(message, ParamValue):
            return None
        job = self._jobs.get((message.system_id, message.name))
        if job is None or job.done:
            return None
        value = self.encodings[job.system_id].decode(job.name, message.value)
        job.read_value = value
        if job.wanted is None:
            return self._finish(job, ParamOutcome.READ)
        same = self.encodings[job.system_id].same(job.name, value, job.wanted)
        if job.stage == "read":
            job.initial_value = value
            if same:
                return self._finish(job, ParamOutcome.VERIFIED)
            job.stage, job.attempts = "set", 0
            self._send(job, now_s)
            return None
        if job.stage == "set":  # the echo: read back once more, on its own request
            job.stage, job.attempts = "verify", 0
            self._send(job, now_s)
            return None
        if same:
            return self._finish(job, ParamOutcome.VERIFIED)
        job.differing_reads += 1
        if job.differing_reads >= MISMATCH_READS:
            return self._finish(job, ParamOutcome.MISMATCH)
        job.stage, job.attempts = "set", 0
        self._send(job, now_s)
        return None

    def poll(self, now_s: float) -> list[ParamJob]:
        """Resend what timed out; the jobs that ran out of retries (TIMEOUT)."""
        failed = []
        for job in self._jobs.values():
            if job.done or now_s < job.deadline_s:
                continue
            if job.attempts > self.retries:
                failed.append(self._finish(job, ParamOutcome.TIMEOUT))
            else:
                self._send(job, now_s)
        return failed

    def _finish(self, job: ParamJob, outcome: ParamOutcome) -> ParamJob:
        job.outcome = outcome
        return job

    def take_outbox(self) -> list[tuple[int, bytes]]:
        out, self._outbox = self._outbox, []
        return out
