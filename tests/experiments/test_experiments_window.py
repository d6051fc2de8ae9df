"""The paper's averaging window and the hand-over pairing, on hand-built event lists."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from gcs.lab.experiments import (
    CoverageWindow,
    coverage_in_window,
    coverage_window,
    handovers,
)


def _phase(t: float, sid: int, src: str, dst: str) -> dict[str, Any]:
    return {"t_s": t, "event": "phase", "system_id": sid, "from": src, "to": dst}


def _events() -> list[dict[str, Any]]:
    """Three vehicles, field_count 2: 1 and 2 enter, 1 leaves and 3 replaces it, then the end."""
    return [
        {"t_s": 0.0, "event": "mission_start"},
        _phase(1.0, 1, "standby", "launch"), _phase(5.0, 1, "launch", "transit_in"),
        _phase(8.0, 1, "transit_in", "cover"),
        _phase(11.0, 2, "standby", "launch"), _phase(15.0, 2, "launch", "transit_in"),
        _phase(18.5, 2, "transit_in", "cover"),  # the 2nd entry: the window opens
        {"t_s": 60.0, "event": "returning", "system_id": 1},
        _phase(70.0, 1, "cover", "exit"), {"t_s": 70.0, "event": "release", "system_id": 3},
        _phase(70.0, 3, "standby", "launch"), _phase(73.0, 3, "launch", "transit_in"),
        _phase(76.0, 3, "transit_in", "cover"),
        _phase(80.0, 1, "exit", "land"),  # not a departure from Q: it left at 70
        _phase(81.0, 2, "cover", "lost"), _phase(82.0, 2, "lost", "cover"),  # not an entry
        {"t_s": 100.0, "event": "mission_ending"},
        _phase(100.0, 2, "cover", "exit"), _phase(100.0, 3, "cover", "exit"),
        {"t_s": 120.0, "event": "mission_end"},
    ]


def test_window_opens_at_the_field_count_th_entry_and_closes_at_the_first_final_exit() -> None:
    # final exits: vehicle 1 at 70 (its only one), 2 and 3 at 100: the first final exit is 70
    w = coverage_window(_events(), field_count=2, end_of_data_s=120.0)
    assert w == CoverageWindow(18.5, 70.0)
    assert w.length_s == pytest.approx(51.5)


def test_window_is_partial_while_the_mission_runs_or_without_enough_entries() -> None:
    running = [e for e in _events() if e["t_s"] < 90.0]
    assert coverage_window(running, 2, 90.0) == CoverageWindow(18.5, 90.0, partial=True)
    assert coverage_window(_events()[:4], 2, 10.0) == CoverageWindow(8.0, 10.0, partial=True)
    assert coverage_window([], 2, 5.0) == CoverageWindow(0.0, 5.0, partial=True)


def test_coverage_samples_are_those_inside_the_window() -> None:
    metrics = [{"t_s": float(t), "coverage": 0.1 * (t % 3)} for t in range(0, 121)]
    cov = coverage_in_window(metrics, CoverageWindow(18.5, 70.0))
    assert len(cov) == 70 - 19 + 1
    assert np.mean(cov) == pytest.approx(np.mean([0.1 * (t % 3) for t in range(19, 71)]))


def test_handover_pairs_the_exit_with_its_release_and_the_successor_entry() -> None:
    metrics = [{"t_s": float(t), "coverage": 0.4 if not 60 <= t <= 76 else 0.25} for t in range(0, 121)]
    hos = handovers(_events(), metrics)
    first = hos[0]
    assert (first.leaver, first.successor, first.exit_s, first.entry_s, first.turn_s) == (1, 3, 70.0, 76.0, 60.0)
    assert first.release_lead_s == 0.0 and first.dip == pytest.approx(0.25)
    predictive = _events() + [{"t_s": 55.0, "event": "predictive_release", "system_id": 1, "successor": 3}]
    predictive.sort(key=lambda e: e["t_s"])
    assert handovers(predictive, metrics)[0].release_lead_s == pytest.approx(15.0)


def test_a_run_still_being_written_reads_back_as_partial(tmp_path: Any, demo_cfg: Any) -> None:
    import json

    from gcs.lab.experiments import load_persistent

    events = [e for e in _events() if e["t_s"] < 90.0]
    events += [{"t_s": t, "event": "launch", "system_id": sid} for t, sid in ((1.0, 1), (11.0, 2), (70.0, 3))]
    events.sort(key=lambda e: e["t_s"])
    (tmp_path / "events.jsonl").write_text("".join(json.dumps(e) + "\n" for e in events))
    rows = [{"t_s": float(t), "coverage": 0.3, "vehicles": [{"phase": "cover", "voltage_v": 11.5}]} for t in range(90)]
    text = "".join(json.dumps(r) + "\n" for r in rows)
    (tmp_path / "metrics.jsonl").write_text(text + text[:40])  # the writer is mid-line
    result = load_persistent(demo_cfg, tmp_path)
    s = result.summary
    assert len(result.metrics) == 90 and not s["finished"] and s["window_partial"]
    assert s["window_start_s"] == 18.5 and s["window_end_s"] == 89.0
    assert s["mean_coverage"] == pytest.approx(0.3) and s["launches"] == 3 and s["min_air_voltage_v"] == 11.5
    assert s["wall_s"] is None and s["realtime_factor"] is None
