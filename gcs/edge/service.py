"""The asyncio edge of the ground station: endpoints, the paced control tick, outputs, Ctrl-C.

``run_service`` opens every connection the config names (the link's and any per-vehicle one),
feeds received bytes to the sans-I/O ``GroundStation`` stamped with the mission clock, ticks it at
the control rate, routes its datagrams (to the source a vehicle's slot is bound to, and while
the slot is open to its candidates; before anyone spoke, to the endpoint the vehicle is configured
on), pins the slots whose address the config fixes (``vehicle_pins``), and writes events, metrics,
the .tlog and, with a ``journal`` (``gcs.journal``), the mission journal after every tick that
logged events (all of them through ``RunOutputs``' queues and writer task: no file is written on a
tick or in a datagram handler; a failing disk is a warning, and with ``outputs.on_error: return``
the end of the mission, every vehicle sent home). On a stop
request (Ctrl-C, SIGTERM or the ``stop`` event) it asks the mission to land or return every
airborne vehicle and keeps ticking until they are all down (or ``shutdown_grace_s`` passes).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from gcs.config.connection import is_ipv4, parse_connection
from gcs.config.schema import MissionConfig
from gcs.edge.clock import ScaledClock
from gcs.edge.journal import MissionJournal
from gcs.edge.link import Endpoint, StreamEndpoint, open_endpoint
from gcs.edge.outputs import RunOutputs
from gcs.station.ground_station import GroundStation

log = logging.getLogger(__name__)


@dataclass
class ServiceResult:
    """How a service run ended."""

    mission_s: float
    finished: bool
    reason: str


async def run_service(
    station: GroundStation, clock: ScaledClock, *, duration_s: float | None = None,
    outputs: RunOutputs | None = None, stop: asyncio.Event | None = None, status: Callable[[float], None] | None = None,
    status_period_s: float = 0.5, shutdown_grace_s: float = 600.0, install_signal_handlers: bool = True,
    on_endpoints: Callable[[list[Endpoint]], None] | None = None,
    on_tick: Callable[[float, float], None] | None = None, journal: MissionJournal | None = None,
    on_records: Callable[[list[dict[str, Any]], list[dict[str, Any]]], None] | None = None,
) -> ServiceResult:
    """Fly the mission until it finishes, ``duration_s`` (mission seconds) passes, or a stop.

    ``on_tick(now_s, tick_wall_s)`` is called after every tick with the wall time the tick and
    its sends took (benchmarks use it). ``on_records(events, metrics_rows)`` is handed every
    tick's events and metrics rows after the outputs have queued them (the web view's feed).
    """
    cfg = station.cfg
    # Signing timestamps follow the wall clock, its date and its pace whatever the speedup, so
    # that they keep increasing across a restart of the service.
    station.signing_unix_s_per_s = 1.0 / clock.speedup
    station.signing_epoch_unix_s = time.time() - clock.now_s() / clock.speedup
    stop = stop if stop is not None else asyncio.Event()
    connections: list[str] = []
    for conn in [cfg.link.connection] + [v.connection for v in cfg.vehicles]:
        if conn and conn not in connections:
            connections.append(conn)
    vehicle_endpoint = {v.system_id: connections.index(v.connection) for v in cfg.vehicles if v.connection}
    for system_id, source in vehicle_pins(cfg, connections).items():
        station.fleet.pin(system_id, source)
    station.gate.seconds_per_mission_s = 1.0 / clock.speedup  # the stranger budgets bound CPU time

    endpoints: list[Endpoint] = []
    for index, conn in enumerate(connections):
        def on_bytes(data: bytes, source: tuple[int, object], index: int = index) -> bool:
            try:
                return station.handle_bytes(data, source, clock.now_s(),
                                            stream=isinstance(endpoints[index], StreamEndpoint))
            except Exception:  # a bad datagram must never stop the reader
                station.counters["handler_errors"] += 1
                log.exception("handling %d bytes from %r failed", len(data), source)
                return False
        endpoints.append(await open_endpoint(index, conn, on_bytes))
    if on_endpoints is not None:
        on_endpoints(endpoints)

    loop = asyncio.get_running_loop()
    if install_signal_handlers:
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, stop.set)

    def write_logs(now_s: float) -> None:
        if outputs is None and journal is None and on_records is None:
            return
        events = station.take_events()
        if outputs is not None or on_records is not None:
            rows = station.take_metrics()
            if outputs is not None:  # queued: the writer task writes them between ticks
                outputs.write_events(events)
                outputs.write_metrics(rows)
            if on_records is not None:
                on_records(events, rows)
        if journal is not None and events:  # after the events log: the journal never runs ahead of it
            if outputs is not None:
                outputs.queue_journal(journal, journal.snapshot(station, now_s, time.time(), len(events)))
            else:
                journal.write(station, now_s, time.time(), len(events))

    def flush(now_s: float) -> None:
        for data, system_id in station.take_outbox():
            if system_id is None:
                for endpoint in endpoints:
                    endpoint.send_default(data)
                continue
            routes = station.routes(system_id)
            for source in routes:
                endpoints[source[0]].send(data, source[1])  # type: ignore[index]
            if not routes and system_id in vehicle_endpoint:
                endpoints[vehicle_endpoint[system_id]].send_default(data)
        write_logs(now_s)

    if outputs is not None:
        outputs.mission_time = clock.now_s
        outputs.start()
    on_error = cfg.outputs.on_error
    period_s = 1.0 / cfg.mission.control_rate_hz
    start_s = clock.now_s()
    station.start(start_s)
    next_tick_s, next_status_s = start_s, start_s
    reason, shutdown_at_s = "finished", None
    try:
        while True:
            now_s = clock.now_s()
            if stop.is_set() and shutdown_at_s is None:
                shutdown_at_s = now_s
                reason = "stopped"
                station.request_shutdown(now_s)
                log.info("stop requested at t=%.1f s: bringing every airborne vehicle down", now_s)
            if duration_s is not None and shutdown_at_s is None and now_s - start_s >= duration_s:
                shutdown_at_s, reason = now_s, "duration"
                station.request_shutdown(now_s, "return")
            if on_error == "return" and outputs is not None and outputs.failed and shutdown_at_s is None:
                shutdown_at_s, reason = now_s, "outputs failed"
                station.request_shutdown(now_s, "return")
                log.warning("outputs failed at t=%.1f s (outputs.on_error: return): bringing every vehicle home", now_s)
            started = time.perf_counter()
            station.tick(now_s)
            flush(now_s)
            if on_tick is not None:
                on_tick(now_s, time.perf_counter() - started)
            if status is not None and now_s >= next_status_s:
                status(now_s)
                next_status_s = now_s + status_period_s
            if station.finished:
                break
            if shutdown_at_s is not None and now_s - shutdown_at_s > shutdown_grace_s:
                reason = "shutdown grace exceeded"
                break
            next_tick_s += period_s
            if next_tick_s < clock.now_s() - 10 * period_s:  # far behind: skip, don't burst
                next_tick_s = clock.now_s()
            await clock.sleep_until(next_tick_s)
    finally:
        if install_signal_handlers:
            for sig in (signal.SIGINT, signal.SIGTERM):
                with contextlib.suppress(NotImplementedError, RuntimeError):
                    loop.remove_signal_handler(sig)
        for endpoint in endpoints:
            endpoint.close()
        write_logs(clock.now_s())
        if outputs is not None:
            await outputs.stop()
    return ServiceResult(clock.now_s() - start_s, station.finished, reason)


def vehicle_pins(cfg: MissionConfig, connections: list[str]) -> dict[int, tuple[int, tuple[str, int]]]:
    """The source each pinned vehicle's slot listens to: ``(endpoint index, (host, port))`` of its
    ``address`` on its connection, or the peer of its own ``udpout`` connection (an IPv4 host)."""
    pins: dict[int, tuple[int, tuple[str, int]]] = {}
    for v in cfg.vehicles:
        index = connections.index(v.connection)
        if v.address is not None:
            pins[v.system_id] = (index, v.address)
            continue
        spec = parse_connection(v.connection)
        if spec.kind == "udpout" and is_ipv4(spec.host):
            pins[v.system_id] = (index, (spec.host, spec.port))
    return pins


def make_status_printer(station: GroundStation, live: bool | None = None, outputs: RunOutputs | None = None,
                        ) -> tuple[Callable[[float], None], Callable[[], None]]:
    """A status callback and its closer: a rich live table on a terminal, else a summary line per
    ~10 s; the outputs' failure warning (``RunOutputs.warning``) above the table, or printed once."""
    from gcs.edge.status import render_status, summary_line

    if live is None:
        live = sys.stdout.isatty()
    if live:
        from rich.live import Live

        view = Live(refresh_per_second=4, transient=False)
        view.start()

        def show(now_s: float) -> None:
            view.update(render_status(station, now_s, None if outputs is None else outputs.warning()))

        return show, view.stop
    state = {"next_s": -1e9}
    warned = [False]

    def line(now_s: float) -> None:
        if outputs is not None and outputs.failed and not warned[0]:
            warned[0] = True
            print(f"gcs: warning: {outputs.warning()}", file=sys.stderr, flush=True)
        if now_s >= state["next_s"]:
            print(summary_line(station, now_s), flush=True)
            state["next_s"] = now_s + 10.0

    return line, lambda: None
