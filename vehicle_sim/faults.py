"""Link fault injection between a simulated vehicle and the ground station: pure, seeded, no clock.

One `FaultyChannel` carries one direction of one vehicle's link. Each datagram pushed at `now_s`
is, in this order: silenced (at or after `silent_after_s`: a crash or a dead radio, both
directions), blacked out (downlink only, inside a blackout window), lost (`loss_prob`), delayed
(`delay_s` plus uniform jitter in [0, `jitter_s`)), held back so that later datagrams overtake it
(`reorder_prob`, by `reorder_window_s`), and duplicated (`duplicate_prob`). `pop_ready(now_s)`
hands out, in delivery order, everything due by `now_s`.

Delay and jitter alone keep the order of datagrams (a link with a variable latency is still a
queue); only the reorder knob reorders. All times are vehicle (simulation) time in seconds, so a
run at a speedup or on a virtual clock sees the same faults as one in real time. The random knobs
(loss, delay, jitter, duplication, reordering) apply to the directions named in `directions`;
blackouts always concern the vehicle's outgoing telemetry and silence always concerns both. The
settings (`Faults`, `Direction`) are in `vehicle_sim.fault_spec`, re-exported here.
"""

from __future__ import annotations

import heapq
import math
import random
from collections.abc import Sequence
from dataclasses import asdict, dataclass

from vehicle_sim.fault_spec import PERFECT_LINK, Direction, Faults

__all__ = ["PERFECT_LINK", "ChannelCounters", "Direction", "Faults", "FaultyChannel"]


@dataclass
class ChannelCounters:
    """What a channel did to the datagrams pushed into it."""

    pushed: int = 0
    delivered: int = 0
    dropped: int = 0  # random loss
    blacked_out: int = 0  # lost in a blackout window
    silenced: int = 0  # pushed, or in flight, after silent_after_s
    duplicated: int = 0  # extra copies made
    reordered: int = 0  # held back so that later datagrams can overtake them
    delayed: int = 0  # delivered later than pushed

    def as_dict(self) -> dict[str, int]:
        """The counters as a plain dict (for status lines and JSON)."""
        return asdict(self)  # not vars(): a compiled (mypyc) class has no __dict__


class FaultyChannel:
    """One direction of one vehicle's link with its faults applied; deterministic for an `rng`.

    A channel with no active fault hands datagrams through untouched and in order, without
    drawing random numbers.
    """

    def __init__(
        self,
        faults: Faults = PERFECT_LINK,
        rng: random.Random | None = None,
        direction: Direction | str = Direction.DOWNLINK,
    ) -> None:
        self.faults = faults
        self.direction = Direction(direction)
        self.counters = ChannelCounters()
        self._rng = rng if rng is not None else random.Random(0)
        self._random = faults.random_knobs_active(self.direction)
        self._blackouts = self.direction is Direction.DOWNLINK and bool(faults.blackout_windows_s)
        self._heap: list[tuple[float, int, bytes]] = []
        self._ready: list[bytes] = []  # fast path: due at once, in order
        self._seq = 0
        self._last_in_order_s = -math.inf

    def __len__(self) -> int:
        """Datagrams pushed and not yet handed out."""
        return len(self._heap) + len(self._ready)

    def push(self, datagram: bytes, now_s: float) -> None:
        """Offer one datagram to the channel at time `now_s`."""
        counters = self.counters
        counters.pushed += 1
        faults = self.faults
        if faults.silent_after_s is not None and now_s >= faults.silent_after_s:
            counters.silenced += 1
            return
        if self._blackouts and faults.in_blackout(now_s):
            counters.blacked_out += 1
            return
        if not self._random:
            self._ready.append(datagram)
            return
        rng = self._rng
        if faults.loss_prob > 0.0 and rng.random() < faults.loss_prob:
            counters.dropped += 1
            return
        deliver_s = now_s + faults.delay_s
        if faults.jitter_s > 0.0:
            deliver_s += rng.random() * faults.jitter_s
        if faults.reorder_prob > 0.0 and rng.random() < faults.reorder_prob:
            deliver_s += faults.reorder_window_s
            counters.reordered += 1
        else:
            # Latency varies but the queue keeps its order.
            deliver_s = max(deliver_s, self._last_in_order_s)
            self._last_in_order_s = deliver_s
        copies = 1
        if faults.duplicate_prob > 0.0 and rng.random() < faults.duplicate_prob:
            copies = 2
            counters.duplicated += 1
        for _ in range(copies):
            heapq.heappush(self._heap, (deliver_s, self._seq, datagram))
            self._seq += 1
            if deliver_s > now_s:
                counters.delayed += 1

    def push_many(self, datagrams: Sequence[bytes], now_s: float) -> None:
        """`push` each datagram at `now_s` (one call for a vehicle's whole tick)."""
        faults = self.faults
        if (not self._random and not self._blackouts
                and (faults.silent_after_s is None or now_s < faults.silent_after_s)):
            self.counters.pushed += len(datagrams)
            self._ready.extend(datagrams)
            return
        for datagram in datagrams:
            self.push(datagram, now_s)

    def relay(self, datagrams: Sequence[bytes], now_s: float) -> list[bytes]:
        """`push_many(datagrams, now_s)` then `pop_ready(now_s)`; an idle fault-free channel hands
        a list itself through (the caller gives it up)."""
        faults = self.faults
        if (not self._random and not self._blackouts and not self._ready and not self._heap
                and faults.silent_after_s is None):
            counters = self.counters
            counters.pushed += len(datagrams)
            counters.delivered += len(datagrams)
            return datagrams if isinstance(datagrams, list) else list(datagrams)
        self.push_many(datagrams, now_s)
        return self.pop_ready(now_s)

    def pop_ready(self, now_s: float) -> list[bytes]:
        """Every datagram due by `now_s`, in delivery order (ties in push order)."""
        faults = self.faults
        if faults.silent_after_s is not None and now_s >= faults.silent_after_s:
            # In flight when the radio died: never arrives.
            lost = len(self)
            if lost:
                self.counters.silenced += lost
                self._heap.clear()
                self._ready.clear()
            return []
        out = self._ready
        self._ready = []
        heap = self._heap
        if heap and heap[0][0] <= now_s:
            while heap and heap[0][0] <= now_s:
                out.append(heapq.heappop(heap)[2])
        self.counters.delivered += len(out)
        return out

    def next_due_s(self) -> float | None:
        """Time at which the next held datagram is due (None if nothing is held)."""
        if self._ready:
            return -math.inf
        return self._heap[0][0] if self._heap else None
