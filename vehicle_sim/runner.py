"""Running simulated vehicles: the only module with sockets and pacing (clocks: `clock`).

It drives the sans-I/O `fleet.FleetStepper` (vehicles and their fault channels):
- `VirtualFleet` / `run_virtual()`: a `FleetStepper` on a `VirtualClock`, lockstep, no sockets;
  the same seed gives the same bytes.
- `SimFleet`: asyncio UDP endpoints and a pacing loop on a real or scaled clock. Two modes:
  * per-vehicle (default): each vehicle has its own socket on `bind_host` (a given or ephemeral
    port) and sends to the ground station address(es), like SITL's `udpclient`/`--out`; it also
    answers any peer that sends to it (so a client may instead connect to the vehicle's port).
  * shared port: one socket on `shared_port`; every datagram that arrives goes to every vehicle
    (each ignores messages for another target_system) and all vehicles send from that socket to
    the configured ground station address(es) and to every peer that has sent to it.

Times handed to vehicles and channels are vehicle time (`Clock.now_s()`).
"""

from __future__ import annotations

import asyncio
import logging
import math
import socket
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vehicle_sim import fastpaths
from vehicle_sim.clock import Clock, ScaledClock, VirtualClock
from vehicle_sim.fleet import (
    FleetStepper,
    VehicleFactory,
    VehicleSetup,
    as_setups,
    setups_from_config,
)
from vehicle_sim.fleet_config import FleetConfig, load_fleet_config
from vehicle_sim.params import VehicleParams
from vehicle_sim.vehicle import SimVehicle

__all__ = ["MAX_CATCHUP_TICKS", "MAX_LEARNED_PEERS", "MIN_REAL_TICK_S", "PacingStats", "SimFleet", "VirtualFleet",
           "parse_address", "run_virtual"]

log = logging.getLogger(__name__)

Address = tuple[str, int]
MAX_LEARNED_PEERS = 8
MIN_REAL_TICK_S = 0.002  # at a high speedup the tick grows so that the loop runs <= 500 Hz real
MAX_CATCHUP_TICKS = 5  # vehicle time one tick may advance, in ticks, when the loop runs late


# --------------------------------------------------------------------------- virtual (lockstep)

OnDatagrams = Callable[[float, list[tuple[int, bytes]]], Iterable[tuple[int | None, bytes]] | None]


class VirtualFleet:
    """Lockstep, in-process fleet on a virtual clock: no sockets, no sleeping, same seed same bytes.

    `step()` moves time by `dt_s` and returns the `(system_id, datagram)` pairs that reach the ground
    side; `send()` offers ground-side datagrams, which vehicles receive at the next step.
    """

    def __init__(self, setups: Sequence[VehicleSetup | VehicleParams], *, seed: int = 1, dt_s: float = 0.02,
                 vehicle_factory: VehicleFactory | None = None, isolate_failures: bool = False) -> None:
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
        self.dt_s = float(dt_s)
        self.clock = VirtualClock()
        self.stepper = FleetStepper(setups, seed, vehicle_factory, isolate_failures)
        self._ticks = 0

    @classmethod
    def from_config(cls, config: FleetConfig | str | Path, **kwargs: Any) -> VirtualFleet:
        """Build from a fleet YAML (path or loaded); the YAML's seed unless `seed=` is given."""
        if not isinstance(config, FleetConfig):
            config = load_fleet_config(config)
        kwargs.setdefault("seed", config.seed)
        return cls(setups_from_config(config), **kwargs)

    @property
    def vehicles(self) -> dict[int, SimVehicle]:
        return self.stepper.vehicles

    def now_s(self) -> float:
        return self.clock.now_s()

    def send(self, datagram: bytes, system_id: int | None = None) -> None:
        """Offer a ground-side datagram to one vehicle (None: every vehicle, as on one shared port)."""
        self.stepper.deliver(datagram, self.clock.now_s(), system_id)

    def step(self) -> list[tuple[int, bytes]]:
        """Advance by one `dt_s`; the datagrams that reach the ground side."""
        self._ticks += 1
        now_s = self.clock.advance_to(self._ticks * self.dt_s)
        return self.stepper.step(now_s)

    def run(self, duration_s: float, on_datagrams: OnDatagrams | None = None) -> int:
        """Step until `duration_s` more vehicle seconds have passed; returns datagrams delivered.

        `on_datagrams(now_s, [(system_id, datagram)])` is called after every step; what it returns,
        `(system_id or None, datagram)` pairs, is sent to the vehicles.
        """
        end_tick = self._ticks + max(0, round(duration_s / self.dt_s))
        delivered = 0
        while self._ticks < end_tick:
            out = self.step()
            delivered += len(out)
            if on_datagrams is not None:
                replies = on_datagrams(self.clock.now_s(), out)
                if replies:
                    for system_id, datagram in replies:
                        self.send(datagram, system_id)
        return delivered

    def counters(self) -> dict[int, dict[str, Any]]:
        return self.stepper.counters()


def run_virtual(
    setups: Sequence[VehicleSetup | VehicleParams],
    duration_s: float,
    dt_s: float = 0.02,
    on_datagrams: OnDatagrams | None = None,
    seed: int = 1,
) -> VirtualFleet:
    """Run a fresh `VirtualFleet` for `duration_s` vehicle seconds; returns it for inspection."""
    fleet = VirtualFleet(setups, seed=seed, dt_s=dt_s)
    fleet.run(duration_s, on_datagrams)
    return fleet


# --------------------------------------------------------------------------- UDP


def parse_address(text: str) -> Address:
    """'host:port' -> (host, port)."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"expected host:port, got {text!r}")
    return host, int(port)


def _udp_socket(host: str, port: int) -> socket.socket:
    """A non-blocking UDP socket bound to (host, port) (port 0: the OS picks one)."""
    family, _, _, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        sock.setblocking(False)
        sock.bind(address)
    except OSError:
        sock.close()
        raise
    return sock


class _Endpoint(asyncio.DatagramProtocol):
    """One UDP socket: forwards what arrives, sends to configured and learned peers.

    Each peer has a link id: the configured ground stations (or, with none, the first peer learned)
    share link 0, every other learned peer has its own (1, 2, ...), so that its stream requests
    change only what it gets (`SimVehicle.receive(..., link)`).

    Sending: the fast path (`vehicle_sim.fastpaths`) writes to the socket itself (this endpoint
    made it, `sock`), the transport only queueing what the kernel refuses for now (and, while it
    holds any, everything after it, to keep the order); with fast paths off every datagram goes
    through the transport. Errors reach `error_received` either way."""

    def __init__(self, name: str, on_datagram: Callable[[bytes, int], None], targets: Sequence[Address],
                 learn_peers: bool, sock: socket.socket | None = None) -> None:
        self.name = name
        self._on_datagram = on_datagram
        self._peers: dict[Address, int] = dict.fromkeys(targets, 0)
        self._targets: tuple[Address, ...] = tuple(self._peers)  # the link-0 peers
        self._by_link: dict[int, Address] = {}
        self._learn = learn_peers
        self._sock = sock
        self._open = False      # the transport is up and not closing
        self._queued = False    # the transport may hold datagrams: send through it until it is empty
        self.transport: asyncio.DatagramTransport | None = None
        self.closed: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self.rx_datagrams = 0
        self.tx_datagrams = 0
        self.errors = 0

    @property
    def peers(self) -> list[Address]:
        return list(self._peers)

    @property
    def address(self) -> Address:
        assert self.transport is not None
        host, port = self.transport.get_extra_info("sockname")[:2]
        return host, port

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]
        self._open = True

    def close(self) -> None:
        self._open = False
        if self.transport is not None:
            self.transport.close()

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        self.rx_datagrams += 1
        peer = (str(addr[0]), int(addr[1]))
        link = self._peers.get(peer, 0)
        if self._learn and peer not in self._peers and len(self._peers) < MAX_LEARNED_PEERS:
            link = len(self._by_link) + 1 if self._peers else 0
            self._peers[peer] = link
            if link:
                self._by_link[link] = peer
            else:
                self._targets = (*self._targets, peer)
        try:
            self._on_datagram(data, link)
        except Exception:  # a bad datagram must not stop the endpoint
            log.exception("%s: datagram handler failed", self.name)

    def connection_lost(self, exc: Exception | None) -> None:
        self._open = False
        if not self.closed.done():
            self.closed.set_result(None)

    def error_received(self, exc: Exception) -> None:
        # Typically ICMP port unreachable while the ground station is not up yet.
        self.errors += 1
        log.debug("%s: %s", self.name, exc)

    def send(self, datagram: bytes) -> None:
        """Send to the link-0 peers (see the class docstring)."""
        self.send_all((datagram,))

    def send_all(self, datagrams: Sequence[bytes]) -> None:
        """Send each datagram, in order, to the link-0 peers (see the class docstring)."""
        if not self._open:
            return
        transport = self.transport
        assert transport is not None
        sock = self._sock
        if self._queued and not transport.get_write_buffer_size():  # type: ignore[attr-defined]  # selector transports have it
            self._queued = False
        targets = self._targets
        self.tx_datagrams += len(targets) * len(datagrams)
        if sock is None or self._queued or not fastpaths.ENABLED:
            for datagram in datagrams:
                for peer in targets:
                    transport.sendto(datagram, peer)
            return
        sendto = sock.sendto
        for datagram in datagrams:
            for peer in targets:
                if self._queued:  # the kernel refused one: the rest queue behind it, in order
                    transport.sendto(datagram, peer)
                    continue
                try:
                    sendto(datagram, peer)
                except (BlockingIOError, InterruptedError):
                    transport.sendto(datagram, peer)  # the kernel's buffer is full: the transport queues it
                    self._queued = True
                except OSError as exc:
                    self.error_received(exc)

    def send_link(self, link: int, datagram: bytes) -> None:
        """Send to the one peer on link >= 1."""
        transport = self.transport
        peer = self._by_link.get(link)
        if not self._open or transport is None or peer is None:
            return
        transport.sendto(datagram, peer)
        self.tx_datagrams += 1


@dataclass
class PacingStats:
    """How well the pacing loop keeps up (vehicle seconds unless named _real_s)."""

    tick_s: float
    ticks: int = 0
    late_ticks: int = 0  # started more than one tick after their due time
    behind_s: float = 0.0  # clock minus vehicle time after the last tick (> tick_s: overloaded)
    max_behind_s: float = 0.0
    max_lag_s: float = 0.0
    total_lag_s: float = 0.0  # sum over ticks of (start - due); / ticks = mean lag
    busy_real_s: float = 0.0  # wall time spent stepping and sending
    started_real_s: float = field(default_factory=time.monotonic)

    def busy_fraction(self) -> float:
        """Share of wall time the loop spent working (1.0 = cannot keep up)."""
        elapsed = time.monotonic() - self.started_real_s
        return self.busy_real_s / elapsed if elapsed > 0 else 0.0


class SimFleet:
    """Simulated vehicles on UDP, paced on a real or scaled clock.

    `gcs`: ground station address(es) the vehicles send to. Without `shared_port` each vehicle has
    its own socket on `bind_host` (port from its setup, else ephemeral); with it all share one.
    `tick_s` is the pacing step in vehicle time (at least `MIN_REAL_TICK_S` x speedup); vehicles
    stamp every frame at its own due time inside a tick, so a longer tick only makes bursts.
    """

    def __init__(
        self,
        setups: Sequence[VehicleSetup | VehicleParams],
        *,
        gcs: Address | Sequence[Address] | None = None,
        shared_port: int | None = None,
        bind_host: str = "127.0.0.1",
        speedup: float = 1.0,
        clock: Clock | None = None,
        tick_s: float = 0.02,
        seed: int = 1,
        learn_peers: bool = True,
        vehicle_factory: VehicleFactory | None = None,
    ) -> None:
        if not (math.isfinite(tick_s) and tick_s > 0.0):
            raise ValueError(f"tick_s must be > 0, got {tick_s!r}")
        if gcs is None:
            self.gcs: list[Address] = []
        elif isinstance(gcs, tuple) and len(gcs) == 2 and isinstance(gcs[1], int):
            self.gcs = [(str(gcs[0]), int(gcs[1]))]
        else:
            self.gcs = [(str(host), int(port)) for host, port in gcs]
        self.shared_port = shared_port
        self.bind_host = bind_host
        self._own_clock = clock is None
        self.clock: Clock = clock if clock is not None else ScaledClock(speedup)
        speedup_now = self.clock.speedup
        self.tick_s = max(float(tick_s), MIN_REAL_TICK_S * speedup_now) if math.isfinite(speedup_now) else float(tick_s)
        self.learn_peers = learn_peers
        self.stepper = FleetStepper(setups, seed, vehicle_factory, isolate_failures=True)  # one breaks, the rest fly
        self._setups = {setup.system_id: setup for setup in as_setups(setups)}
        self._endpoints: dict[int, _Endpoint] = {}  # by system id (all the same one if shared)
        self._task: asyncio.Task[None] | None = None
        self._stopping = False
        self._ever_started = False
        self._sim_s = 0.0  # vehicle time the pacing loop has advanced the fleet to
        self.pacing = PacingStats(tick_s=self.tick_s)

    @classmethod
    def from_config(cls, config: FleetConfig | str | Path, **kwargs: Any) -> SimFleet:
        """Build from a fleet YAML (path or loaded); the YAML's seed unless `seed=` is given."""
        if not isinstance(config, FleetConfig):
            config = load_fleet_config(config)
        kwargs.setdefault("seed", config.seed)
        return cls(setups_from_config(config), **kwargs)

    # -- what callers look at

    @property
    def vehicles(self) -> dict[int, SimVehicle]:
        return self.stepper.vehicles

    @property
    def addresses(self) -> dict[int, Address]:
        """Where each vehicle's socket is bound (all the same address with a shared port)."""
        return {sid: endpoint.address for sid, endpoint in self._endpoints.items()}

    @property
    def running(self) -> bool:
        return self._task is not None and not self._task.done()

    def now_s(self) -> float:
        """Vehicle time the fleet has been advanced to (the clock's, unless the CPU cannot keep up)."""
        return self._sim_s

    def counters(self) -> dict[int, dict[str, Any]]:
        """Per vehicle: fault-channel counters per direction and its socket's datagram counts."""
        out: dict[int, dict[str, Any]] = {}
        for sid, link_counters in self.stepper.counters().items():
            endpoint = self._endpoints.get(sid)
            out[sid] = dict(link_counters)
            if endpoint is not None:
                out[sid]["socket"] = {"rx": endpoint.rx_datagrams, "tx": endpoint.tx_datagrams,
                                      "errors": endpoint.errors, "peers": len(endpoint.peers)}
        return out

    def peers(self, system_id: int) -> list[Address]:
        """Where a vehicle's datagrams go: configured ground stations, then learned peers."""
        return self._endpoints[system_id].peers

    # -- lifecycle

    async def start(self) -> None:
        """Open the sockets and start the pacing loop; returns once the sockets are bound."""
        if self._task is not None:
            raise RuntimeError("SimFleet already started")
        loop = asyncio.get_running_loop()
        if self._own_clock and not self._ever_started and isinstance(self.clock, ScaledClock):
            self.clock.restart()  # vehicle time 0 = first start, not construction
        if not self._ever_started:
            self._sim_s = self.clock.now_s()
            # Signing timestamps follow the wall clock (its date and pace) whatever the speedup.
            pace = 1.0 / self.clock.speedup if math.isfinite(self.clock.speedup) and self.clock.speedup > 0 else 1.0
            for vehicle in self.stepper.vehicles.values():
                signer = getattr(vehicle, "signer", None)
                if signer is not None:
                    signer.unix_s_per_s = pace
                    signer.epoch_unix_s = time.time() - self._sim_s * pace
        self._ever_started = True
        now = self.now_s
        stepper = self.stepper
        try:
            if self.shared_port is not None:
                shared = _Endpoint("shared", lambda data, link: stepper.deliver(data, now(), None, link), self.gcs,
                                   self.learn_peers, _udp_socket(self.bind_host, self.shared_port))
                for sid in self._setups:
                    self._endpoints[sid] = shared
                await loop.create_datagram_endpoint(lambda: shared, sock=shared._sock)
            else:
                for sid, setup in self._setups.items():
                    self._endpoints[sid] = _Endpoint(f"vehicle {sid}", self._deliver_to(sid), self.gcs,
                                                     self.learn_peers, _udp_socket(self.bind_host, setup.port or 0))
                # All at once: a few loop iterations however many vehicles (other fleets' pacing
                # loops may be busy in the same event loop).
                results = await asyncio.gather(
                    *(loop.create_datagram_endpoint(lambda e=self._endpoints[sid]: e,  # type: ignore[misc]
                                                    sock=self._endpoints[sid]._sock)
                      for sid in self._setups),
                    return_exceptions=True)
                errors = [r for r in results if isinstance(r, BaseException)]
                if errors:
                    raise errors[0]
        except OSError:
            self._close_sockets()
            raise
        self._stopping = False
        self.pacing = PacingStats(tick_s=self.tick_s)
        self._task = asyncio.create_task(self._pace(), name="vehicle_sim pacing")

    def _deliver_to(self, system_id: int) -> Callable[[bytes, int], None]:
        stepper, now = self.stepper, self.now_s
        return lambda data, link: stepper.deliver(data, now(), system_id, link)

    async def stop(self) -> None:
        """Stop the pacing loop and close the sockets (safe to call twice)."""
        self._stopping = True
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            try:
                await task
            except asyncio.CancelledError:
                pass
        closing = self._close_sockets()
        if closing:
            await asyncio.wait(closing, timeout=1.0)  # the port is free once this returns

    def _close_sockets(self) -> list[asyncio.Future[None]]:
        closing = []
        for endpoint in set(self._endpoints.values()):
            if endpoint.transport is not None:
                endpoint.close()
                closing.append(endpoint.closed)
            elif endpoint._sock is not None:
                endpoint._sock.close()  # made, never handed to a transport
        self._endpoints.clear()
        return closing

    async def run(self, duration_s: float | None = None) -> None:
        """Start (if needed) and run for `duration_s` vehicle seconds, or until cancelled; then stop."""
        if self._task is None:
            await self.start()
        try:
            if duration_s is None:
                assert self._task is not None
                await self._task
            else:
                end_s = self.now_s() + duration_s
                while self.now_s() < end_s and self.running:
                    await self.clock.sleep_until(min(end_s, self.clock.now_s() + self.tick_s))
        finally:
            await self.stop()

    async def __aenter__(self) -> SimFleet:
        await self.start()
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        await self.stop()

    # -- pacing

    async def _pace(self) -> None:
        """Advance the vehicles to the clock every tick, by at most MAX_CATCHUP_TICKS ticks at once.

        When the CPU cannot keep up, vehicle time falls behind the clock (the fleet runs slower
        than real time, as SITL does) instead of each late tick making the next one longer.
        """
        clock, stats, tick_s = self.clock, self.pacing, self.tick_s
        step, endpoints = self.stepper.step_by_vehicle, self._endpoints
        max_step_s = MAX_CATCHUP_TICKS * tick_s
        due_s = self._sim_s
        while not self._stopping:
            clock_s = clock.now_s()
            target_s = min(clock_s, self._sim_s + max_step_s)
            started = time.perf_counter()
            try:
                for sid, datagrams in step(target_s):
                    endpoints[sid].send_all(datagrams)
                for sid, link, datagram in self.stepper.link_datagrams:
                    endpoints[sid].send_link(link, datagram)
            except Exception:
                log.exception("vehicle step failed at t=%.3f s", target_s)
                raise
            self._sim_s = target_s
            stats.busy_real_s += time.perf_counter() - started
            stats.ticks += 1
            lag_s = clock_s - due_s
            stats.total_lag_s += max(0.0, lag_s)
            stats.max_lag_s = max(stats.max_lag_s, lag_s)
            if lag_s > tick_s:
                stats.late_ticks += 1
            stats.behind_s = clock.now_s() - target_s
            stats.max_behind_s = max(stats.max_behind_s, stats.behind_s)
            due_s = target_s + tick_s
            await clock.sleep_until(due_s)
