"""A fleet of simulated vehicles and their links, sans-I/O: datagrams and the time in, datagrams out.

`FleetStepper` holds the vehicles and two fault channels each (`faults.FaultyChannel`, uplink and
downlink); `deliver()` offers a datagram from the ground side, `step(now_s)` hands each vehicle what
has arrived, advances it to `now_s` and returns what reaches the ground side, as
`(system_id, datagram)`. `VehicleSetup` is one vehicle to build (its parameters, its link faults,
and the UDP port a runner binds for it). Seeds: the fleet seed gives every vehicle its own
(`vehicle_seed`) and every channel its own random stream, so the same seed gives the same bytes.
No sockets, no clocks, no sleeping: `runner` drives this on a virtual, real or scaled clock, and
`gcs.lab.harness` wires it to a ground station in one loop.
"""

from __future__ import annotations

import logging
import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

from vehicle_sim.faults import PERFECT_LINK, Direction, Faults, FaultyChannel
from vehicle_sim.params import VehicleParams
from vehicle_sim.vehicle import SimVehicle

if TYPE_CHECKING:
    from vehicle_sim.fleet_config import FleetConfig

__all__ = ["FleetStepper", "SimLink", "VehicleFactory", "VehicleLike", "VehicleSetup", "as_setups",
           "setups_from_config", "vehicle_seed"]

log = logging.getLogger(__name__)


class VehicleLike(Protocol):
    """The sans-I/O vehicle interface the fleet drives (`SimVehicle`)."""

    def receive(self, datagram: bytes, now_s: float) -> None: ...

    def advance(self, now_s: float) -> list[bytes]: ...


VehicleFactory = Callable[[Any, int], VehicleLike]


@dataclass(frozen=True)
class VehicleSetup:
    """One vehicle to simulate: its parameters, its link faults and (optionally) a fixed port."""

    params: VehicleParams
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
    vehicle: SimVehicle
    uplink: FaultyChannel
    downlink: FaultyChannel
    receive_errors: int = 0  # datagrams the vehicle raised on (logged; the fleet goes on)
    advance_errors: int = 0  # steps the vehicle raised in (isolate_failures: logged 1st, 2nd, 4th...; the fleet goes on)

    def counters(self) -> dict[str, Any]:
        return {"uplink": self.uplink.counters.as_dict(), "downlink": self.downlink.counters.as_dict(),
                "receive_errors": self.receive_errors, "advance_errors": self.advance_errors}


class FleetStepper:
    """Vehicles plus fault channels, stepped by the caller's time. Sans-I/O."""

    def __init__(self, setups: Sequence[VehicleSetup | VehicleParams], seed: int = 1,
                 vehicle_factory: VehicleFactory | None = None, isolate_failures: bool = False) -> None:
        """isolate_failures: a vehicle raising in its step is counted (`advance_errors`), logged and
        skipped, so that the others fly on (a running simulator: `runner.SimFleet`); False (tests and
        virtual runs): the exception propagates."""
        self.isolate_failures = isolate_failures
        setups = as_setups(setups)
        ids = [setup.system_id for setup in setups]
        if len(set(ids)) != len(ids):
            raise ValueError(f"system ids must be unique, got {ids}")
        if not setups:
            raise ValueError("a fleet needs at least one vehicle")
        self.seed = seed
        factory: VehicleFactory = vehicle_factory if vehicle_factory is not None else SimVehicle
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
        self.link_datagrams: list[tuple[int, int, bytes]] = []  # last step's (system id, link >= 1, datagram)

    @property
    def vehicles(self) -> dict[int, SimVehicle]:
        return {sid: link.vehicle for sid, link in self.links.items()}

    def deliver(self, datagram: bytes, now_s: float, system_id: int | None = None, peer: int = 0) -> None:
        """A datagram from the ground side reaches one vehicle's link (None: every vehicle's).

        peer >= 1: from another peer (a second ground station, the vehicle's link `peer`); its own
        streams come back in `link_datagrams`. Only the station's link (0) has the fault channels."""
        if peer:
            for target in (self._links if system_id is None else (self.links[system_id],)):
                target.vehicle.receive(datagram, now_s, peer)
            return
        if system_id is None:
            for link in self._links:
                link.uplink.push(datagram, now_s)
        else:
            self.links[system_id].uplink.push(datagram, now_s)

    def step(self, now_s: float) -> list[tuple[int, bytes]]:
        """Feed arrived datagrams, advance every vehicle to `now_s`, return what the ground gets."""
        return [(sid, datagram) for sid, sent in self.step_by_vehicle(now_s) for datagram in sent]

    def step_by_vehicle(self, now_s: float) -> list[tuple[int, list[bytes]]]:
        """`step`, its datagrams as (system id, that vehicle's datagrams in order) for the vehicles
        that sent any (a runner sends each vehicle's from its own socket)."""
        out: list[tuple[int, list[bytes]]] = []
        link_out: list[tuple[int, int, bytes]] = []
        self.link_datagrams = link_out
        for link in self._links:
            vehicle = link.vehicle
            for datagram in link.uplink.pop_ready(now_s):
                try:
                    vehicle.receive(datagram, now_s)
                except Exception:  # one bad datagram must not stop the fleet
                    link.receive_errors += 1
                    log.exception("vehicle %d: receive failed on %r", link.system_id, datagram[:32])
            try:
                frames = vehicle.advance(now_s)
            except Exception:
                if not self.isolate_failures:
                    raise
                link.advance_errors += 1  # a vehicle that breaks must not stop the others
                n = link.advance_errors
                if n & (n - 1) == 0:  # the 1st, 2nd, 4th, 8th ... time
                    log.exception("vehicle %d: step %d failed at t=%.3f s", link.system_id, n, now_s)
                continue
            sent = link.downlink.relay(frames, now_s)
            if sent:
                out.append((link.system_id, sent))
            take = getattr(vehicle, "take_link_frames", None)
            if take is not None:
                for peer, frames in take(now_s).items():
                    link_out += [(link.system_id, peer, datagram) for datagram in frames]
        return out

    def counters(self) -> dict[int, dict[str, Any]]:
        """Per vehicle, per direction, what the fault channels did (plus receive errors)."""
        return {sid: link.counters() for sid, link in self.links.items()}

