"""Benchmark: where a virtual-clock mission (``gcs.simharness.VirtualMission``) spends its time.

Runs the ground station and its simulated fleet through the MAVLink path (real bytes, no sockets)
for ``--seconds`` of mission time after ``--warmup`` mission seconds, ``--repeats`` times, and
prints the median CPU and wall time per simulated hour and their split into

- ``vehicle_sim``: ``FleetStepper.step`` (the simulated vehicles and their fault channels);
- ``gcs.handle_bytes``: decode, fleet.apply, command and stream bookkeeping;
- ``gcs.tick``: the control tick, of which ``compute_step`` (gcs/control) and the 1 Hz metrics
  row's ``coverage_quality`` are shown apart;
- ``deliver``: ground datagrams into the vehicles' uplinks.

CPU time (``time.process_time``) is the figure to compare on a shared machine; wall time is
printed next to it. ``--profile N`` adds a cProfile of one more run with the top N functions by
own time. The last line is one JSON object.

Usage: ``python benchmarks/virtual_mission_profile.py [--config config/persistent-7.yaml]
[--scale 100] [--seconds 300] [--warmup 900] [--repeats 3] [--profile 30]``.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import pstats
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import gcs.station.ground_station as gcs_core  # noqa: E402
from gcs.config.loader import load_config  # noqa: E402
from gcs.config.schema import MissionConfig  # noqa: E402
from gcs.lab.harness import VirtualMission  # noqa: E402

PARTS = ("vehicle_sim", "gcs.handle_bytes", "gcs.tick", "compute_step", "coverage_quality", "deliver")


class _Timers:
    """CPU seconds per part, by wrapping the callables (about 0.3 us per call of overhead)."""

    def __init__(self) -> None:
        self.cpu_s = dict.fromkeys(PARTS, 0.0)
        self.calls = dict.fromkeys(PARTS, 0)

    def wrap(self, part: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        clock = time.process_time
        cpu, calls = self.cpu_s, self.calls

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                cpu[part] += clock() - t0
                calls[part] += 1
        return timed


def _config(args: argparse.Namespace) -> MissionConfig:
    if args.scale:
        from gcs_scale import scale_config
        return scale_config(args.scale)
    return load_config(ROOT / args.config)


def run_once(args: argparse.Namespace) -> dict[str, Any]:
    """One mission: warm up untimed, then time ``args.seconds`` of mission time by part."""
    vm = VirtualMission(_config(args))
    vm.run(args.warmup, stop_when_finished=False)
    timers = _Timers()
    station, fleet = vm.station, vm.fleet
    fleet.step = timers.wrap("vehicle_sim", fleet.step)  # type: ignore[method-assign]
    fleet.deliver = timers.wrap("deliver", fleet.deliver)  # type: ignore[method-assign]
    station.handle_bytes = timers.wrap("gcs.handle_bytes", station.handle_bytes)  # type: ignore[method-assign]
    station.tick = timers.wrap("gcs.tick", station.tick)  # type: ignore[method-assign]
    saved = gcs_core.compute_step, gcs_core.coverage_quality
    gcs_core.compute_step = timers.wrap("compute_step", saved[0])  # type: ignore[assignment]
    gcs_core.coverage_quality = timers.wrap("coverage_quality", saved[1])  # type: ignore[assignment]
    try:
        t_wall, t_cpu, t0 = time.perf_counter(), time.process_time(), vm.now_s
        vm.run(args.seconds, stop_when_finished=False)
        cpu, wall, mission_s = time.process_time() - t_cpu, time.perf_counter() - t_wall, vm.now_s - t0
    finally:
        gcs_core.compute_step, gcs_core.coverage_quality = saved
    per_h = 3600.0 / mission_s
    return {"cpu_s_per_sim_h": cpu * per_h, "wall_s_per_sim_h": wall * per_h,
            "parts_cpu_s_per_sim_h": {k: v * per_h for k, v in timers.cpu_s.items()},
            "calls": timers.calls, "mission_s": mission_s,
            "tick_ms": 1e3 * timers.cpu_s["gcs.tick"] / max(1, timers.calls["gcs.tick"])}


def profile_once(args: argparse.Namespace, top: int) -> str:
    vm = VirtualMission(_config(args))
    vm.run(args.warmup, stop_when_finished=False)
    prof = cProfile.Profile()
    prof.runcall(vm.run, args.seconds, stop_when_finished=False)
    out = io.StringIO()
    pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(top)
    return out.getvalue()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="config/persistent-7.yaml")
    parser.add_argument("--scale", type=int, default=0, help="benchmarks/gcs_scale.scale_config(N) instead")
    parser.add_argument("--seconds", type=float, default=300.0, help="timed mission seconds per run")
    parser.add_argument("--warmup", type=float, default=900.0, help="untimed mission seconds first")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--profile", type=int, default=0, help="top N functions of one profiled run")
    args = parser.parse_args()
    runs = [run_once(args) for _ in range(args.repeats)]
    med: dict[str, Any] = {
        "cpu_s_per_sim_h": statistics.median(r["cpu_s_per_sim_h"] for r in runs),
        "wall_s_per_sim_h": statistics.median(r["wall_s_per_sim_h"] for r in runs),
        "tick_ms": statistics.median(r["tick_ms"] for r in runs),
        "parts_cpu_s_per_sim_h": {p: statistics.median(r["parts_cpu_s_per_sim_h"][p] for r in runs) for p in PARTS},
    }
    name = f"scale_config({args.scale})" if args.scale else args.config
    print(f"{name}: {args.seconds:g} mission s after {args.warmup:g} s, median of {args.repeats}")
    print(f"  CPU  {med['cpu_s_per_sim_h']:8.1f} s per simulated hour   (4 h: {4 * med['cpu_s_per_sim_h']:.0f} s)")
    print(f"  wall {med['wall_s_per_sim_h']:8.1f} s per simulated hour   (4 h: {4 * med['wall_s_per_sim_h']:.0f} s)")
    print(f"  tick {med['tick_ms']:8.3f} ms CPU mean")
    for part in PARTS:
        v = med["parts_cpu_s_per_sim_h"][part]
        inner = "   (inside gcs.tick)" if part in ("compute_step", "coverage_quality") else ""
        print(f"  {part:18s} {v:8.1f} s/h  {100 * v / med['cpu_s_per_sim_h']:5.1f} %{inner}")
    if args.profile:
        print(profile_once(args, args.profile))
    print(json.dumps({"config": name, "seconds": args.seconds, "warmup": args.warmup, "median": med,
                      "runs": [{k: r[k] for k in ("cpu_s_per_sim_h", "wall_s_per_sim_h", "tick_ms")} for r in runs]}))


if __name__ == "__main__":
    main()
