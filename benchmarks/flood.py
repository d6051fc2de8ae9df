"""How large a flood of strangers the service absorbs with no real link lost (issue 12).

The service and the bundled fleet fly config/demo-3.yaml over UDP on 127.0.0.1 on the wall clock
(``--speedup``), in this process (one core); a child process floods the service's port with valid
HEARTBEATs of random system ids (``gcs.lab.flood``) at each rate of ``--rates`` for ``--phase-s``
wall seconds, after a baseline phase without a flood. Per phase: the stranger datagrams the
service read per second, those the kernel dropped, the vehicles' ``link_lost`` events, and the
control tick's wall time (median, p99, and their ratios to the baseline's).

Last line, JSON: ``{"stranger_datagrams_per_s": the highest rate read with 0 real links lost,
"real_links_lost": over all phases, "tick_p99_ms": the p99 in that phase}``.

    PYTHONPATH=. python benchmarks/flood.py [--rates 25000,50000,100000] [--phase-s 5] [--speedup 2]
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import vehicle_sim.clock
from gcs.config.loader import load_config
from gcs.edge.clock import ScaledClock
from gcs.edge.service import run_service
from gcs.lab.harness import sim_config, sim_setups
from gcs.mission.types import Phase
from gcs.station.ground_station import GroundStation
from vehicle_sim.runner import SimFleet

ROOT = Path(__file__).resolve().parents[1]
FLOODER = """
import asyncio, sys
from gcs.lab.flood import Flooder, stranger_heartbeats
async def main():
    f = Flooder(("127.0.0.1", int(sys.argv[1])), stranger_heartbeats(1000))
    print("ready", flush=True)
    n = await f.run(float(sys.argv[2]), float(sys.argv[3]), 0.005)
    print(n, flush=True)
    f.close()
asyncio.run(main())
"""


def _p99(values: list[float]) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))]


async def _run(rates: list[float], phase_s: float, speedup: float) -> list[dict[str, Any]]:
    base = sim_config(load_config(ROOT / "config" / "demo-3.yaml"), 0)
    cfg = dataclasses.replace(base, mission=dataclasses.replace(base.mission, duration_s=None))
    loop = asyncio.get_running_loop()
    clock = ScaledClock(speedup, monotonic=loop.time)
    fleet_clock = vehicle_sim.clock.ScaledClock(speedup, monotonic=loop.time)
    station = GroundStation(cfg)
    stop = asyncio.Event()
    ticks: list[tuple[float, float]] = []  # (wall s, tick wall s)
    lost: list[float] = []  # wall s of each link_lost
    phases: list[dict[str, Any]] = []
    fleets: list[SimFleet] = []

    def on_tick(now_s: float, tick_wall_s: float) -> None:
        ticks.append((time.perf_counter(), tick_wall_s))
        for event in station.take_events():
            if event["event"] == "link_lost":
                lost.append(time.perf_counter())

    def strangers() -> int:
        return sum(station.gate.counters.values())

    async def phase(rate: float, port: int) -> None:
        proc = None
        if rate > 0:
            proc = await asyncio.create_subprocess_exec(sys.executable, "-c", FLOODER, str(port), str(rate),
                                                        str(phase_s), stdout=asyncio.subprocess.PIPE)
            assert proc.stdout is not None
            await proc.stdout.readline()  # ready: the child's start-up is not in the phase
        start, before, lost_before = time.perf_counter(), strangers(), len(lost)
        if proc is None:
            await asyncio.sleep(phase_s)
            sent = 0
        else:
            assert proc.stdout is not None
            sent = int((await proc.stdout.readline()).decode() or 0)
            await proc.wait()
        await asyncio.sleep(0.2)  # the last datagrams read, the watchdog had its say
        wall_s = time.perf_counter() - start
        durations = [d for t, d in ticks if t >= start]
        phases.append({"rate_per_s": rate, "sent": sent, "read": strangers() - before,
                       "read_per_s": (strangers() - before) / wall_s, "kernel_dropped": max(0, sent - (strangers() - before)),
                       "links_lost": len(lost) - lost_before, "tick_median_ms": 1e3 * statistics.median(durations),
                       "tick_p99_ms": 1e3 * _p99(durations), "ticks": len(durations)})

    async def drive(port: int) -> None:
        fleet = SimFleet(sim_setups(cfg), gcs=("127.0.0.1", port), clock=fleet_clock, seed=cfg.sim.seed)
        fleets.append(fleet)
        await fleet.start()
        while sum(vm.phase is Phase.COVER for vm in station.planner.vehicles) < 2:
            await asyncio.sleep(0.1)
        try:
            for rate in [0.0, *rates]:
                await phase(rate, port)
        finally:
            stop.set()

    tasks: list[asyncio.Task[None]] = []

    def on_endpoints(endpoints: list[Any]) -> None:
        tasks.append(loop.create_task(drive(endpoints[0].local_address[1])))

    await run_service(station, clock, stop=stop, on_tick=on_tick, on_endpoints=on_endpoints,
                      install_signal_handlers=False, shutdown_grace_s=0.5)
    for task in tasks:
        await task
    for fleet in fleets:
        await fleet.stop()
    print(f"rebound slots: {station.fleet.counters['source_rebound']}, gate: {dict(station.gate.counters)}")
    return phases


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rates", default="25000,50000,100000", help="flood rates, datagrams/s (comma separated)")
    parser.add_argument("--phase-s", type=float, default=5.0, help="wall seconds per phase")
    parser.add_argument("--speedup", type=float, default=2.0, help="mission seconds per wall second")
    args = parser.parse_args()
    rates = [float(r) for r in args.rates.split(",")]
    phases = asyncio.run(_run(rates, args.phase_s, args.speedup))
    baseline = phases[0]
    for p in phases:
        print(f"flood {p['rate_per_s']:>9.0f}/s: sent {p['sent']:>7}, read {p['read_per_s']:>8.0f}/s, "
              f"kernel dropped {p['kernel_dropped']:>6}, links lost {p['links_lost']}, "
              f"tick median {p['tick_median_ms']:.2f} ms (x{p['tick_median_ms'] / baseline['tick_median_ms']:.2f}), "
              f"p99 {p['tick_p99_ms']:.2f} ms (x{p['tick_p99_ms'] / baseline['tick_p99_ms']:.2f})")
    clean = [p for p in phases[1:] if p["links_lost"] == 0]
    best = max(clean, key=lambda p: p["read_per_s"]) if clean else baseline
    print(json.dumps({"stranger_datagrams_per_s": round(best["read_per_s"] if clean else 0.0),
                      "real_links_lost": sum(p["links_lost"] for p in phases),
                      "tick_p99_ms": round(best["tick_p99_ms"], 3)}))


if __name__ == "__main__":
    main()
