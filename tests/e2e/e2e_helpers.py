"""Helpers for the end-to-end mission tests: event queries and the shipped configs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"


def phases_of(events: list[dict[str, Any]], system_id: int) -> list[tuple[float, str]]:
    """(t_s, new phase) of one vehicle, in order."""
    return [(e["t_s"], e["to"]) for e in events if e["event"] == "phase" and e.get("system_id") == system_id]


def first(events: list[dict[str, Any]], kind: str, system_id: int | None = None, after_s: float = -1.0) -> dict[str, Any] | None:
    for e in events:
        if e["event"] == kind and e["t_s"] > after_s and (system_id is None or e.get("system_id") == system_id):
            return e
    return None
