"""Run a sweep's points on a Dask cluster, resumably, and write its tables.

Each point (``gcs.lab.sweep_spec``) is one persistent mission on the virtual clock through the
full MAVLink path (``gcs.lab.experiments.run_persistent``: the ground station and the simulated
fleet exchanging real MAVLink bytes), run by ``run_point`` in a Dask worker: the task carries the
resolved config itself, so a worker needs the ``gcs`` package but none of the mission's files.

``run_sweep(points, cell_axes, out_dir, client)`` submits every point whose config hash has no
finished record yet, and as each run comes back writes its record to ``runs/<hash>.json`` (a
run that raised is recorded ``failed`` with its traceback, and the sweep goes on; failed runs
are run again on the next call). Then it writes, from every point's record:

- ``runs.parquet``: one row per point in grid order: ``index``, ``point``, ``config_hash``,
  ``status``, ``error``, each axis by its path, and every summary field (``control`` flattened
  to ``control.<gain>``). Only ``wall_s`` and ``realtime_factor`` depend on the machine; every
  other column is the same on 1 worker and on N.
- ``cells.parquet`` and ``cells.md``: the per-cell aggregates (``gcs.lab.aggregate``).
- ``plots/<metric>-vs-<axis>.png`` (``gcs.lab.sweep_report``).

``open_client`` gives a client of an embedded ``LocalCluster`` (one single-threaded worker
process per core) or of an existing cluster by its scheduler address.
"""

from __future__ import annotations

import json
import os
import time
import traceback
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq
from distributed import Client, LocalCluster, as_completed

from gcs.config.schema import MissionConfig
from gcs.lab.aggregate import aggregate
from gcs.lab.experiments import run_persistent
from gcs.lab.sweep_report import cells_markdown, plot_cells
from gcs.lab.sweep_spec import Scalar, SweepPoint
from vehicle_sim.faults import Faults

MACHINE_COLUMNS = ("wall_s", "realtime_factor")
"""Columns that depend on the machine and its load, not on the spec."""
ResultCallback = Callable[[dict[str, Any], int, int], None]
"""``on_result(row, done, total)`` after each run comes back (done counts this call's runs)."""


@dataclass(frozen=True)
class PointTask:
    """What a worker needs for one run: the resolved config, its link faults and the point."""

    index: int
    key: str
    config_hash: str
    values: Mapping[str, Scalar]
    cfg: MissionConfig
    faults: Mapping[int, Faults]


def task_of(point: SweepPoint) -> PointTask:
    return PointTask(point.index, point.key, point.config_hash, dict(point.values), point.cfg, dict(point.faults))


def _head(task: PointTask) -> dict[str, Any]:
    return {"index": task.index, "point": task.key, "config_hash": task.config_hash} | dict(task.values)


def summary_columns(summary: Mapping[str, Any]) -> dict[str, Any]:
    """A run summary as flat columns (``control: {gamma: ..}`` -> ``control.gamma``)."""
    out: dict[str, Any] = {}
    for k, v in summary.items():
        if isinstance(v, Mapping):
            out |= {f"{k}.{kk}": vv for kk, vv in v.items()}
        else:
            out[k] = v
    return out


def failed_row(task: PointTask, error: str) -> dict[str, Any]:
    """The record of a run that raised (or whose worker died): status ``failed`` and why."""
    return _head(task) | {"status": "failed", "error": error}


def run_point(task: PointTask) -> dict[str, Any]:
    """Fly one point (in a worker) and return its record; an exception is caught and recorded."""
    try:
        result = run_persistent(task.cfg, faults=task.faults)
    except Exception:  # noqa: BLE001 - any crash of one run is recorded and the sweep goes on
        return failed_row(task, traceback.format_exc())
    row = _head(task) | {"status": "ok", "error": None}
    for k, v in summary_columns(result.summary).items():
        row.setdefault(k, v)  # an axis column (the spec's value) wins over the same summary field
    return row


class RunStore:
    """Finished runs' records, one JSON file per config hash under ``folder`` (written whole:
    a file is complete or absent, so a killed sweep leaves only complete records)."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        folder.mkdir(parents=True, exist_ok=True)

    def path(self, config_hash: str) -> Path:
        return self.folder / f"{config_hash}.json"

    def get(self, config_hash: str) -> dict[str, Any] | None:
        p = self.path(config_hash)
        if not p.is_file():
            return None
        row: dict[str, Any] = json.loads(p.read_text(encoding="utf-8"))
        return row

    def finished(self, config_hash: str) -> bool:
        row = self.get(config_hash)
        return row is not None and row.get("status") == "ok"

    def put(self, row: Mapping[str, Any]) -> None:
        p = self.path(str(row["config_hash"]))
        tmp = p.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(row), encoding="utf-8")
        tmp.replace(p)


@dataclass
class SweepResult:
    """A sweep's rows (grid order) and cells; how many runs ran now, were skipped, failed."""

    rows: list[dict[str, Any]]
    cells: list[dict[str, Any]]
    executed: int
    skipped: int
    failed: int
    out_dir: Path
    plots: list[Path] = field(default_factory=list)


def _columns(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    cols: dict[str, None] = {}
    for r in rows:
        cols |= dict.fromkeys(r)
    return list(cols)


def write_table(rows: Sequence[Mapping[str, Any]], path: Path) -> Path:
    """Rows as a Parquet table (columns: the union of the rows' keys, first seen first)."""
    cols = _columns(rows)
    table = pa.table({c: pa.array([r.get(c) for r in rows]) for c in cols})
    tmp = path.with_suffix(".tmp")
    pq.write_table(table, tmp)
    tmp.replace(path)
    return path


def read_table(path: Path) -> list[dict[str, Any]]:
    """A table written by :func:`write_table`, as rows."""
    rows: list[dict[str, Any]] = pq.read_table(path).to_pylist()
    return rows


def run_sweep(points: Sequence[SweepPoint], cell_axes: Sequence[str], out_dir: str | Path, client: Client, *,
              on_result: ResultCallback | None = None,
              runner: Callable[[PointTask], dict[str, Any]] = run_point, plots: bool = True) -> SweepResult:
    """Run every point not yet finished on ``client``'s cluster, then write the tables (module
    docstring). Points with the same config hash run once. An exception from ``on_result``
    (or a KeyboardInterrupt) cancels what has not come back and propagates; the records
    written so far stay, so the next call skips them."""
    out = Path(out_dir)
    store = RunStore(out / "runs")
    unique = {p.config_hash: p for p in reversed(points)}  # the first point of each hash
    todo = sorted((p for h, p in unique.items() if not store.finished(h)), key=lambda p: p.index)
    token = uuid.uuid4().hex[:8]
    futures = {client.submit(runner, task_of(p), key=f"sweep-run-{p.config_hash[:16]}-{token}", pure=False): p
               for p in todo}
    executed = failed = 0
    try:
        for fut in as_completed(futures):
            point = futures[fut]
            try:
                row = fut.result()
            except Exception:  # noqa: BLE001 - a worker that died, a result that did not unpickle
                row = failed_row(task_of(point), traceback.format_exc())
            store.put(row)
            executed += 1
            failed += row.get("status") != "ok"
            if on_result is not None:
                on_result(row, executed, len(todo))
    finally:
        client.cancel(list(futures))
    rows = table_rows(points, store)
    return write_outputs(rows, cell_axes, out, executed=executed, skipped=len(unique) - len(todo), failed=failed,
                         plots=plots)


def table_rows(points: Sequence[SweepPoint], store: RunStore) -> list[dict[str, Any]]:
    """Each point's record in grid order, its index, name and axis values from the current spec
    (a record found by hash may come from another spec that reached the same config)."""
    rows = []
    for p in points:
        rec = store.get(p.config_hash)
        if rec is None:
            rec = failed_row(task_of(p), "not run (the sweep was interrupted)")
        head = _head(task_of(p)) | {"status": rec.get("status"), "error": rec.get("error")}
        rows.append(head | {k: v for k, v in rec.items() if k not in head})
    return rows


def write_outputs(rows: list[dict[str, Any]], cell_axes: Sequence[str], out: Path, *, executed: int = 0,
                  skipped: int = 0, failed: int = 0, plots: bool = True) -> SweepResult:
    """runs.parquet, cells.parquet, cells.md and (with ``plots``) the plots of ``rows`` under ``out``."""
    cells = aggregate(rows, cell_axes)
    write_table(rows, out / "runs.parquet")
    write_table(cells, out / "cells.parquet")
    (out / "cells.md").write_text(cells_markdown(cells, cell_axes), encoding="utf-8")
    drawn = plot_cells(cells, cell_axes, out / "plots") if plots else []
    return SweepResult(rows, cells, executed, skipped, failed, out, drawn)


# ----------------------------------------------------------------------------- clusters
@contextmanager
def open_client(scheduler: str | None = None, n_workers: int | None = None,
                dashboard_address: str | None = ":8787") -> Iterator[Client]:
    """A Dask client: of the cluster at ``scheduler`` (``tcp://host:8786``), else of an embedded
    ``LocalCluster`` of ``n_workers`` (default: one per core) single-threaded worker processes,
    with its dashboard at ``dashboard_address`` (None: no dashboard). Closed on exit."""
    if scheduler is not None:
        with Client(scheduler) as client:
            yield client
        return
    n = n_workers if n_workers is not None else (os.cpu_count() or 1)
    with local_cluster(n, dashboard_address=dashboard_address) as cluster, Client(cluster) as client:
        yield client


def local_cluster(n_workers: int, *, processes: bool = True, dashboard_address: str | None = None) -> LocalCluster:
    """A ``LocalCluster`` over TCP on 127.0.0.1 (scheduler on a free port) of ``n_workers`` single-threaded
    workers (processes, or threads of this process). Without ``dashboard_address`` there is no
    dashboard and the scheduler's small HTTP server (health, metrics) takes a free port too."""
    extra = {} if dashboard_address is not None else {"scheduler_kwargs": {"dashboard": False,
                                                                            "dashboard_address": "127.0.0.1:0"}}
    return LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=processes, host="127.0.0.1", protocol="tcp://",
                        scheduler_port=0, dashboard_address=dashboard_address, **extra)


def dashboard_link(client: Client) -> str | None:
    """The cluster's dashboard URL, or None when its scheduler serves none (no bokeh, or off)."""
    services = client.scheduler_info().get("services", {})
    return str(client.dashboard_link) if "dashboard" in services else None


def eta_s(started_s: float, done: int, total: int, now_s: float | None = None) -> float | None:
    """Seconds left at the mean pace so far (None before the first run is back)."""
    if done <= 0:
        return None
    elapsed = (time.perf_counter() if now_s is None else now_s) - started_s
    return elapsed / done * (total - done)
