"""Benchmark: the ground station against 10, 50 and 100 simulated vehicles over UDP at 10 Hz control.

The simulated fleet runs in a separate process (its own core), sending real MAVLink over UDP on
127.0.0.1 to the service, which runs in this process in real time. All vehicles launch at once
into a 100 m x 100 m square and cover it. For each fleet size it measures, after a warm-up:

- tick duration (snapshot -> control step -> mission update -> encode and send), p50 / p99;
- telemetry-to-setpoint latency: age of the position each setpoint was computed from, p50 / p99;
- setpoint gaps: intervals between consecutive setpoints to a streaming vehicle longer than its
  autopilot's timeout (ArduPilot 3 s; PX4 1 s). Must be 0.

Usage: ``python benchmarks/gcs_scale.py [--sizes 10 50 100] [--seconds 40]``. Prints a table; the
last line is one JSON object keyed by fleet size.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import multiprocessing as mp
import statistics
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs.config.loader import parse_config  # noqa: E402
from gcs.config.schema import MissionConfig  # noqa: E402
from gcs.edge.clock import ScaledClock  # noqa: E402
from gcs.edge.service import run_service  # noqa: E402
from gcs.mission.types import Phase  # noqa: E402
from gcs.station.ground_station import GroundStation  # noqa: E402

SIDE_M = 100.0


def scale_config(n: int) -> MissionConfig:
    """n vehicles with access points spread around a 100 m square, bases 2 m outside."""
    vehicles = []
    for i in range(n):
        s = (i + 0.5) / n * 4 * SIDE_M  # arc length along the boundary
        edge, u = int(s // SIDE_M), s % SIDE_M
        access, base = {
            0: ((0.0, u), (-2.0, u)),
            1: ((u, SIDE_M), (u, SIDE_M + 2.0)),
            2: ((SIDE_M, SIDE_M - u), (SIDE_M + 2.0, SIDE_M - u)),
            3: ((SIDE_M - u, 0.0), (SIDE_M - u, -2.0)),
        }[edge]
        vehicles.append({"system_id": i + 1, "access_ned_m": list(access), "base_ned_m": list(base),
                         "altitude_m": 5.0, "speed_limit_m_s": 5.0, "autopilot": "arducopter"})
    return parse_config({
        "mission": {"duration_s": None, "cycles": 1, "control_rate_hz": 10, "launch_interval_s": 0,
                    "swap_s": 25, "field_count": n},
        "region": {"vertices_ned_m": [[0, 0], [0, SIDE_M], [SIDE_M, SIDE_M], [SIDE_M, 0]]},
        "origin": {"lat_deg": 47.3977, "lon_deg": 8.5456, "alt_m": 0.0},
        "control": {"law": "lloyd", "sensor_radius_m": 10.0, "arrive_radius_m": 0.5},
        "link": {"connection": "udpin:127.0.0.1:0", "heartbeat_timeout_s": 3.0},
        "battery_model": "battery/lipo3s-hover.yaml",
        "vehicles": vehicles,
    }, ROOT / "config")


def _sim_process(n: int, port: int, seconds: float) -> None:
    from gcs.lab.harness import sim_setups
    from vehicle_sim.runner import SimFleet

    async def main() -> None:
        fleet = SimFleet(sim_setups(scale_config(n)), gcs=("127.0.0.1", port), tick_s=0.05)
        await fleet.run(seconds)

    asyncio.run(main())


def _percentile(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else math.nan


def measure(n: int, seconds: float, warmup_s: float) -> dict[str, Any]:
    cfg = scale_config(n)
    station = GroundStation(cfg)
    ticks: list[float] = []
    latencies: list[float] = []
    last_sent: dict[int, float] = {}
    gaps = 0
    peak = [0]
    procs: list[mp.Process] = []

    def on_endpoints(endpoints: list[Any]) -> None:
        port = endpoints[0].local_address[1]
        proc = mp.get_context("spawn").Process(target=_sim_process, args=(n, port, seconds + 5.0), daemon=True)
        proc.start()
        procs.append(proc)

    def on_tick(now_s: float, tick_wall_s: float) -> None:
        nonlocal gaps
        snap = station.last_snapshot
        if snap is None:
            return
        streaming = station.planner.control_view().streaming
        for i, sysid in enumerate(station.system_ids):
            sent = station.last_setpoint_s.get(int(sysid))
            if sent is None or not streaming[i]:
                last_sent.pop(int(sysid), None)
                continue
            previous = last_sent.get(int(sysid))
            if previous is not None and sent - previous > 3.0:
                gaps += 1
            last_sent[int(sysid)] = sent
        if now_s < warmup_s:
            return
        ticks.append(tick_wall_s * 1e3)
        covering = [vm.phase == Phase.COVER for vm in station.planner.vehicles]
        peak[0] = max(peak[0], sum(covering))
        if any(covering):
            rows = [snap.index_of(int(s)) for s, c in zip(station.system_ids, covering) if c]
            latencies.extend((snap.position_age_s[rows] * 1e3).tolist())

    async def run() -> None:
        await run_service(station, ScaledClock(1.0), duration_s=seconds, install_signal_handlers=False,
                          on_endpoints=on_endpoints, on_tick=on_tick, shutdown_grace_s=0.0)

    try:
        asyncio.run(run())
    finally:
        for proc in procs:
            proc.join(timeout=10.0)
            if proc.is_alive():
                proc.terminate()
    covering = peak[0]
    return {"tick_p50_ms": round(_percentile(ticks, 50), 3), "tick_p99_ms": round(_percentile(ticks, 99), 3),
            "latency_p50_ms": round(_percentile(latencies, 50), 2), "latency_p99_ms": round(_percentile(latencies, 99), 2),
            "setpoint_gaps": gaps, "ticks": len(ticks), "covering_peak": covering,
            "tick_mean_ms": round(statistics.fmean(ticks), 3) if ticks else math.nan}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 50, 100])
    parser.add_argument("--seconds", type=float, default=40.0, help="real seconds per fleet size")
    parser.add_argument("--warmup", type=float, default=15.0, help="seconds before measuring (launch, transit)")
    args = parser.parse_args()
    results: dict[str, dict[str, Any]] = {}
    print(f"{'N':>5} {'tick p50':>9} {'tick p99':>9} {'lat p50':>8} {'lat p99':>8} {'gaps':>5} {'covering':>9}")
    for n in args.sizes:
        r = measure(n, args.seconds, args.warmup)
        results[str(n)] = r
        print(f"{n:5d} {r['tick_p50_ms']:8.2f}ms {r['tick_p99_ms']:8.2f}ms {r['latency_p50_ms']:7.1f}ms "
              f"{r['latency_p99_ms']:7.1f}ms {r['setpoint_gaps']:5d} {r['covering_peak']:5d}/{n}", flush=True)
    print(json.dumps(results))


if __name__ == "__main__":
    main()
