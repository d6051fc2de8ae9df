"""``gcs run`` (real autopilots or SITL) and ``gcs sim`` (the bundled fleet over real UDP).

Both journal the mission (``--journal``, default ``<out>/journal.json``; see ``gcs.journal``) and
with ``--resume`` take a killed mission back from its journal: the planner, cycle counts and
counters continue, the events log is appended to, and every vehicle is LOST until its telemetry
arrives (then its mode is re-asserted).
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

from gcs.cli.web import add_web_flags, start_live_web, web_settings, write_scene_file
from gcs.common.errors import ConfigError
from gcs.config.limits import YEAR_S
from gcs.config.loader import load_config
from gcs.config.schema import MissionConfig, without_autopilot_failsafes
from gcs.edge.clock import ScaledClock
from gcs.edge.journal import (
    MissionJournal,
    load_journal,
    resume_mission_time_s,
    resume_station,
)
from gcs.edge.outputs import RunOutputs
from gcs.edge.service import ServiceResult, make_status_printer, run_service
from gcs.lab.harness import sim_config
from gcs.station.ground_station import GroundStation


def default_out_dir(kind: str) -> Path:
    return Path("runs") / f"{kind}-{time.strftime('%Y%m%d-%H%M%S')}"


def check_out_folder(folder: Path, flag: str = "--out") -> Path:
    """Make ``folder`` (and its parents) and prove a file can be created in it, before anything
    flies; a ``ConfigError`` naming ``flag`` says why not (a file is there, a file is on the path,
    the folder or its filesystem is read-only, ...)."""
    if folder.exists() and not folder.is_dir():
        raise ConfigError(flag, f"{folder} exists and is not a folder")
    for parent in folder.parents:
        if parent.exists() and not parent.is_dir():
            raise ConfigError(flag, f"{folder}: {parent} is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".gcs-write-test-{os.getpid()}"
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ConfigError(flag, f"cannot write in {folder}: {exc.strerror or exc}") from None
    return folder


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", required=True, type=Path, help="mission YAML (see config/)")
    p.add_argument("--out", type=Path, default=None, help="folder for events.jsonl, metrics.jsonl, telemetry.tlog")
    p.add_argument("--duration", type=float, default=None, help="stop after this many mission seconds (then bring everyone home)")
    p.add_argument("--no-live", action="store_true", help="print summary lines instead of the live table")
    add_failsafe_flag(p)
    p.add_argument("--journal", type=Path, default=None,
                   help="mission journal, rewritten atomically after every tick with events (default: <out>/journal.json)")
    p.add_argument("--resume", action="store_true",
                   help="take the mission back from the journal (after a crash or kill); needs --out or --journal")
    add_web_flags(p)


def add_failsafe_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--no-autopilot-failsafes", action="store_true",
                   help="do not set, verify or fence the autopilots' own failsafes (benches that want none)")


def apply_failsafe_flag(cfg: MissionConfig, args: argparse.Namespace) -> MissionConfig:
    """The config as ``--no-autopilot-failsafes`` leaves it."""
    return without_autopilot_failsafes(cfg) if getattr(args, "no_autopilot_failsafes", False) else cfg


def add_parser(subparsers: Any) -> None:
    run = subparsers.add_parser("run", help="fly a mission on real autopilots or SITL over MAVLink")
    _add_common(run)
    run.add_argument("--speedup", type=float, default=1.0,
                     help="mission time / wall time: only against a sped-up SITL or simulator (default 1: real time)")
    run.set_defaults(func=cmd_run)
    sim = subparsers.add_parser("sim", help="fly a mission on the bundled simulated fleet over UDP on 127.0.0.1")
    _add_common(sim)
    sim.add_argument("--speedup", type=float, default=None, help="mission time / wall time (default: config sim.speedup)")
    sim.add_argument("--port", type=int, default=0, help="ground station UDP port on 127.0.0.1 (0: any free port)")
    sim.set_defaults(func=cmd_sim)


async def _fly(cfg: MissionConfig, clock: ScaledClock, args: argparse.Namespace, kind: str,
               before: Any = None) -> ServiceResult:
    if args.resume and args.out is None and args.journal is None:
        raise ConfigError("--resume", "needs --out (the earlier run's folder) or --journal")
    web = web_settings(args)
    out = check_out_folder(args.out or default_out_dir(kind))
    write_scene_file(cfg, out)
    journal_path = args.journal or out / "journal.json"
    if args.journal is not None:
        check_out_folder(journal_path.parent, "--journal")
        if journal_path.is_dir():
            raise ConfigError("--journal", f"{journal_path} is a folder, not a file")
    record = load_journal(journal_path, cfg) if args.resume else None
    if record is not None:  # the mission clock goes on from the journal, plus the downtime
        clock = ScaledClock(clock.speedup, start_s=resume_mission_time_s(record, time.time(), clock.speedup))
    with RunOutputs(out, tlog_offset_s=time.time() - clock.now_s()) as outputs:
        station = GroundStation(cfg, tlog=outputs.tlog)
        if record is None:
            journal = MissionJournal(journal_path)
        else:
            journal = MissionJournal.resuming(journal_path, record)
            resume_station(station, record, clock.now_s(), logged_events=_count_lines(outputs.events_path))
            print(f"gcs {kind}: resuming from {journal_path} (journaled at t={record.t_s:.1f} s, "
                  f"now t={clock.now_s():.1f} s)", flush=True)
        print(f"gcs {kind}: {len(cfg.vehicles)} vehicles, law {cfg.control.law}, outputs in {out}", flush=True)
        page = None if web is None else await start_live_web(web, station, clock.now_s, clock.speedup, kind)
        show, close = make_status_printer(station, live=False if args.no_live else None, outputs=outputs)
        try:
            result = await run_service(station, clock, duration_s=args.duration, outputs=outputs, status=show,
                                       on_endpoints=before, journal=journal,
                                       on_records=None if page is None else page.source.records)
        finally:
            close()
            if page is not None:
                await page.stop()
        c = station.planner.counters()
        print(f"gcs {kind}: {result.reason} after {result.mission_s:.1f} s mission time; dockings "
              f"{c['dockings_succeeded']}/{c['dockings_attempted']}, fail-safe {c['failsafe_activations']}, "
              f"invariant violations {station.invariants.total}", flush=True)
        for failure in outputs.failures:
            at = "" if failure["t_s"] is None else f" at t={failure['t_s']:.1f} s"
            print(f"gcs {kind}: warning: {failure['file']} failed{at}: {failure['error']}",
                  file=sys.stderr, flush=True)
        if outputs.failures:
            print(f"gcs {kind}: not written: {dict(sorted(outputs.dropped.items()))}", file=sys.stderr, flush=True)
    return result


def _count_lines(path: Path) -> int:
    with open(path, "rb") as f:
        return sum(1 for line in f if line.strip())


def check_args(args: argparse.Namespace) -> None:
    """The numbers on the command line within sensible ranges (``ConfigError`` naming the flag)."""
    checks = (("duration", "--duration", 1e-3, YEAR_S), ("speedup", "--speedup", 1e-3, 10_000.0))
    for name, flag, low, high in checks:
        value = getattr(args, name, None)
        if value is not None and not (math.isfinite(value) and low <= value <= high):
            raise ConfigError(flag, f"must be a number in {low:g} .. {high:g}, got {value}")
    port = getattr(args, "port", None)
    if port is not None and not 0 <= port <= 65535:
        raise ConfigError("--port", f"must be a UDP port 0 .. 65535, got {port}")


def cmd_run(args: argparse.Namespace) -> int:
    check_args(args)
    cfg = apply_failsafe_flag(load_config(args.config), args)
    result = asyncio.run(_fly(cfg, ScaledClock(args.speedup), args, "run"))
    return 0 if result.finished or result.reason in ("duration", "stopped") else 1


async def fly_simulated(cfg: MissionConfig, args: argparse.Namespace, speedup: float) -> ServiceResult:
    """The service and the bundled fleet in one event loop, exchanging UDP on 127.0.0.1."""
    from gcs.lab.harness import sim_setups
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
    check_args(args)
    cfg = sim_config(apply_failsafe_flag(load_config(args.config), args), args.port)
    speedup = args.speedup if args.speedup is not None else cfg.sim.speedup
    result = asyncio.run(fly_simulated(cfg, args, speedup))
    return 0 if result.finished or result.reason in ("duration", "stopped") else 1
