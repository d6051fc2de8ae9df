"""The replay's frames from a run folder, on their own (no sockets): the shipped run
(docs/results/demo-3-replay) against its metrics rows, events and summary; a run still being
written; what each page is sent as it plays and seeks."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs.web.hub import Client
from gcs.web.replay import JsonlTail, ReplaySource, ReplayTimeline, load_replay

RUN = Path(__file__).resolve().parents[2] / "docs" / "results" / "demo-3-replay"


def _jsonl(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


@pytest.fixture(scope="module")
def shipped() -> tuple[ReplayTimeline, list[dict[str, Any]], list[dict[str, Any]]]:
    rows, events = _jsonl(RUN / "metrics.jsonl"), _jsonl(RUN / "events.jsonl")
    return ReplayTimeline(json.loads((RUN / "scene.json").read_text()), rows, events), rows, events


def test_each_frame_is_its_metrics_row(shipped: Any) -> None:
    timeline, rows, _ = shipped
    assert len(timeline.rows) == len(rows) and timeline.finished
    for i in range(0, len(rows), 17):
        frame, row = timeline.frame_at(i), rows[i]
        assert frame["t_s"] == row["t_s"] and frame["coverage"] == row["coverage"] and frame["e_c"] == row["e_c"]
        for v, r in zip(frame["vehicles"], row["vehicles"]):
            assert v["system_id"] == r["system_id"]
            for key in ("phase", "voltage_v", "v_crit_v", "alpha", "north_m", "east_m"):
                assert v[key] == r[key], (i, key)
            assert v["link_alive"] == r["alive"]
        assert frame["counters"]["invariants"]["total"] == row["violations"]


def test_the_chosen_time_shows_the_row_at_or_before_it(shipped: Any) -> None:
    timeline, rows, _ = shipped
    k = 40
    assert timeline.index_at(rows[k]["t_s"]) == k
    assert timeline.index_at((rows[k]["t_s"] + rows[k + 1]["t_s"]) / 2) == k
    assert timeline.index_at(-5.0) == 0 and timeline.index_at(1e9) == len(rows) - 1


def test_counters_follow_the_events_and_end_as_the_summary(shipped: Any) -> None:
    timeline, rows, events = shipped
    summary = json.loads((RUN / "summary.json").read_text())
    last = timeline.frame_at(len(rows) - 1)
    m = last["counters"]["mission"]
    assert (m["dockings_attempted"], m["dockings_succeeded"]) == (summary["dockings"], summary["dockings_ok"])
    assert m["launches"] == summary["launches"] and m["failsafe_activations"] == summary["failsafe"]
    assert last["mission"]["state"] == "finished"
    first_dock = next(e for e in events if e["event"] == "docking_succeeded")
    before = timeline.frame_at(timeline.index_at(first_dock["t_s"] - 1.0))
    after = timeline.frame_at(timeline.index_at(first_dock["t_s"] + 1.5))
    sid = first_dock["system_id"]
    cycles = {v["system_id"]: v["cycles_done"] for v in after["vehicles"]}
    assert before["counters"]["mission"]["dockings_succeeded"] == 0 and cycles[sid] == first_dock["cycles_done"]


def test_replay_cells_are_the_voronoi_cells_of_the_covering_vehicles(shipped: Any) -> None:
    timeline, rows, _ = shipped
    area_q = timeline.region.area_m2
    checked = 0
    for i in range(0, len(rows), 9):
        frame = timeline.frame_at(i)
        gens = [v for v in frame["vehicles"] if v["cell"] is not None]
        assert [v["system_id"] for v in gens] == [v["system_id"] for v in frame["vehicles"] if v["phase"] == "cover"]
        if not gens:
            continue
        area = 0.0
        for v in gens:
            cell = np.array(v["cell"]).reshape(-1, 2)
            area += 0.5 * abs(np.dot(cell[:, 0], np.roll(cell[:, 1], -1)) - np.dot(cell[:, 1], np.roll(cell[:, 0], -1)))
            for corner in cell:
                own = math.dist(corner, (v["north_m"], v["east_m"]))
                assert all(own <= math.dist(corner, (o["north_m"], o["east_m"])) + 2e-4 for o in gens)  # 4 decimals
        assert area == pytest.approx(area_q, rel=1e-6)
        checked += 1
    assert checked > 10


def test_a_cut_last_line_waits_until_it_is_whole(tmp_path: Path) -> None:
    path = tmp_path / "m.jsonl"
    path.write_bytes(b'{"t_s": 1}\n{"t_s": 2, "cov')
    tail = JsonlTail(path)
    assert tail.read_new() == [{"t_s": 1}]
    with open(path, "ab") as f:
        f.write(b'erage": 0.5}\n{"t_s": 3}\n')
    assert tail.read_new() == [{"t_s": 2, "coverage": 0.5}, {"t_s": 3}]
    assert tail.read_new() == []


def _message(source: ReplaySource, client: Client, wall_s: float) -> dict[str, Any] | None:
    text = source.message_for(client, wall_s)
    return None if text is None else dict(json.loads(text))


def test_a_page_plays_seeks_and_follows_a_run_still_written(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    shutil.copy(RUN / "scene.json", run)
    rows, events = (RUN / "metrics.jsonl").read_text().splitlines(), (RUN / "events.jsonl").read_text().splitlines()
    (run / "metrics.jsonl").write_text("\n".join(rows[:100]) + "\n")
    (run / "events.jsonl").write_text("\n".join(e for e in events if json.loads(e)["t_s"] <= 100.0) + "\n")
    source = load_replay(run, speed=10.0)
    timeline = source.timeline
    assert not timeline.finished and len(timeline.rows) == 100
    client = Client(peer="test")
    hello = _message(source, client, 1000.0)
    assert hello is not None and hello["mode"] == "replay" and hello["scene"]["vehicles"][0]["system_id"] == 1
    assert len(hello["history"]["t"]) == 100 and hello["replay"]["playing"] and hello["frame"]["t_s"] == timeline.start_s
    second = _message(source, client, 1002.0)  # 2 wall s at 10x: 20 mission s on
    assert second is not None and second["replay"]["t_s"] == pytest.approx(timeline.start_s + 20.0)
    assert second["frame"]["t_s"] == timeline.times[timeline.index_at(timeline.start_s + 20.0)]
    assert second["events_reset"] and all(e["t_s"] <= second["frame"]["t_s"] + 1e-9 for e in second["events"])
    source.client_message(client, {"play": False, "seek": 55.0})
    paused = _message(source, client, 1010.0)
    assert paused is not None and paused["replay"]["t_s"] == 55.0 and not paused["replay"]["playing"]
    assert _message(source, client, 1011.0) is None  # nothing new: nothing sent
    for bad in ({"seek": "soon"}, {"play": 1}, {"speed": 0}, {"seek": float("nan")}):
        with pytest.raises(ValueError):
            source.client_message(client, bad)
    # the run goes on: the end moves, the page is sent the new chart points
    with open(run / "metrics.jsonl", "a") as f:
        f.write("\n".join(rows[100:]) + "\n")
    with open(run / "events.jsonl", "a") as f:
        f.write("\n".join(e for e in events if json.loads(e)["t_s"] > 100.0) + "\n")
    assert source.poll_files() and timeline.finished and len(timeline.rows) == len(rows)
    grown = _message(source, client, 1012.0)
    assert grown is not None and grown["replay"]["end_s"] == timeline.end_s
    assert len(grown["history"]["t"]) == len(rows) - 100
    source.client_message(client, {"seek": timeline.end_s - 1.0, "play": True})
    ended = _message(source, client, 1013.0)  # 10 mission s later: a finished run stops at its end
    assert ended is not None and ended["replay"]["t_s"] == timeline.end_s and not ended["replay"]["playing"]
    assert ended["frame"]["mission"]["state"] == "finished"
    source.client_message(client, {"play": True})  # play again: from the start
    again = _message(source, client, 1013.0)
    assert again is not None and again["replay"]["t_s"] == timeline.start_s and again["replay"]["playing"]
