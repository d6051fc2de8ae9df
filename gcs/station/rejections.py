"""Rejected traffic in the events log at a bounded rate. Pure.

A station under attack (a signing flood, a spoofer, garbage on the port) rejects frames by the
thousand a second; each rejection is counted exactly (``GroundStation.rejection_counters``, in the
metrics rows and ``mission_end``), but the events log gets at most one event per class
(``signing``, ``roaming``, ``malformed``, ``unknown_source``, ``flood``, ...) per ``period_s`` of mission time,
each saying how many of its class were left out since the previous one (``suppressed``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

REJECTION_EVENT_PERIOD_S = 1.0


class RejectionLimiter:
    """``admit(kind, now_s)``: the number left out since the last admitted event of ``kind`` if an
    event may be logged now, else None (and this one is counted as left out)."""

    def __init__(self, period_s: float = REJECTION_EVENT_PERIOD_S) -> None:
        self.period_s = period_s
        self._last_s: dict[str, float] = {}
        self.suppressed: dict[str, int] = {}
        """Per class: events left out since the last one logged."""

    def admit(self, kind: str, now_s: float) -> int | None:
        if now_s - self._last_s.get(kind, -math.inf) < self.period_s:
            self.suppressed[kind] = self.suppressed.get(kind, 0) + 1
            return None
        self._last_s[kind] = now_s
        return self.suppressed.pop(kind, 0)


CODEC_NON_DROPS = frozenset({"frames", "encoded", "mavlink1", "skipped_bytes"})
"""Codec counters that are not rejections (every other one counts a malformed frame)."""


def rejection_counters(station: Mapping[str, int], fleet: Mapping[str, int],
                       codec: Mapping[str, int], gate: Mapping[str, int] | None = None) -> dict[str, int]:
    """Frames rejected, by class: failed signing, a known vehicle's id from another address
    (roaming), malformed bytes (the codec's drops: bad CRC, unknown message, truncated, ...; and a
    stranger's datagram that is no MAVLink), frames from a system id not in the fleet (a
    stranger's dropped on its header too) and a stranger's datagrams over its budget (flood;
    ``gate``: ``gcs.station.intake.SourceGate.counters``)."""
    g: Mapping[str, int] = {} if gate is None else gate
    return {"signing": int(station.get("signing_rejected", 0)),
            "roaming": int(fleet.get("roaming_rejected_messages", 0)),
            "malformed": int(sum(v for k, v in codec.items() if k not in CODEC_NON_DROPS))
            + int(g.get("stranger_malformed", 0)),
            "unknown_source": int(fleet.get("unknown_system", 0)) + int(g.get("stranger_unknown_system", 0)),
            "flood": int(g.get("stranger_over_budget", 0))}
