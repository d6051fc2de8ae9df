"""Sweep benchmark: 8 one-hour missions of config/persistent-7.yaml (seeds 0-7, each vehicle's link
losing 10 % of its datagrams) through ``gcs.lab.sweep.run_sweep``, on a LocalCluster of 1 worker
process and then of 2, each into a fresh results folder.

Wall times count the sweep only (submit to last table written), not the cluster's start, which is
printed apart. The two tables must be equal but for the wall-time columns (``tables_equal``).
``concurrency_2_workers`` (the runs' own wall times summed, over the 2-worker sweep's wall time)
is near 2 when both workers were busy all along; a speedup below it means the runs themselves
went slower side by side, as on a machine whose cores are shared with other work (the load
average is printed). The last line is one JSON object: ``runs``, ``wall_1_worker_s``,
``wall_2_workers_s``, ``speedup`` and more.

Usage: ``python benchmarks/sweep.py [--runs 8] [--duration 3600]``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from distributed import Client  # noqa: E402

from gcs.lab.sweep import MACHINE_COLUMNS, local_cluster, run_sweep  # noqa: E402
from gcs.lab.sweep_spec import load_spec, resolve_points  # noqa: E402


def timed_sweep(spec_path: Path, out: Path, workers: int) -> tuple[float, float, list[dict[str, object]]]:
    """(cluster start s, sweep wall s, rows) of the spec on a fresh LocalCluster of ``workers``."""
    spec = load_spec(spec_path)
    points = resolve_points(spec)
    t0 = time.perf_counter()
    with local_cluster(workers) as cluster, Client(cluster) as client:
        client.wait_for_workers(workers)
        t1 = time.perf_counter()
        result = run_sweep(points, spec.cell_axes, out, client, plots=False,
                           on_result=lambda row, n, total: print(f"  {workers} worker(s): {n}/{total} {row['point']} "
                                                                 f"{row['status']} wall {row.get('wall_s')} s",
                                                                 flush=True))
        t2 = time.perf_counter()
    return t1 - t0, t2 - t1, result.rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=8)
    parser.add_argument("--duration", type=float, default=3600.0, help="mission seconds per run")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="sweep-bench-") as tmp:
        folder = Path(tmp)
        spec_path = folder / "sweep.yaml"
        spec_path.write_text(yaml.safe_dump({
            "base": str(ROOT / "config" / "persistent-7.yaml"),
            "set": {"mission.duration_s": args.duration},
            "axes": {"sim.seed": {"range": args.runs}, "fault": ["loss10"]}}), encoding="utf-8")
        load0 = os.getloadavg()[0]
        start1, wall1, rows1 = timed_sweep(spec_path, folder / "one", 1)
        start2, wall2, rows2 = timed_sweep(spec_path, folder / "two", 2)
        load1 = os.getloadavg()[0]

    def strip(rows: list[dict[str, object]]) -> list[dict[str, object]]:
        return [{k: v for k, v in r.items() if k not in MACHINE_COLUMNS} for r in rows]

    run_wall = [float(r["wall_s"]) for r in rows1 if r.get("wall_s") is not None]  # type: ignore[arg-type]
    run_wall2 = [float(r["wall_s"]) for r in rows2 if r.get("wall_s") is not None]  # type: ignore[arg-type]
    out = {"runs": args.runs, "mission_s_each": args.duration, "wall_1_worker_s": round(wall1, 1),
           "wall_2_workers_s": round(wall2, 1), "speedup": round(wall1 / wall2, 2),
           "cluster_start_1_s": round(start1, 1), "cluster_start_2_s": round(start2, 1),
           "mean_run_wall_1_worker_s": round(sum(run_wall) / len(run_wall), 1) if run_wall else None,
           "concurrency_2_workers": round(sum(run_wall2) / wall2, 2),
           "ok": sum(r["status"] == "ok" for r in rows1 + rows2), "tables_equal": strip(rows1) == strip(rows2),
           "cpus": os.cpu_count(), "load_avg_1min": [round(load0, 2), round(load1, 2)]}
    print(f"{args.runs} missions of {args.duration:.0f} s: 1 worker {wall1:.1f} s, 2 workers {wall2:.1f} s, "
          f"speedup {wall1 / wall2:.2f} (load average {load0:.1f} -> {load1:.1f} on {os.cpu_count()} cores)")
    print(json.dumps(out))
    return 0 if out["tables_equal"] and out["ok"] == 2 * args.runs else 1


if __name__ == "__main__":
    raise SystemExit(main())
