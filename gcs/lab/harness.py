"""The bundled simulated fleet for a mission, and a virtual-time run of the whole stack.

``sim_setups(cfg)`` turns a mission config into ``vehicle_sim`` setups: one simulated vehicle per
configured vehicle, with its home (the base station x_B) projected from the mission origin, its
personality, and the ``sim:`` section's battery knobs (worn pack, sensor bias) and link faults.
With ``link.signing`` the vehicles hold the mission's key and require signed input as it does.

``VirtualMission`` runs a ``GroundStation`` and those vehicles in lockstep on a virtual clock:
every step the vehicles advance, their datagrams (real MAVLink bytes) go through their fault
channels to the station, the station ticks at its control rate, and its datagrams go back.
No sockets and no sleeping, so a four-hour mission runs as fast as the CPU allows, and the same
seed gives the same run.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from gcs.common.geo import GeoOrigin, ned_m_to_latlon
from gcs.config.schema import MissionConfig
from gcs.mavlink.profiles import profile_for
from gcs.station.ground_station import GroundStation, TlogSink
from vehicle_sim.faults import PERFECT_LINK, Faults
from vehicle_sim.fleet import FleetStepper, VehicleSetup
from vehicle_sim.params import BatteryParams, SigningParams, VehicleParams

DEFAULT_SIM_ORIGIN = GeoOrigin(47.3977, 8.5456, 0.0)
"""Where the simulated fleet lives when the mission has no geodetic origin (local frames)."""


def sim_setups(cfg: MissionConfig, faults: Mapping[int, Faults] | None = None,
               telemetry_rate_hz: float | None = None) -> list[VehicleSetup]:
    """One simulated vehicle per configured vehicle, homed at its base station."""
    origin = DEFAULT_SIM_ORIGIN if cfg.origin is None else GeoOrigin(cfg.origin.lat_deg, cfg.origin.lon_deg, cfg.origin.alt_m)
    sig = cfg.link.signing
    signing = None if sig is None else SigningParams(key=sig.key.secret, require=sig.require)
    setups = []
    for v in cfg.vehicles:
        lat, lon = ned_m_to_latlon(v.base_ned_m, origin)
        knobs = cfg.sim.vehicles.get(v.system_id)
        battery = BatteryParams()
        if knobs is not None:
            battery = replace(battery, capacity_scale=knobs.capacity_scale, voltage_bias_v=knobs.voltage_bias_v)
        # the ground crew swaps a pack where the station counts a docking
        swap_radius_m = cfg.mission.swap_radius_m or profile_for(v.autopilot).swap_radius_m
        params = VehicleParams(system_id=v.system_id, personality=v.autopilot.value, home_lat_deg=float(lat),
                               home_lon_deg=float(lon), home_alt_m=origin.alt_m, battery=battery,
                               swap_s=cfg.mission.swap_s, swap_radius_m=swap_radius_m,
                               gcs_system_id=cfg.link.gcs_system_id, signing=signing)
        setups.append(VehicleSetup(params=params, faults=(faults or {}).get(v.system_id, PERFECT_LINK)))
    return setups


def sim_config(cfg: MissionConfig, port: int) -> MissionConfig:
    """The mission with every vehicle on one local UDP port (where the bundled fleet sends)."""
    conn = f"udpin:127.0.0.1:{port}"
    vehicles = tuple(dataclasses.replace(v, connection=conn) for v in cfg.vehicles)
    return dataclasses.replace(cfg, link=dataclasses.replace(cfg.link, connection=conn), vehicles=vehicles)


@dataclass
class RunStats:
    """What a virtual run did: mission seconds, steps, datagrams each way."""

    mission_s: float = 0.0
    steps: int = 0
    ticks: int = 0
    datagrams_up: int = 0
    datagrams_down: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


class VirtualMission:
    """A ground station and its simulated fleet, exchanging MAVLink bytes on one virtual clock.

    ``physics_dt_s``: how often vehicles advance and datagrams move (vehicles integrate inside
    with their own physics step); by default once per control tick, so that the station has,
    at every tick, all that its vehicles sent until then. The station ticks at
    ``cfg.mission.control_rate_hz``.
    ``on_tick(station, now_s)`` runs after every control tick (events/metrics sinks, fault
    injection); returning True stops the run.
    """

    def __init__(self, cfg: MissionConfig, *, physics_dt_s: float | None = None,
                 faults: Mapping[int, Faults] | None = None,
                 tlog: TlogSink | None = None, station: GroundStation | None = None,
                 setups: list[VehicleSetup] | None = None) -> None:
        self.cfg = cfg
        self.physics_dt_s = 1.0 / cfg.mission.control_rate_hz if physics_dt_s is None else physics_dt_s
        self.station = station if station is not None else GroundStation(cfg, tlog=tlog)
        self.fleet = FleetStepper(setups if setups is not None else sim_setups(cfg, faults), seed=cfg.sim.seed)
        self.now_s = 0.0
        self._steps = 0
        self.tick_period_s = 1.0 / cfg.mission.control_rate_hz
        self._next_tick_s = 0.0
        self.stats = RunStats()

    @property
    def vehicles(self) -> dict[int, Any]:
        return self.fleet.vehicles

    def run(self, duration_s: float, on_tick: Callable[[GroundStation, float], bool | None] | None = None,
            stop_when_finished: bool = True) -> RunStats:
        """Advance by up to ``duration_s`` mission seconds; stops early once the mission ends."""
        station, fleet = self.station, self.fleet
        if not station.started:
            station.start(self.now_s)
        end_step = self._steps + max(0, math.ceil(duration_s / self.physics_dt_s - 1e-9))
        stats = self.stats
        while self._steps < end_step:
            self._steps += 1
            now_s = self.now_s = self._steps * self.physics_dt_s
            arrived = fleet.step(now_s)
            stats.datagrams_down += len(arrived)
            for system_id, datagram in arrived:
                station.handle_bytes(datagram, ("sim", system_id), now_s)
            if now_s + 1e-9 >= self._next_tick_s:
                self._next_tick_s += self.tick_period_s
                station.tick(now_s)
                stats.ticks += 1
                stop = on_tick(station, now_s) if on_tick is not None else None
                for datagram, target in station.take_outbox():
                    fleet.deliver(datagram, now_s, target)
                    stats.datagrams_up += 1
                if stop or (stop_when_finished and station.finished):
                    break
        stats.mission_s, stats.steps = self.now_s, self._steps
        return stats
