"""Sweeps on Dask: a 2-process LocalCluster runs every point (real missions through the MAVLink
path on the virtual clock), the aggregates equal a recomputation from the per-run rows, a rerun
skips the finished runs, a sweep killed midway and restarted runs only what was missing, the
1-worker and 2-worker tables are equal, and a run that raises is recorded with its traceback
while the sweep goes on."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from distributed import Client

from gcs.lab.aggregate import METRICS
from gcs.lab.sweep import PointTask, local_cluster, read_table, run_point, run_sweep
from gcs.lab.sweep_spec import load_spec, resolve_points
from tests.sweep.sweep_helpers import recompute_cells, spec_rows, write_spec

AXES = {"control.law": ["lloyd", "paper"], "sim.seed": {"range": 2}}
LOSSY = {"mission.duration_s": 8, "mission.launch_interval_s": 5}


class Interrupt(Exception):
    """Stands for the kill: raised from the progress callback after some runs came back."""


@pytest.fixture
def in_process_client() -> Iterator[Client]:
    """One single-threaded worker in this process (a cluster of 1 worker)."""
    with local_cluster(1, processes=False) as cluster, Client(cluster) as client:
        yield client


def test_sweep_on_two_processes_is_complete_resumable_and_equal_to_one_worker(tmp_path: Path,
                                                                              in_process_client: Client) -> None:
    spec = load_spec(write_spec(tmp_path, AXES | {"fault": ["loss10"]}, LOSSY))
    points = resolve_points(spec)
    with local_cluster(2) as cluster, Client(cluster) as client:
        assert len(client.scheduler_info()["workers"]) == 2
        two = run_sweep(points, spec.cell_axes, tmp_path / "two", client)
        again = run_sweep(points, spec.cell_axes, tmp_path / "two", client, plots=False)
    assert (two.executed, two.skipped, two.failed) == (4, 0, 0)
    assert (again.executed, again.skipped) == (0, 4)

    rows = read_table(tmp_path / "two" / "runs.parquet")
    assert [r["point"] for r in rows] == [p.key for p in points]
    assert all(r["status"] == "ok" and r["finished"] and r["mean_coverage"] is not None for r in rows)
    assert {r["sim.seed"] for r in rows} == {0, 1} and {r["law"] for r in rows} == {"lloyd", "paper"}
    for law in ("lloyd", "paper"):  # the seeds draw different losses
        assert len({r["mean_coverage"] for r in rows if r["law"] == law}) == 2
    assert spec_rows(read_table(tmp_path / "two" / "runs.parquet")) == spec_rows(again.rows)

    cells = read_table(tmp_path / "two" / "cells.parquet")
    expected = recompute_cells(rows, spec.cell_axes, METRICS)
    assert [c["control.law"] for c in cells] == ["lloyd", "paper"]
    for c in cells:
        for k, v in expected[(c["control.law"], "loss10")].items():
            assert c[k] == (None if v is None else pytest.approx(v, rel=1e-9)), k
    assert {p.name for p in two.plots} >= {"mean_coverage-vs-control.law.png"}
    assert (tmp_path / "two" / "cells.md").read_text().count("\n") == 2 + len(cells)

    done: list[str] = []

    def kill_after_two(row: dict[str, Any], n: int, total: int) -> None:
        done.append(row["point"])
        if n == 2:
            raise Interrupt

    with pytest.raises(Interrupt):
        run_sweep(points, spec.cell_axes, tmp_path / "one", in_process_client, on_result=kill_after_two, plots=False)
    assert len(list((tmp_path / "one" / "runs").glob("*.json"))) == 2
    one = run_sweep(points, spec.cell_axes, tmp_path / "one", in_process_client, plots=False,
                    on_result=lambda row, n, total: done.append(row["point"]))
    assert (one.executed, one.skipped) == (2, 2)
    assert sorted(done) == sorted(p.key for p in points)
    assert spec_rows(one.rows) == spec_rows(rows)


def crash_on_paper(task: PointTask) -> dict[str, Any]:
    if task.values["control.law"] == "paper":
        raise RuntimeError("the simulator fell over")
    return run_point(task)


def test_a_crashing_run_is_recorded_failed_and_run_again_next_time(tmp_path: Path, in_process_client: Client) -> None:
    spec = load_spec(write_spec(tmp_path, {"control.law": ["paper", "lloyd"]}, {"mission.duration_s": 8}))
    points = resolve_points(spec)
    first = run_sweep(points, spec.cell_axes, tmp_path / "out", in_process_client, runner=crash_on_paper, plots=False)
    assert (first.executed, first.failed) == (2, 1)
    paper, lloyd = first.rows
    assert paper["status"] == "failed" and "RuntimeError: the simulator fell over" in paper["error"]
    assert "Traceback" in paper["error"] and paper.get("mean_coverage") is None
    assert lloyd["status"] == "ok" and lloyd["error"] is None
    cells = read_table(tmp_path / "out" / "cells.parquet")
    assert [(c["runs"], c["failed"], c["mean_coverage.n"]) for c in cells] == [(1, 1, 0), (1, 0, 1)]
    second = run_sweep(points, spec.cell_axes, tmp_path / "out", in_process_client, plots=False)
    assert (second.executed, second.skipped, second.failed) == (1, 1, 0)
    assert [r["status"] for r in second.rows] == ["ok", "ok"]
