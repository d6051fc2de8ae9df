"""Benchmark: the web view against 10 and 100 simulated vehicles over UDP at 10 Hz, in real time.

The ground station runs in this process with its web server in the same asyncio loop (as
``gcs sim --web``); the simulated fleet runs in a second process (``benchmarks/gcs_scale.py``'s:
100 m square, every vehicle launched at once) and headless Chromium in a third, each page the real
page (``gcs/web/static``). On Linux the service is pinned to core 0 and the fleet and the browser
to core 1, so that what the browser draws does not compete with the service for a core (on this
2-core machine: what is measured is the cost of serving pages, not of rendering them).

- telemetry-to-DOM latency: for every position a page shows for the first time, wall time from
  the station's receipt of that GLOBAL_POSITION_INT to the page having put it in the DOM (the page
  computes it from the frame's build time and the position's age); p50 / p99 with 10 and with
  100 vehicles, one page;
- the service's tick (snapshot -> control step -> mission update -> encode and send), p99, 100
  vehicles, with 0 and with 5 pages connected (web server running in both), each measured
  ``--repeats`` times alternately; the medians. Also printed: how late ticks start (the loop's
  other work, frames included, delays them) and the service process's CPU (% of a core): on a
  machine that other work keeps busy, the tick's wall time grows with the process's CPU demand,
  so this is the load-independent figure of what the pages cost.

Targets (issue 14): latency p99 <= 250 ms at 100 vehicles; tick p99 with 5 pages no more than 10 %
above the figure with none. Usage: ``python benchmarks/web.py [--seconds 30] [--warmup 12]``.
Prints a table; the last line is one JSON object.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing as mp
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import gcs_scale  # noqa: E402  (the 100 m square fleet and its simulator process)

from gcs.edge.clock import ScaledClock  # noqa: E402
from gcs.edge.service import run_service  # noqa: E402
from gcs.station.ground_station import GroundStation  # noqa: E402
from gcs.web.live import LiveSource  # noqa: E402
from gcs.web.server import WebServer, WebSettings  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _pin(cores: set[int]) -> None:
    if hasattr(os, "sched_setaffinity") and (os.cpu_count() or 1) >= 2:
        os.sched_setaffinity(0, cores)


def _fleet_process(n: int, port: int, seconds: float) -> None:
    _pin({1})
    gcs_scale._sim_process(n, port, seconds)


def _browser_process(url: str, pages: int, warmup_s: float, measure_s: float, out: Any, nice: int) -> None:
    """Open ``pages`` pages, wait ``warmup_s``, clear their latencies, wait ``measure_s``; send
    back the latencies (ms) every page measured and the frames each drew."""
    _pin({1})
    if nice:
        os.nice(nice)  # the browser and everything it starts take only the CPU nothing else wants
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        context = p.chromium.launch_persistent_context(tempfile.mkdtemp(prefix="ecg-bench-"), executable_path=CHROMIUM,
                                                       headless=True, args=FLAGS,
                                                       viewport={"width": 1400, "height": 860})
        try:
            tabs = [context.new_page() for _ in range(pages)]
            for tab in tabs:
                tab.goto(url)
            time.sleep(warmup_s)
            for tab in tabs:
                tab.evaluate("() => { window.ecg.latencies_ms = []; window.ecg.frames = 0; }")
            time.sleep(measure_s)
            result = [tab.evaluate("() => [window.ecg.latencies_ms, window.ecg.frames]") for tab in tabs]
        finally:
            context.close()
    out.put(result)


def measure(n: int, pages: int, seconds: float, warmup_s: float, browser_nice: int = 0) -> dict[str, Any]:
    """One real-time run: ``n`` vehicles, ``pages`` browser pages; tick and latency figures."""
    cfg = gcs_scale.scale_config(n)
    station = GroundStation(cfg)
    clock = ScaledClock(1.0)
    ctx = mp.get_context("spawn")
    results = ctx.Queue()
    procs: list[Any] = []
    ticks: list[float] = []
    starts: list[float] = []
    period_s = 1.0 / cfg.mission.control_rate_hz
    measure_s = seconds - warmup_s

    def on_endpoints(endpoints: list[Any]) -> None:
        port = endpoints[0].local_address[1]
        proc = ctx.Process(target=_fleet_process, args=(n, port, seconds + 5.0), daemon=True)
        proc.start()
        procs.append(proc)

    cpu: list[tuple[float, float]] = []

    def on_tick(now_s: float, tick_wall_s: float) -> None:
        if warmup_s <= now_s <= seconds - 1.0:
            ticks.append(tick_wall_s * 1e3)
            starts.append(now_s)
            cpu.append((time.perf_counter(), time.process_time()))

    async def run() -> dict[str, int]:
        source = LiveSource(station, clock.now_s, clock.speedup)
        server = WebServer(source, WebSettings(token="benchmark-token-0123456789"))
        await server.start()
        if pages:
            browser = ctx.Process(target=_browser_process,
                                  args=(server.url, pages, warmup_s - 2.0, measure_s - 1.0, results, browser_nice),
                                  daemon=True)
            browser.start()
            procs.append(browser)
        try:
            await run_service(station, clock, duration_s=seconds, install_signal_handlers=False,
                              on_endpoints=on_endpoints, on_tick=on_tick, on_records=source.records,
                              shutdown_grace_s=0.0)
        finally:
            stats = server.hub.stats()
            await server.stop()
        return stats

    _pin({0})
    try:
        hub = asyncio.run(run())
        measured = results.get(timeout=120.0) if pages else []
    finally:
        for proc in procs:
            proc.join(timeout=30.0)
            if proc.is_alive():
                proc.terminate()
                proc.join()
    latencies = [ms for page_ms, _ in measured for ms in page_ms]
    frames = [f for _, f in measured]
    late = [1e3 * (b - a - period_s) for a, b in zip(starts, starts[1:])]
    cpu_pct = 100.0 * (cpu[-1][1] - cpu[0][1]) / (cpu[-1][0] - cpu[0][0]) if len(cpu) > 1 else float("nan")
    return {"vehicles": n, "pages": pages, "ticks": len(ticks), "service_cpu_pct": cpu_pct,
            "tick_p50_ms": float(np.percentile(ticks, 50)), "tick_p99_ms": float(np.percentile(ticks, 99)),
            "tick_late_p99_ms": float(np.percentile(late, 99)) if late else float("nan"),
            "latency_p50_ms": float(np.percentile(latencies, 50)) if latencies else float("nan"),
            "latency_p99_ms": float(np.percentile(latencies, 99)) if latencies else float("nan"),
            "latency_samples": len(latencies), "frames_per_page": frames, "hub": hub}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0, help="real seconds per run")
    parser.add_argument("--warmup", type=float, default=12.0, help="seconds before measuring")
    parser.add_argument("--repeats", type=int, default=2, help="runs of 0 and of 5 pages each, alternately")
    parser.add_argument("--browser-nice", type=int, default=0,
                        help="nice the browser of the 5-page runs (e.g. 19: on a loaded 2-core machine the pages' "
                             "drawing then takes no CPU from the service's core; default 0)")
    args = parser.parse_args()
    load_before = os.getloadavg()
    print(f"load average before: {load_before[0]:.2f} {load_before[1]:.2f} {load_before[2]:.2f} "
          f"({os.cpu_count()} cores)", flush=True)
    print(f"{'N':>4} {'pages':>5} {'tick p50':>9} {'tick p99':>9} {'late p99':>9} {'cpu':>5} {'lat p50':>8} "
          f"{'lat p99':>8} {'samples':>8} frames/page", flush=True)

    def show(r: dict[str, Any]) -> None:
        print(f"{r['vehicles']:4d} {r['pages']:5d} {r['tick_p50_ms']:8.2f}ms {r['tick_p99_ms']:8.2f}ms "
              f"{r['tick_late_p99_ms']:8.1f}ms {r['service_cpu_pct']:4.0f}% {r['latency_p50_ms']:7.1f}ms "
              f"{r['latency_p99_ms']:7.1f}ms "
              f"{r['latency_samples']:8d} {r['frames_per_page']}", flush=True)

    latency: dict[str, dict[str, float]] = {}
    for n in (10, 100):
        r = measure(n, 1, args.seconds, args.warmup)
        show(r)
        latency[str(n)] = {"latency_p50_ms": round(r["latency_p50_ms"], 1), "latency_p99_ms": round(r["latency_p99_ms"], 1)}
    p99: dict[int, list[float]] = {0: [], 5: []}
    for _ in range(args.repeats):
        for pages in (0, 5):
            r = measure(100, pages, args.seconds, args.warmup, args.browser_nice)
            show(r)
            p99[pages].append(r["tick_p99_ms"])
    load_after = os.getloadavg()
    ticks = {"0_pages": round(statistics.median(p99[0]), 3), "5_pages": round(statistics.median(p99[5]), 3)}
    print(f"tick p99 (median of {args.repeats}): 0 pages {ticks['0_pages']:.2f} ms, 5 pages {ticks['5_pages']:.2f} ms "
          f"({100 * (ticks['5_pages'] / ticks['0_pages'] - 1):+.1f} %); load average after: "
          f"{load_after[0]:.2f} {load_after[1]:.2f} {load_after[2]:.2f}", flush=True)
    print(json.dumps({**latency, "tick_p99_ms": ticks}))


if __name__ == "__main__":
    main()
