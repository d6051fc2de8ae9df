"""``gcs experiment sweep SPEC.yaml --out DIR``: a grid of virtual-clock missions on Dask.

Every point of the spec (``gcs.lab.sweep_spec``) is validated before anything runs; then the
runs go to an embedded ``LocalCluster`` (one worker process per core, ``--workers``) or to an
existing Dask cluster (``--scheduler tcp://HOST:8786``: a workstation pool, dask-kubernetes,
dask-jobqueue; its workers need the ``gcs`` package installed). Progress (runs done / total,
ETA) goes to the terminal; the dashboard link is printed when the scheduler serves one.
A rerun with the same ``--out`` skips the finished runs (by config hash) and rewrites the tables.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path
from typing import Any

from gcs.cli.mission import check_out_folder
from gcs.lab.sweep_spec import describe, load_spec, resolve_points


def add_parser(experiments: Any) -> None:
    """Register ``sweep`` under ``gcs experiment``."""
    p = experiments.add_parser("sweep", help="a grid of missions (axes over config keys, seeds, faults) on Dask")
    p.add_argument("spec", type=Path, help="sweep spec YAML (base config, set, axes, replicates)")
    p.add_argument("--out", type=Path, required=True, help="results folder (runs/, runs.parquet, cells.*, plots/)")
    p.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler (tcp://HOST:8786)")
    p.add_argument("--workers", type=int, default=None, help="worker processes of the embedded cluster (default: cores)")
    p.add_argument("--dashboard", default=":8787", help="embedded cluster's dashboard address (default :8787)")
    p.add_argument("--no-dashboard", action="store_true", help="no dashboard for the embedded cluster")
    p.add_argument("--no-live", action="store_true", help="a line per run instead of the progress bar")
    p.set_defaults(func=cmd_sweep)


class _Progress:
    """Runs done / total with an ETA: a rich bar on a terminal, else one line per run."""

    def __init__(self, total: int, live: bool) -> None:
        self.total, self.live = total, live
        self.started_s = time.perf_counter()
        self._bar: Any = None
        if live and total:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self._bar = Progress(TextColumn("sweep"), BarColumn(), MofNCompleteColumn(), TextColumn("ETA"),
                                 TimeRemainingColumn())
            self._task = self._bar.add_task("runs", total=total)
            self._bar.start()

    def __call__(self, row: dict[str, Any], done: int, total: int) -> None:
        from gcs.lab.sweep import eta_s

        if self._bar is not None:
            self._bar.update(self._task, completed=done, total=total)  # total: the runs not already done
            if row.get("status") != "ok":
                self._bar.console.print(f"failed: {row['point']}")
            return
        eta = eta_s(self.started_s, done, total)
        cov = row.get("mean_coverage")
        what = row["status"] if cov is None else f"{row['status']}, mean coverage {cov:.3f}"
        print(f"run {done}/{total} ({what}): {row['point']}; ETA {'n/a' if eta is None else f'{eta:.0f} s'}",
              flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()


def cmd_sweep(args: argparse.Namespace) -> int:
    spec = load_spec(args.spec)
    points = resolve_points(spec)  # every point validated before anything runs
    check_out_folder(args.out)
    from gcs.lab.sweep import dashboard_link, open_client, run_sweep  # Dask is imported only now
    print(f"gcs experiment sweep: {describe(spec, points)}; results in {args.out}", flush=True)
    dashboard = None if args.no_dashboard else args.dashboard
    with open_client(args.scheduler, args.workers, dashboard) as client:
        link = None if args.scheduler is None and dashboard is None else dashboard_link(client)
        if link is not None and args.scheduler is None and importlib.util.find_spec("bokeh") is None:
            link += " (its pages need bokeh, which is not installed)"
        info = client.scheduler_info()
        print(f"Dask: {info['address']}, {len(info.get('workers', {}))} workers; dashboard: "
              f"{link or 'off'}", flush=True)
        progress = _Progress(len(points), live=sys.stdout.isatty() and not args.no_live)
        try:
            result = run_sweep(points, spec.cell_axes, args.out, client, on_result=progress)
        finally:
            progress.close()
    print(f"{result.executed} runs now, {result.skipped} already done, {result.failed} failed; "
          f"{len(result.rows)} rows in {args.out / 'runs.parquet'}, {len(result.cells)} cells in "
          f"{args.out / 'cells.parquet'}, {len(result.plots)} plots in {args.out / 'plots'}", flush=True)
    print((args.out / "cells.md").read_text(encoding="utf-8"), end="", flush=True)
    return 0 if all(r.get("status") == "ok" for r in result.rows) else 1
