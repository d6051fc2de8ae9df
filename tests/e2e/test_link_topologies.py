"""How vehicles reach the service: one UDP port per vehicle, or every vehicle from one shared port.
Real UDP on 127.0.0.1, in virtual time (``virtual_time``): deadlines are mission seconds."""

from __future__ import annotations

import asyncio
import dataclasses
import socket
from typing import Any

from virtual_time import loop_clocks, run_in_virtual_time

from gcs.config.schema import MissionConfig
from gcs.edge.service import run_service
from gcs.lab.harness import sim_setups
from gcs.mission.types import Phase
from gcs.station.ground_station import GroundStation
from vehicle_sim.clock import Clock
from vehicle_sim.runner import SimFleet


def _free_udp_port() -> int:
    # Bind port 0 to learn a free port, then release it for the service to bind.
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def _fly_until_covering(cfg: MissionConfig, make_fleets: Any, want_cover: int,
                              timeout_s: float = 200.0) -> tuple[GroundStation, list[int]]:
    """Fly until ``want_cover`` vehicles cover Q, then land everyone; returns who was covering.
    ``make_fleets(endpoints, fleet_clock)`` builds the fleets once the service's ports are open."""
    station = GroundStation(cfg)
    clock, fleet_clock = loop_clocks()
    covering: list[int] = []
    stop = asyncio.Event()
    fleets: list[SimFleet] = []

    def on_endpoints(endpoints: list[Any]) -> None:
        fleets.extend(make_fleets(endpoints, fleet_clock))
        for fleet in fleets:
            starts.append(asyncio.get_running_loop().create_task(fleet.start()))

    def watch(now_s: float) -> None:
        now_covering = [vm.system_id for vm in station.planner.vehicles if vm.phase == Phase.COVER]
        if len(now_covering) >= want_cover and not stop.is_set():
            covering.extend(now_covering)
            stop.set()

    starts: list[asyncio.Task[None]] = []
    try:
        await asyncio.wait_for(run_service(station, clock, stop=stop, status=watch, status_period_s=0.2,
                                           install_signal_handlers=False, on_endpoints=on_endpoints), timeout_s)
    finally:
        for task in starts:
            await task
        for fleet in fleets:
            await fleet.stop()
    return station, covering


def test_one_port_per_vehicle(demo_cfg: MissionConfig) -> None:
    ports = {v.system_id: _free_udp_port() for v in demo_cfg.vehicles}
    vehicles = tuple(dataclasses.replace(v, connection=f"udpin:127.0.0.1:{ports[v.system_id]}") for v in demo_cfg.vehicles)
    cfg = dataclasses.replace(demo_cfg, vehicles=vehicles, link=dataclasses.replace(demo_cfg.link, connection=None),
                              mission=dataclasses.replace(demo_cfg.mission, launch_interval_s=2.0))
    setups = {s.system_id: s for s in sim_setups(cfg)}

    def make_fleets(endpoints: list[Any], clock: Clock) -> list[SimFleet]:
        assert len(endpoints) == 3
        by_port = {e.local_address[1]: e for e in endpoints}
        return [SimFleet([setups[sid]], gcs=("127.0.0.1", by_port[port].local_address[1]), clock=clock)
                for sid, port in ports.items()]

    station, covering = run_in_virtual_time(_fly_until_covering(cfg, make_fleets, want_cover=2))
    # Each vehicle was heard on, and answered through, its own endpoint.
    sources = {sid: station.route(sid) for sid in ports}
    assert len({src[0] for src in sources.values() if src is not None}) == 3
    assert len(covering) >= 2 and station.finished


def test_vehicles_sharing_one_port_are_told_apart_by_system_id(demo_cfg: MissionConfig) -> None:
    port = _free_udp_port()
    conn = f"udpin:127.0.0.1:{port}"
    cfg = dataclasses.replace(demo_cfg, vehicles=tuple(dataclasses.replace(v, connection=conn) for v in demo_cfg.vehicles),
                              link=dataclasses.replace(demo_cfg.link, connection=conn),
                              mission=dataclasses.replace(demo_cfg.mission, launch_interval_s=2.0))

    def make_fleets(endpoints: list[Any], clock: Clock) -> list[SimFleet]:
        return [SimFleet(sim_setups(cfg), gcs=("127.0.0.1", port), shared_port=0, clock=clock)]

    station, covering = run_in_virtual_time(_fly_until_covering(cfg, make_fleets, want_cover=2))
    sources = {station.route(v.system_id) for v in cfg.vehicles}
    assert len(sources) == 1  # one address for all...
    assert len(covering) >= 2 and station.finished  # ...yet each was armed, launched and flown on its own
    assert station.fleet.counters["roaming_rejected"] == 0
