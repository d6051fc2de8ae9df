"""Per-source budgets in the receive path: what a datagram from a stranger may cost.

A *stranger* is any source no slot is bound or pinned to (``Fleet.trusted_sources``); the
vehicles' own sources skip this gate. A stranger's datagram is judged on its MAVLink header
alone, before any CRC or decoding, and dropped (counted, never an event) when:

- it does not start with a MAVLink frame (``stranger_malformed``);
- its first frame's system id is none of the fleet's (``stranger_unknown_system``): a spray of
  random ids costs a dict lookup each (signing, if on, judges the frames admitted);
- its source's token bucket is empty (``stranger_over_budget``): each stranger address may have
  ``rate_per_s`` datagrams a second decoded (``burst`` at once), and all strangers together
  ``total_rate_per_s``; at most ``max_sources`` addresses get their own bucket (idle ones are
  forgotten), the rest share one.
- A lone HEARTBEAT (a datagram that is exactly one HEARTBEAT frame, by its header's length)
  has a budget reserved for it on top (``heartbeat_rate_per_s`` per address,
  ``heartbeat_total_rate_per_s`` for all), used first: slot binding (``gcs.station.binding``) needs a
  vehicle's 1 Hz heartbeats, and an unbound vehicle that streams more than ``rate_per_s`` (stock
  PX4 SITL sends over 400 datagrams a second) would otherwise see most of them crowded out by
  its own telemetry and never earn its slot.

The budgets run on ``budget_s = now_s * seconds_per_mission_s`` (the service sets the wall seconds
a mission second takes, so that the decoding work bounded is CPU work whatever the speedup).

``Intake`` is the whole receive path in front of the station: a datagram (or a byte stream's
chunk) from a source to the frames the station takes in, through the gate and, with signing on,
the signature check; each rejection is counted exactly and logged at most once a second per class
(``flood``: the gate's drops, ``signing``; ``gcs.station.rejections``). Pure: no I/O, no clock.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Hashable
from typing import Any

from gcs.mavlink.codec import Frame, MavlinkCodec, MavlinkStreamDecoder
from gcs.mavlink.signing import LinkSigner
from gcs.station.rejections import RejectionLimiter

MAVLINK1_MAGIC, MAVLINK2_MAGIC = 0xFE, 0xFD
STRANGER_RATE_PER_S = 200.0
STRANGER_BURST = 400.0
STRANGERS_TOTAL_RATE_PER_S = 2000.0
MAX_STRANGER_SOURCES = 256
HEARTBEAT_RATE_PER_S = 10.0
"""A stranger's lone HEARTBEATs decoded a second: a vehicle's 1 Hz at up to 10x speedup."""
HEARTBEAT_BURST = 20.0
HEARTBEATS_TOTAL_RATE_PER_S = 500.0
HEARTBEAT_MSG_ID = 0


class TokenBucket:
    """``rate_per_s`` tokens a second up to ``burst``; ``take(t_s)`` spends one if there is one."""

    __slots__ = ("rate_per_s", "burst", "tokens", "t_s")

    def __init__(self, rate_per_s: float, burst: float, t_s: float) -> None:
        self.rate_per_s, self.burst, self.tokens, self.t_s = rate_per_s, burst, burst, t_s

    def take(self, t_s: float) -> bool:
        if t_s > self.t_s:
            self.tokens = min(self.burst, self.tokens + (t_s - self.t_s) * self.rate_per_s)
            self.t_s = t_s
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


def is_lone_heartbeat(data: bytes) -> bool:
    """Whether ``data`` is exactly one HEARTBEAT frame (by its header: the id and the length)."""
    if len(data) >= 12 and data[0] == MAVLINK2_MAGIC:
        signature = 13 if data[2] & 0x01 else 0
        return len(data) == 12 + data[1] + signature and data[7] == data[8] == data[9] == HEARTBEAT_MSG_ID
    if len(data) >= 8 and data[0] == MAVLINK1_MAGIC:
        return len(data) == 8 + data[1] and data[5] == HEARTBEAT_MSG_ID
    return False


def header_system_id(data: bytes) -> int | None:
    """System id of the MAVLink frame ``data`` starts with; None if it starts with none."""
    if len(data) >= 10 and data[0] == MAVLINK2_MAGIC:
        return data[5]
    if len(data) >= 6 and data[0] == MAVLINK1_MAGIC:
        return data[3]
    return None


class SourceBuckets:
    """A token bucket per source address, at most ``max_sources`` of them (idle ones forgotten),
    the rest sharing one."""

    def __init__(self, rate_per_s: float, burst: float, max_sources: int) -> None:
        self.rate_per_s, self.burst, self.max_sources = rate_per_s, burst, max_sources
        self.buckets: dict[Hashable, TokenBucket] = {}
        self._shared: TokenBucket | None = None
        self._pruned_s = -1e300

    def take(self, source: Hashable, t_s: float) -> bool:
        """Spend one of ``source``'s tokens at ``t_s`` (budget seconds) if it has one."""
        return self._bucket(source, t_s).take(t_s)

    def _bucket(self, source: Hashable, t_s: float) -> TokenBucket:
        bucket = self.buckets.get(source)
        if bucket is not None:
            return bucket
        if len(self.buckets) >= self.max_sources and t_s - self._pruned_s >= 1.0:
            self._pruned_s = t_s  # a bucket idle long enough to be full again is a new one
            idle_s = self.burst / self.rate_per_s
            for key in [k for k, b in self.buckets.items() if t_s - b.t_s >= idle_s]:
                del self.buckets[key]
        if len(self.buckets) < self.max_sources:
            bucket = self.buckets[source] = TokenBucket(self.rate_per_s, self.burst, t_s)
            return bucket
        if self._shared is None:
            self._shared = TokenBucket(self.rate_per_s, self.burst, t_s)
        return self._shared


class SourceGate:
    """Admits a stranger's datagram to full decoding, or drops it on its header (see module)."""

    def __init__(self, system_ids: frozenset[int], *, rate_per_s: float = STRANGER_RATE_PER_S, burst: float = STRANGER_BURST,
                 total_rate_per_s: float = STRANGERS_TOTAL_RATE_PER_S,
                 max_sources: int = MAX_STRANGER_SOURCES, heartbeat_rate_per_s: float = HEARTBEAT_RATE_PER_S,
                 heartbeat_total_rate_per_s: float = HEARTBEATS_TOTAL_RATE_PER_S) -> None:
        self.system_ids = system_ids
        self.sources = SourceBuckets(rate_per_s, burst, max_sources)
        self.total = TokenBucket(total_rate_per_s, max(burst, total_rate_per_s), 0.0)
        self.heartbeat_sources = SourceBuckets(heartbeat_rate_per_s, max(HEARTBEAT_BURST, heartbeat_rate_per_s),
                                               max_sources)
        self.heartbeat_total = TokenBucket(heartbeat_total_rate_per_s, heartbeat_total_rate_per_s, 0.0)
        self.seconds_per_mission_s = 1.0
        self.counters: Counter[str] = Counter()

    def admit(self, data: bytes, source: Hashable, now_s: float) -> str | None:
        """None: decode this stranger's datagram; else the counter of why it was dropped."""
        system_id = header_system_id(data)
        if system_id is None:
            reason = "stranger_malformed"
        elif system_id not in self.system_ids:
            reason = "stranger_unknown_system"
        else:
            t_s = now_s * self.seconds_per_mission_s
            # the source's own bucket first: one spraying address cannot drain the total
            reserved = (is_lone_heartbeat(data) and self.heartbeat_sources.take(source, t_s)
                        and self.heartbeat_total.take(t_s))
            if reserved or (self.sources.take(source, t_s) and self.total.take(t_s)):
                self.counters["stranger_admitted"] += 1
                return None
            reason = "stranger_over_budget"
        self.counters[reason] += 1
        return reason

    @property
    def dropped(self) -> int:
        """Strangers' datagrams dropped so far, for any reason."""
        c = self.counters
        return c["stranger_malformed"] + c["stranger_unknown_system"] + c["stranger_over_budget"]

    @property
    def tracked_sources(self) -> int:
        """Stranger addresses with a bucket of their own (at most ``max_sources``)."""
        return len(self.sources.buckets)


EventSink = Callable[[float, str, "int | None", dict[str, Any]], None]
"""``(t_s, kind, system_id, detail)``: the station's events log."""


class Intake:
    """Source bytes -> admitted frames (see the module docstring). ``counters``: the station's own
    (``signing_rejected``, ``signing_<reason>``), shared."""

    def __init__(self, codec: MavlinkCodec, signing: LinkSigner | None, gate: SourceGate,
                 counters: Counter[str], event: EventSink) -> None:
        self.codec, self.signing, self.gate, self.counters, self._event = codec, signing, gate, counters, event
        self.rejections = RejectionLimiter()
        """At most one rejection event per class a second (the counters stay exact)."""
        self._decoders: dict[Hashable, MavlinkStreamDecoder] = {}

    def frames(self, data: bytes, source: Hashable, now_s: float, trusted: bool, stream: bool,
               unix_s: float) -> list[Frame]:
        """The frames taken in from ``data``; ``trusted``: a slot is bound to ``source`` (the gate
        is skipped); ``unix_s``: the signing time now (s)."""
        if stream:
            frames = self._decoders.setdefault(source, MavlinkStreamDecoder(self.codec)).feed(data)
        elif trusted:
            frames = self.codec.decode_frames(data)
        else:
            reason = self.gate.admit(data, source, now_s)
            if reason is not None:
                suppressed = self.rejections.admit("flood", now_s)
                if suppressed is not None:
                    self._event(now_s, "stranger_dropped", None, {"reason": reason, "source": repr(source),
                                                                  "count": self.gate.dropped, "suppressed": suppressed})
                return []
            frames = self.codec.decode_frames(data)
        return frames if self.signing is None else self._authenticated(frames, source, now_s, unix_s)

    def _authenticated(self, frames: list[Frame], source: Hashable, now_s: float, unix_s: float) -> list[Frame]:
        """The frames that pass signing; each rejection is counted, and recorded as an event at
        most once a second (how many were left out is in the next)."""
        signing = self.signing
        assert signing is not None
        kept = []
        for frame in frames:
            reason = signing.authenticate(frame.raw, unix_s)
            if reason is None:
                kept.append(frame)
                continue
            self.counters["signing_rejected"] += 1
            self.counters[f"signing_{reason}"] += 1
            suppressed = self.rejections.admit("signing", now_s)
            if suppressed is not None:
                self._event(now_s, "signing_rejected", frame.message.system_id,
                            {"reason": reason, "msg_id": frame.msg_id, "source": repr(source),
                             "count": self.counters[f"signing_{reason}"], "suppressed": suppressed})
        return kept
