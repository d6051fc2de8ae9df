"""Running simulated vehicles: the only module with sockets and pacing.

- `FleetStepper`: sans-I/O. Holds the vehicles and their two fault channels each; `deliver()`
  offers a datagram from the ground side, `step(now_s)` hands each vehicle what has arrived,
  advances it to `now_s` and returns what reaches the ground side, as `(system_id, datagram)`.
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
import random
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from vehicle_sim.clock import Clock, ScaledClock, VirtualClock
from vehicle_sim.faults import PERFECT_LINK, Direction, Faults, FaultyChannel
from vehicle_sim.fleet_config import FleetConfig, load_fleet_config

if TYPE_CHECKING:
    from vehicle_sim.params import VehicleParams
    from vehicle_sim.vehicle import SimVehicle

log = logging.getLogger(__name__)

Address = tuple[str, int]
MAX_LEARNED_PEERS = 8
MIN_REAL_TICK_S = 0.002  # at a high speedup the tick grows so that the loop runs <= 500 Hz real
MAX_CATCHUP_TICKS = 5  # vehicle time one tick may advance, in ticks, when the loop runs late


class VehicleLike(Protocol):
    """The sans-I/O vehicle interface the runner drives (`SimVehicle`)."""

    def receive(self, datagram: bytes, now_s: float) -> None: ...

    def advance(self, now_s: float) -> list[bytes]: ...


VehicleFactory = Callable[[Any, int], VehicleLike]


def _default_factory() -> VehicleFactory:
    from vehicle_sim.vehicle import SimVehicle

    return SimVehicle


@dataclass(frozen=True)
class VehicleSetup:
    """One vehicle to simulate: its parameters, its link faults and (optionally) a fixed port."""

    params: "VehicleParams"
    faults: Faults = PERFECT_LINK
    port: int | None = None

    @property
    def system_id(self) -> int:
        return int(self.params.system_id)


def as_setups(items: Sequence[VehicleSetup | VehicleParams]) -> list[VehicleSetup]:
    """Bare `VehicleParams` become setups on a perfect link with an ephemeral port."""
    return [item if isinstance(item, VehicleSetup) else VehicleSetup(item) for item in items]


def setups_from_config(config: FleetConfig) -> list[VehicleSetup]:
    """The fleet YAML's vehicles as `VehicleSetup`s."""
    return [VehicleSetup(params=spec.vehicle_params, faults=spec.faults, port=spec.port) for spec in config.vehicles]


def _channel_rng(seed: int, system_id: int, direction: Direction) -> random.Random:
    return random.Random(f"vehicle_sim/{seed}/{system_id}/{direction.value}")


def vehicle_seed(seed: int, system_id: int) -> int:
    """The seed each vehicle gets from the fleet seed."""
    return seed * 1000 + system_id


@dataclass
class SimLink:
    """One vehicle and the two directions of its link."""

    system_id: int
    vehicle: "SimVehicle"
    uplink: FaultyChannel
    downlink: FaultyChannel
    receive_errors: int = 0  # datagrams the vehicle raised on (logged; the fleet goes on)

    def counters(self) -> dict[str, Any]:
        return {"uplink": self.uplink.counters.as_dict(), "downlink": self.downlink.counters.as_dict(),
                "receive_errors": self.receive_errors}


class FleetStepper:
    """Vehicles plus fault channels, stepped by the caller's time. Sans-I/O."""

    def __init__(self, setups: Sequence[VehicleSetup | VehicleParams], seed: int = 1,
                 vehicle_factory: VehicleFactory | None = None) -> None:
        setups = as_setups(setups)
        ids = [setup.system_id for setup in setups]
        if len(set(ids)) != len(ids):
            raise ValueError(f"system ids must be unique, got {ids}")
        if not setups:
            raise ValueError("a fleet needs at least one vehicle")
        self.seed = seed
        factory = vehicle_factory if vehicle_factory is not None else _default_factory()
        self.links: dict[int, SimLink] = {}
        for setup in setups:
            sid = setup.system_id
            self.links[sid] = SimLink(
                system_id=sid,
                vehicle=factory(setup.params, vehicle_seed(seed, sid)),  # type: ignore[arg-type]
                uplink=FaultyChannel(setup.faults, _channel_rng(seed, sid, Direction.UPLINK), Direction.UPLINK),
                downlink=FaultyChannel(setup.faults, _channel_rng(seed, sid, Direction.DOWNLINK), Direction.DOWNLINK),
            )
        self._links = list(self.links.values())

    @property
    def vehicles(self) -> dict[int, "SimVehicle"]:
        return {sid: link.vehicle for sid, link in self.links.items()}

    def deliver(self, datagram: bytes, now_s: float, system_id: int | None = None) -> None:
        """A datagram from the ground side reaches one vehicle's link (None: every vehicle's)."""
        if system_id is None:
            for link in self._links:
                link.uplink.push(datagram, now_s)
        else:
            self.links[system_id].uplink.push(datagram, now_s)

    def step(self, now_s: float) -> list[tuple[int, bytes]]:
        """Feed arrived datagrams, advance every vehicle to `now_s`, return what the ground gets."""
        out: list[tuple[int, bytes]] = []
        for link in self._links:
            vehicle = link.vehicle
            for datagram in link.uplink.pop_ready(now_s):
                try:
                    vehicle.receive(datagram, now_s)
                except Exception:  # one bad datagram must not stop the fleet
                    link.receive_errors += 1
                    log.exception("vehicle %d: receive failed on %r", link.system_id, datagram[:32])
            sent = link.downlink.relay(vehicle.advance(now_s), now_s)
            if sent:
                sid = link.system_id
                out += [(sid, datagram) for datagram in sent]
        return out

    def counters(self) -> dict[int, dict[str, Any]]:
        """Per vehicle, per direction, what the fault channels did (plus receive errors)."""
        return {sid: link.counters() for sid, link in self.links.items()}


# --------------------------------------------------------------------------- virtual (lockstep)

OnDatagrams = Callable[[float, list[tuple[int, bytes]]], Iterable[tuple[int | None, bytes]] | None]


class VirtualFleet:
    """Lockstep, in-process fleet on a virtual clock: no sockets, no sleeping, same seed same bytes.

    `step()` moves time by `dt_s` and returns the `(system_id, datagram)` pairs that reach the ground
    side; `send()` offers ground-side datagrams, which vehicles receive at the next step.
    """

    def __init__(self, setups: Sequence[VehicleSetup | VehicleParams], *, seed: int = 1, dt_s: float = 0.02,
                 vehicle_factory: VehicleFactory | None = None) -> None:
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
        self.dt_s = float(dt_s)
        self.clock = VirtualClock()
        self.stepper = FleetStepper(setups, seed, vehicle_factory)
        self._ticks = 0

    @classmethod
    def from_config(cls, config: FleetConfig | str | Path, **kwargs: Any) -> VirtualFleet:
        """Build from a fleet YAML (path or loaded); the YAML's seed unless `seed=` is given."""
        if not isinstance(config, FleetConfig):
            config = load_fleet_config(config)
        kwargs.setdefault("seed", config.seed)
        return cls(setups_from_config(config), **kwargs)

    @property
    def vehicles(self) -> dict[int, "SimVehicle"]:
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


class _Endpoint(asyncio.DatagramProtocol):
    """One UDP socket: forwards what arrives, sends to configured and learned peers."""

    def __init__(self, name: str, on_datagram: Callable[[bytes], None], targets: Sequence[Address],
                 learn_peers: bool) -> None:
        self.name = name
        self._on_datagram = on_datagram
        self._peers: dict[Address, None] = dict.fromkeys(targets)
        self._learn = learn_peers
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

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        self.rx_datagrams += 1
        if self._learn:
            peer = (str(addr[0]), int(addr[1]))
            if peer not in self._peers and len(self._peers) < MAX_LEARNED_PEERS:
                self._peers[peer] = None
        try:
            self._on_datagram(data)
        except Exception:  # a bad datagram must not stop the endpoint
            log.exception("%s: datagram handler failed", self.name)

    def connection_lost(self, exc: Exception | None) -> None:
        if not self.closed.done():
            self.closed.set_result(None)

    def error_received(self, exc: Exception) -> None:
        # Typically ICMP port unreachable while the ground station is not up yet.
        self.errors += 1
        log.debug("%s: %s", self.name, exc)

    def send(self, datagram: bytes) -> None:
        transport = self.transport
        if transport is None or transport.is_closing():
            return
        for peer in self._peers:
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
        self.stepper = FleetStepper(setups, seed, vehicle_factory)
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
    def vehicles(self) -> dict[int, "SimVehicle"]:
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
                shared = _Endpoint("shared", lambda data: stepper.deliver(data, now()), self.gcs,
                                   self.learn_peers)
                await loop.create_datagram_endpoint(lambda: shared, local_addr=(self.bind_host, self.shared_port))
                for sid in self._setups:
                    self._endpoints[sid] = shared
            else:
                for sid in self._setups:
                    self._endpoints[sid] = _Endpoint(f"vehicle {sid}", self._deliver_to(sid), self.gcs,
                                                     self.learn_peers)
                # All at once: a few loop iterations however many vehicles (other fleets' pacing
                # loops may be busy in the same event loop).
                results = await asyncio.gather(
                    *(loop.create_datagram_endpoint(lambda e=self._endpoints[sid]: e,  # type: ignore[misc]
                                                    local_addr=(self.bind_host, setup.port or 0))
                      for sid, setup in self._setups.items()),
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

    def _deliver_to(self, system_id: int) -> Callable[[bytes], None]:
        stepper, now = self.stepper, self.now_s
        return lambda data: stepper.deliver(data, now(), system_id)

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
                endpoint.transport.close()
                closing.append(endpoint.closed)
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
        step, endpoints = self.stepper.step, self._endpoints
        max_step_s = MAX_CATCHUP_TICKS * tick_s
        due_s = self._sim_s
        while not self._stopping:
            clock_s = clock.now_s()
            target_s = min(clock_s, self._sim_s + max_step_s)
            started = time.perf_counter()
            try:
                for sid, datagram in step(target_s):
                    endpoints[sid].send(datagram)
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
