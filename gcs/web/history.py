"""What the page accumulates over a mission, kept on the server so that a page opened late gets it
at once (pure): the charts' rows (coverage quality and E_C of every metrics row, with the
positions of the latest rows for the vehicles' trails) and the events feed.

Both number what they hold (``seq``: how many were ever added), so that each page is sent only
what it has not had yet (``since(seq)``), whatever frames it missed.
"""

from __future__ import annotations

from bisect import bisect_right
from collections import deque
from typing import Any

MAX_CHART_POINTS = 8000
"""Chart points kept; beyond, every other older point is dropped (a 4-hour mission at 1 Hz keeps
about one point in two)."""
TRAIL_ROWS = 20
"""Metrics rows whose positions make a vehicle's trail (20 mission seconds at 1 Hz)."""
MAX_EVENTS = 400
"""Events kept for pages that connect later."""
HELLO_EVENTS = 150
"""Events a newly opened page gets."""


def _num(value: Any, digits: int) -> float | None:
    return round(float(value), digits) if isinstance(value, (int, float)) and value == value else None


def row_positions(row: dict[str, Any]) -> list[list[float] | None]:
    """Each vehicle's ``[north_m, east_m]`` in a metrics row (None where unknown)."""
    out: list[list[float] | None] = []
    for v in row.get("vehicles", ()):
        n, e = v.get("north_m"), v.get("east_m")
        out.append(None if n is None or e is None else [round(float(n), 3), round(float(e), 3)])
    return out


class ChartHistory:
    """Coverage quality and E_C per metrics row, and the latest rows' positions (trails)."""

    def __init__(self, max_points: int = MAX_CHART_POINTS, trail_rows: int = TRAIL_ROWS) -> None:
        self.max_points, self.trail_rows = max_points, trail_rows
        self.seq = 0
        self._seqs: list[int] = []
        self._t: list[float] = []
        self._coverage: list[float | None] = []
        self._e_c: list[float | None] = []
        self._trail: deque[tuple[int, float, list[list[float] | None]]] = deque(maxlen=trail_rows)

    def add_rows(self, rows: list[dict[str, Any]]) -> None:
        for row in rows:
            self.seq += 1
            t = float(row["t_s"])
            self._seqs.append(self.seq)
            self._t.append(t)
            self._coverage.append(_num(row.get("coverage"), 5))
            self._e_c.append(_num(row.get("e_c"), 6))
            self._trail.append((self.seq, t, row_positions(row)))
        if len(self._t) > self.max_points:
            self._decimate()

    def _decimate(self) -> None:
        """Drop every other point of the older half (the newest half stays whole)."""
        half = len(self._t) // 2
        for name in ("_seqs", "_t", "_coverage", "_e_c"):
            values = getattr(self, name)
            setattr(self, name, values[:half:2] + values[half:])

    def since(self, seq: int) -> dict[str, Any] | None:
        """The points added after ``seq`` (0: all kept) and the trail rows among them; None if none."""
        if seq >= self.seq:
            return None
        k = bisect_right(self._seqs, seq)
        trail = [(t, p) for s, t, p in self._trail if s > seq]
        return {"seq": self.seq, "t": self._t[k:], "coverage": self._coverage[k:], "e_c": self._e_c[k:],
                "trail_t": [t for t, _ in trail], "trail": [p for _, p in trail]}

    def __len__(self) -> int:
        return len(self._t)


class EventFeed:
    """The latest events, numbered."""

    def __init__(self, max_events: int = MAX_EVENTS) -> None:
        self.seq = 0
        self._events: deque[tuple[int, dict[str, Any]]] = deque(maxlen=max_events)

    def add(self, events: list[dict[str, Any]]) -> None:
        for event in events:
            self.seq += 1
            self._events.append((self.seq, event))

    def since(self, seq: int, limit: int = HELLO_EVENTS) -> list[dict[str, Any]]:
        """Events after ``seq``, at most the ``limit`` newest, oldest first."""
        if seq >= self.seq:
            return []
        newer = [e for s, e in self._events if s > seq]
        return newer[-limit:]
