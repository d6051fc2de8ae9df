"""Tick time with the run's files written off the flight path (the writer queue) and on it.

Flies the service and the bundled fleet over real UDP on 127.0.0.1 on the virtual clock (as the
tests do), with events, metrics, the .tlog and the journal written to a temporary folder, and
records the wall time of every tick with its sends and its log hand-off (``run_service``'s
``on_tick``). ``queue``: ``RunOutputs`` as the service runs it (writer task, journal thread).
``inline``: the same outputs with the writer task never started, so every write happens where it
is handed over (events and the journal's fsync on the tick, the tlog inside the datagram
handlers), as before the queue. Last line: JSON ``{"queue": {...}, "inline": {...}}`` with tick
p50/p99/max in ms.

Usage: ``python benchmarks/outputs_writer.py [--config config/demo-3.yaml] [--duration 300]``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import numpy as np  # noqa: E402
from virtual_time import loop_clocks, run_in_virtual_time  # noqa: E402

from gcs.config.loader import load_config  # noqa: E402
from gcs.config.schema import MissionConfig  # noqa: E402
from gcs.edge.journal import MissionJournal  # noqa: E402
from gcs.edge.outputs import RunOutputs  # noqa: E402
from gcs.edge.service import run_service  # noqa: E402
from gcs.lab.harness import sim_config, sim_setups  # noqa: E402
from gcs.station.ground_station import GroundStation  # noqa: E402
from vehicle_sim.runner import SimFleet  # noqa: E402


class InlineOutputs(RunOutputs):
    """The outputs with no writer task: every write where it is handed over."""

    def start(self) -> None:
        pass


async def fly(cfg: MissionConfig, outputs: RunOutputs, duration_s: float) -> list[float]:
    clock, fleet_clock = loop_clocks()
    ticks_s: list[float] = []
    fleets: list[SimFleet] = []
    tasks: list[asyncio.Task[None]] = []

    async def start_fleet(port: int) -> None:
        fleet = SimFleet(sim_setups(cfg), gcs=("127.0.0.1", port), clock=fleet_clock, seed=cfg.sim.seed)
        fleets.append(fleet)
        await fleet.start()

    def on_endpoints(endpoints: list[Any]) -> None:
        tasks.append(asyncio.get_running_loop().create_task(start_fleet(endpoints[0].local_address[1])))

    station = GroundStation(cfg, tlog=outputs.tlog)
    try:
        await run_service(station, clock, duration_s=duration_s, outputs=outputs, install_signal_handlers=False,
                          on_endpoints=on_endpoints, on_tick=lambda now_s, wall_s: ticks_s.append(wall_s),
                          journal=MissionJournal(outputs.folder / "journal.json"))
    finally:
        for task in tasks:
            await task
        for fleet in fleets:
            await fleet.stop()
    return ticks_s


def stats_ms(ticks_s: list[float]) -> dict[str, float]:
    a = np.asarray(ticks_s) * 1e3
    return {"ticks": int(a.size), "p50_ms": round(float(np.percentile(a, 50)), 3),
            "p99_ms": round(float(np.percentile(a, 99)), 3), "max_ms": round(float(a.max()), 3)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(ROOT / "config" / "demo-3.yaml"))
    parser.add_argument("--duration", type=float, default=300.0, help="mission seconds per run")
    args = parser.parse_args()
    cfg = sim_config(load_config(args.config), 0)
    result = {}
    for name, cls in (("queue", RunOutputs), ("inline", InlineOutputs)):
        with tempfile.TemporaryDirectory() as folder, cls(folder) as outputs:
            result[name] = stats_ms(run_in_virtual_time(fly(cfg, outputs, args.duration)))
        print(f"{name:7s} {result[name]}", flush=True)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
