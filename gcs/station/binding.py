"""Which source address a fleet slot (system id) listens to, and what a source must show to win one.

Unsigned MAVLink names its sender only by the system id inside the frame: anyone who can send a
datagram to the station can claim any id. So a slot is not given to the first speaker:

- **Pinned** (config ``vehicles[i].address``, or a per-vehicle ``udpout`` connection): the slot
  listens to that source only, from its first message; nothing else can ever take it.
- **Evidence** (``BindRule``): an unbound slot, or a lost one that may rebind, goes to a source
  only once that one source sent ``heartbeats`` autopilot HEARTBEATs and ``positions`` position
  messages (GLOBAL_POSITION_INT or LOCAL_POSITION_NED) within ``window_s``: a consistent stream,
  which a one-off spoof or a spray of random ids is not. Until then the source is a *candidate*:
  its HEARTBEATs and COMMAND_ACKs reach the stream requests (an ArduPilot streams nothing
  unasked, so the positions must be requested from the candidate) but no telemetry reaches the
  vehicle's record. At most ``max_candidates`` candidates per slot; one silent for ``window_s``
  is forgotten, and a slot with a full table takes no new candidate (counted) until one is.

This does not make unsigned MAVLink safe: a source that forges the vehicle's address, or keeps
a consistent stream for the id before the vehicle does, still wins. MAVLink 2 signing
(``link.signing``) is the answer. Pure: no I/O, no clock.
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Hashable
from dataclasses import dataclass, field

from gcs.mavlink.autopilots import MAV_AUTOPILOT_INVALID
from gcs.mavlink.messages import GlobalPosition, Heartbeat, LocalPosition, Message

BIND_WINDOW_S = 2.0
BIND_HEARTBEATS = 2
BIND_POSITIONS_MAX = 5
MAX_CANDIDATES = 8


@dataclass(frozen=True)
class BindRule:
    """What a source must send within ``window_s`` (s) to win a slot."""

    heartbeats: int = BIND_HEARTBEATS
    positions: int = BIND_POSITIONS_MAX
    window_s: float = BIND_WINDOW_S
    max_candidates: int = MAX_CANDIDATES

    @classmethod
    def for_rate(cls, position_rate_hz: float) -> BindRule:
        """The rule for positions streamed at ``position_rate_hz``: half of those the window should
        hold, at most ``BIND_POSITIONS_MAX``, at least one."""
        return cls(positions=max(1, min(BIND_POSITIONS_MAX, int(position_rate_hz * BIND_WINDOW_S / 2.0))))


@dataclass
class Candidate:
    """A source claiming a slot: receive times (s) of its HEARTBEATs and position messages."""

    heartbeats_s: deque[float] = field(default_factory=deque)
    positions_s: deque[float] = field(default_factory=deque)
    last_s: float = 0.0


class SlotBinder:
    """Pins and candidates of every slot; the fleet asks it before a source takes a slot."""

    def __init__(self, rule: BindRule | None) -> None:
        """``rule`` None: the first message binds (unit tests, replays of one trusted log)."""
        self.rule = rule
        self.pins: dict[int, Hashable] = {}
        self.candidates: dict[int, dict[Hashable, Candidate]] = {}
        self.counters: Counter[str] = Counter()

    def pin(self, system_id: int, source: Hashable) -> None:
        """Slot ``system_id`` listens to ``source`` only."""
        self.pins[system_id] = source

    def is_candidate(self, system_id: int, source: Hashable) -> bool:
        return source in self.candidates.get(system_id, ())

    def has_candidate(self, source: Hashable) -> bool:
        """``source`` is a candidate for some slot."""
        return any(source in table for table in self.candidates.values())

    def candidate_sources(self, system_id: int) -> list[Hashable]:
        """The sources claiming a slot now (oldest first)."""
        return list(self.candidates.get(system_id, ()))

    def offer(self, system_id: int, source: Hashable, message: Message, now_s: float) -> bool:
        """Note ``message`` from ``source`` for an open slot; True when the source wins it now
        (its candidates are then forgotten)."""
        rule = self.rule
        if rule is None:
            return True
        table = self.candidates.setdefault(system_id, {})
        self._expire(table, now_s - rule.window_s)
        is_heartbeat = isinstance(message, Heartbeat) and message.autopilot != MAV_AUTOPILOT_INVALID
        is_position = isinstance(message, (GlobalPosition, LocalPosition))
        candidate = table.get(source)
        if candidate is None:
            if not is_heartbeat:
                return False  # a candidate starts with a heartbeat
            if len(table) >= rule.max_candidates:
                self.counters["candidates_full"] += 1
                return False
            candidate = table[source] = Candidate()
            self.counters["candidates"] += 1
        candidate.last_s = now_s
        if is_heartbeat:
            candidate.heartbeats_s.append(now_s)
        elif is_position:
            candidate.positions_s.append(now_s)
        else:
            return False
        since_s = now_s - rule.window_s
        for times in (candidate.heartbeats_s, candidate.positions_s):
            while times and times[0] < since_s:
                times.popleft()
        if len(candidate.heartbeats_s) >= rule.heartbeats and len(candidate.positions_s) >= rule.positions:
            del self.candidates[system_id]
            return True
        return False

    def forget(self, system_id: int) -> None:
        """Drop a slot's candidates (it is bound and alive again)."""
        self.candidates.pop(system_id, None)

    @staticmethod
    def _expire(table: dict[Hashable, Candidate], before_s: float) -> None:
        for source in [s for s, c in table.items() if c.last_s < before_s]:
            del table[source]
