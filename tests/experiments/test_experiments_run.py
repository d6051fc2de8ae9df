"""Short persistent runs through the MAVLink path: the summary's quantities, a hand-over that
restores coverage, and the predictive hand-over releasing earlier than the reactive one."""

from __future__ import annotations

import math

import pytest

from gcs.edge.outputs import read_jsonl
from gcs.lab.experiments import SUMMARY_FIELDS, PersistentResult, handovers

TWO_DISCS_CEILING = 2 * math.pi / (4.854 * 3.236)  # two disjoint unit discs inside Q


def test_summary_has_every_field_with_sane_values(reactive_run: PersistentResult) -> None:
    s = reactive_run.summary
    assert set(SUMMARY_FIELDS) <= set(s)
    assert s["finished"] and s["law"] == "lloyd" and s["handover"] == "reactive"
    assert 260.0 <= s["mission_s"] < 330.0
    assert 0.0 < s["window_start_s"] < s["window_end_s"] <= 261.0 and not s["window_partial"]
    assert 0.3 < s["mean_coverage"] <= TWO_DISCS_CEILING + 1e-9
    assert 0.0 < s["std_coverage"] < 0.1 and s["min_coverage"] <= s["mean_coverage"]
    # every sortie docks: vehicles 1 and 2 on low packs, the others when the mission ends
    assert s["dockings"] == s["dockings_ok"] == 4
    assert s["failsafe"] == 0 and s["launches"] == 4
    assert reactive_run.cfg.control.v_empty_v < s["min_air_voltage_v"] < reactive_run.cfg.control.v_s_v
    # realtime_factor is rounded to 0.01 (a loaded machine makes it small, and 0.01 large beside it)
    assert s["wall_s"] > 0.0 and s["realtime_factor"] == pytest.approx(s["mission_s"] / s["wall_s"], rel=1e-3, abs=0.006)
    assert s["handovers"] == 1 and s["mean_handover_dip"] < s["mean_coverage"]


def test_run_folder_holds_what_was_collected(reactive_run: PersistentResult) -> None:
    assert reactive_run.out_dir is not None
    events = read_jsonl(reactive_run.out_dir / "events.jsonl")
    metrics = read_jsonl(reactive_run.out_dir / "metrics.jsonl")
    assert len(events) == len(reactive_run.events) and len(metrics) == len(reactive_run.metrics)
    assert abs(len(metrics) - reactive_run.summary["mission_s"]) <= 2  # one row per mission second
    assert events[-1]["event"] == "mission_end"


def test_coverage_recovers_after_the_hand_over(reactive_run: PersistentResult) -> None:
    h = handovers(reactive_run.events, reactive_run.metrics)[0]
    assert h.leaver == 1 and h.successor == 3 and h.entry_s is not None and h.turn_s is not None
    cov = {round(m["t_s"]): m["coverage"] for m in reactive_run.metrics}
    before = max(cov[t] for t in range(round(h.turn_s) - 30, round(h.turn_s)))
    after = max(cov[t] for t in range(round(h.entry_s) + 5, round(h.entry_s) + 15))
    assert h.dip is not None and h.dip < before - 0.05  # the return costs coverage...
    assert after > before - 0.02  # ...and the successor restores it


def test_predictive_hand_over_releases_earlier_and_covers_more(reactive_run: PersistentResult,
                                                               predictive_run: PersistentResult) -> None:
    r = next(e for e in reactive_run.events if e["event"] == "release")
    p = next(e for e in predictive_run.events if e["event"] == "release")
    assert r["system_id"] == p["system_id"] == 3
    assert p["t_s"] < r["t_s"] - 10.0
    pred = next(e for e in predictive_run.events if e["event"] == "predictive_release")
    assert pred["system_id"] == 1 and pred["t_s"] == p["t_s"] and 0.0 < pred["time_to_v_s_s"] <= pred["lead_s"]
    rs, ps = reactive_run.summary, predictive_run.summary
    assert ps["handover"] == "predictive"
    assert ps["mean_release_lead_s"] > 10.0 and rs["mean_release_lead_s"] == 0.0
    assert ps["mean_coverage"] > rs["mean_coverage"] and ps["mean_handover_dip"] > rs["mean_handover_dip"]
    assert ps["dockings"] == ps["dockings_ok"] and ps["failsafe"] == 0
