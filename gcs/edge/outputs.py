"""The files a mission run writes: events (JSON lines), metrics (JSON lines) and a .tlog.

``RunOutputs(folder)`` creates ``events.jsonl`` (flushed per event, so a crash loses nothing
already logged), ``metrics.jsonl`` (one row per metrics period: coverage quality, E_C, and per
vehicle phase, voltage, v_crit, alpha, position) and ``telemetry.tlog`` (every frame received, as
pymavlink's mavlogdump reads it).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from gcs.edge.tlog import TlogWriter


def _clean(value: Any) -> Any:
    """JSON has no NaN/inf: write null instead."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


class RunOutputs:
    """Open sinks for one run's folder; ``close()`` (or use as a context manager) when done."""

    def __init__(self, folder: str | Path, tlog: bool = True, tlog_offset_s: float = 0.0) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.events_path = self.folder / "events.jsonl"
        self.metrics_path = self.folder / "metrics.jsonl"
        self.tlog_path = self.folder / "telemetry.tlog"
        self._events: IO[str] = open(self.events_path, "a", encoding="utf-8")  # noqa: SIM115
        self._metrics: IO[str] = open(self.metrics_path, "a", encoding="utf-8")  # noqa: SIM115
        self.tlog = TlogWriter(self.tlog_path, time_offset_s=tlog_offset_s) if tlog else None
        self.events_written = 0

    def write_events(self, events: list[dict[str, Any]]) -> None:
        for event in events:
            self._events.write(json.dumps(_clean(event), separators=(",", ":")) + "\n")
            self.events_written += 1
        if events:
            self._events.flush()

    def write_metrics(self, rows: list[dict[str, Any]]) -> None:
        for row in rows:
            self._metrics.write(json.dumps(_clean(row), separators=(",", ":")) + "\n")

    def close(self) -> None:
        self._events.close()
        self._metrics.close()
        if self.tlog is not None:
            self.tlog.close()

    def __enter__(self) -> RunOutputs:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def read_jsonl(path: str | Path) -> list[dict[str, Any]]:
    """Rows of a JSON-lines file."""
    with open(path, encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.strip()]
