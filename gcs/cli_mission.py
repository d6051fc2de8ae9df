"""``gcs run`` (real autopilots or SITL) and ``gcs sim`` (the bundled fleet over real UDP)."""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import time
from pathlib import Path
from typing import Any

from gcs.clock import ScaledClock
from gcs.config import MissionConfig, load_config
from gcs.core import GroundStation
from gcs.outputs import RunOutputs
from gcs.service import ServiceResult, make_status_printer, run_service


def default_out_dir(kind: str) -> Path:
    return Path("runs") / f"{kind}-{time.strftime('%Y%m%d-%H%M%S')}"


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", required=True, type=Path, help="mission YAML (see config/)")
    p.add_argument("--out", type=Path, default=None, help="folder for events.jsonl, metrics.jsonl, telemetry.tlog")
    p.add_argument("--duration", type=float, default=None, help="stop after this many mission seconds (then bring everyone home)")
    p.add_argument("--no-live", action="store_true", help="print summary lines instead of the live table")


def add_parser(subparsers: Any) -> None:
    run = subparsers.add_parser("run", help="fly a mission on real autopilots or SITL over MAVLink")
    _add_common(run)
    run.set_defaults(func=cmd_run)
    sim = subparsers.add_parser("sim", help="fly a mission on the bundled simulated fleet over UDP on 127.0.0.1")
    _add_common(sim)
    sim.add_argument("--speedup", type=float, default=None, help="mission time / wall time (default: config sim.speedup)")
    sim.add_argument("--port", type=int, default=0, help="ground station UDP port on 127.0.0.1 (0: any free port)")
    sim.set_defaults(func=cmd_sim)


async def _fly(cfg: MissionConfig, clock: ScaledClock, args: argparse.Namespace, kind: str,
               before: Any = None) -> ServiceResult:
    out = args.out or default_out_dir(kind)
    with RunOutputs(out, tlog_offset_s=time.time()) as outputs:
        station = GroundStation(cfg, tlog=outputs.tlog)
        show, close = make_status_printer(station, live=False if args.no_live else None)
        print(f"gcs {kind}: {len(cfg.vehicles)} vehicles, law {cfg.control.law}, outputs in {out}", flush=True)
        try:
            result = await run_service(station, clock, duration_s=args.duration, outputs=outputs, status=show,
                                       on_endpoints=before)
        finally:
            close()
        c = station.planner.counters()
        print(f"gcs {kind}: {result.reason} after {result.mission_s:.1f} s mission time; dockings "
              f"{c['dockings_succeeded']}/{c['dockings_attempted']}, fail-safe {c['failsafe_activations']}", flush=True)
    return result


def cmd_run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    result = asyncio.run(_fly(cfg, ScaledClock(1.0), args, "run"))
    return 0 if result.finished or result.reason in ("duration", "stopped") else 1


def sim_config(cfg: MissionConfig, port: int) -> MissionConfig:
    """The mission with every vehicle on one local UDP port (where the bundled fleet sends)."""
    conn = f"udpin:127.0.0.1:{port}"
    vehicles = tuple(dataclasses.replace(v, connection=conn) for v in cfg.vehicles)
    return dataclasses.replace(cfg, link=dataclasses.replace(cfg.link, connection=conn), vehicles=vehicles)


async def fly_simulated(cfg: MissionConfig, args: argparse.Namespace, speedup: float) -> ServiceResult:
    """The service and the bundled fleet in one event loop, exchanging UDP on 127.0.0.1."""
    from gcs.simharness import sim_setups
    from vehicle_sim.runner import SimFleet

    clock = ScaledClock(speedup)
    fleets: list[SimFleet] = []

    def start_fleet(endpoints: list[Any]) -> None:
        host, port = endpoints[0].local_address
        fleet = SimFleet(sim_setups(cfg), gcs=("127.0.0.1", port), speedup=speedup, seed=cfg.sim.seed)
        fleets.append(fleet)
        task = asyncio.get_running_loop().create_task(fleet.start())
        fleet_tasks.append(task)

    fleet_tasks: list[asyncio.Task[None]] = []
    try:
        return await _fly(cfg, clock, args, "sim", before=start_fleet)
    finally:
        for task in fleet_tasks:
            await task
        for fleet in fleets:
            await fleet.stop()


def cmd_sim(args: argparse.Namespace) -> int:
    cfg = sim_config(load_config(args.config), args.port)
    speedup = args.speedup if args.speedup is not None else cfg.sim.speedup
    result = asyncio.run(fly_simulated(cfg, args, speedup))
    return 0 if result.finished or result.reason in ("duration", "stopped") else 1
