"""``PersistentRun``: a persistent mission flown in pieces (as ``gcs demo --web`` flies it, serving
its pages between them) is the same mission, step for step, as ``run_persistent`` at once."""

from __future__ import annotations

from typing import Any

from gcs.config.schema import MissionConfig
from gcs.lab.experiments import PersistentResult, PersistentRun


def test_a_mission_flown_in_pieces_is_the_same_mission(demo_cfg: MissionConfig, reactive_run: PersistentResult) -> None:
    seen: list[tuple[int, int]] = []

    def records(events: list[dict[str, Any]], rows: list[dict[str, Any]]) -> None:
        seen.append((len(events), len(rows)))

    run = PersistentRun(demo_cfg, duration_s=260.0, on_records=records)
    pieces = 0
    try:
        while not run.advance(7):  # an odd number of physics steps per piece
            pieces += 1
        result = run.result()
    finally:
        run.close()
    assert pieces > 100 and run.done and run.advance(7)
    assert result.events == reactive_run.events and result.metrics == reactive_run.metrics
    assert sum(e for e, _ in seen) == len(result.events) and sum(r for _, r in seen) == len(result.metrics)
    assert result.summary["mission_s"] == reactive_run.summary["mission_s"]
    assert result.summary["mean_coverage"] == reactive_run.summary["mean_coverage"]
