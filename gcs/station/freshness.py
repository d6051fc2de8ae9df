"""Fresh data only (pure): which vehicles fly on a stale position or a stale voltage.

A streaming vehicle whose position is older than ``link.position_stale_s`` is held (zero velocity)
and out of the partition until a fresh one arrives (events ``position_stale`` / ``position_fresh``,
counter ``stale_position_holds``); a flying vehicle whose voltage is older than
``link.voltage_stale_s`` is taken to be at v_crit (event ``voltage_stale``, once a stale spell).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

EventSink = Callable[[float, str, int, dict[str, Any]], None]
"""``sink(t_s, kind, system_id, detail)``."""


class Freshness:
    """Stale spells of positions and voltages per vehicle, with their events."""

    def __init__(self, system_ids: Sequence[int], position_stale_s: float, voltage_stale_s: float,
                 sink: EventSink) -> None:
        self.system_ids = list(system_ids)
        self.position_stale_s, self.voltage_stale_s = position_stale_s, voltage_stale_s
        self.stale_position: set[int] = set()
        """System ids held now on a stale position."""
        self.stale_voltage: set[int] = set()
        self.stale_position_holds = 0
        self._sink = sink

    def positions(self, ages_s: NDArray[np.float64], streaming: NDArray[np.bool_], alive: NDArray[np.bool_],
                  now_s: float) -> NDArray[np.bool_]:
        """(N,) bool, config order: the position is at most ``position_stale_s`` old. ``ages_s``
        (N,) s; ``streaming``, ``alive`` (N,) bool (only streaming, live vehicles are held)."""
        fresh: NDArray[np.bool_] = ages_s <= self.position_stale_s
        if fresh.all() and not self.stale_position:
            return fresh
        for i, sid in enumerate(self.system_ids):
            held = sid in self.stale_position
            if not fresh[i] and streaming[i] and alive[i] and not held:
                self.stale_position.add(sid)
                self.stale_position_holds += 1
                age = float(ages_s[i])
                self._sink(now_s, "position_stale", sid, {"age_s": age if math.isfinite(age) else None,
                                                          "bound_s": self.position_stale_s})
            elif held and fresh[i]:
                self.stale_position.discard(sid)
                self._sink(now_s, "position_fresh", sid, {"age_s": float(ages_s[i])})
            elif held and not streaming[i]:
                self.stale_position.discard(sid)  # left the flying phases: nothing to hold
        return fresh

    def voltage_stale(self, i: int, flying: bool, age_s: float, now_s: float) -> bool:
        """Whether vehicle ``i`` (config order) flies on a voltage older than ``voltage_stale_s``."""
        sid = self.system_ids[i]
        stale = flying and age_s > self.voltage_stale_s
        if stale and sid not in self.stale_voltage:
            self.stale_voltage.add(sid)
            self._sink(now_s, "voltage_stale", sid, {"age_s": age_s if math.isfinite(age_s) else None,
                                                     "bound_s": self.voltage_stale_s})
        elif not stale:
            self.stale_voltage.discard(sid)
        return stale
