"""Helpers of the fault-matrix tests: a short demo mission, a recording run, telemetry tampering."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from gcs.config.loader import load_config
from gcs.config.schema import MissionConfig, SimVehicleConfig
from gcs.lab.harness import VirtualMission
from gcs.station.ground_station import GroundStation
from vehicle_sim.faults import Faults
from vehicle_sim.mavframe import FrameEncoder, mavlink, new_parser

CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"


def demo_cfg() -> MissionConfig:
    return load_config(CONFIG_DIR / "demo-3.yaml")


def short_cfg(base: MissionConfig, capacity: Mapping[int, float] | None = None, duration_s: float | None = None,
              v_s_v: float = 11.5,
              bias_v: Mapping[int, float] | None = None, **mission: Any) -> MissionConfig:
    """demo-3 with small packs and an earlier return (v_s 11.5 V): a sortie of ~1 min that
    still lands with a healthy reserve."""
    capacity = capacity or {1: 0.08, 2: 0.1, 3: 0.3}
    bias_v = bias_v or {}
    sim = dataclasses.replace(base.sim, vehicles={sid: SimVehicleConfig(c, bias_v.get(sid, 0.0))
                                                  for sid, c in capacity.items()})
    settings = dataclasses.replace(base.mission, duration_s=duration_s, **mission)
    control = dataclasses.replace(base.control, v_s_v=v_s_v)
    return dataclasses.replace(base, sim=sim, mission=settings, control=control)


@dataclasses.dataclass
class Recorded:
    """A finished virtual run: the mission, its events and metrics, the truth of the simulator."""

    vm: VirtualMission
    events: list[dict[str, Any]]
    metrics: list[dict[str, Any]]
    min_true_air_voltage_v: dict[int, float]

    @property
    def counters(self) -> dict[str, int]:
        return self.vm.station.planner.counters()

    def kinds(self, kind: str, system_id: int | None = None) -> list[dict[str, Any]]:
        return [e for e in self.events if e["event"] == kind and (system_id is None or e.get("system_id") == system_id)]


def run_recorded(cfg: MissionConfig, duration_s: float, faults: Mapping[int, Faults] | None = None,
                 until: Callable[[GroundStation, float], bool] | None = None,
                 before_tick: Callable[[VirtualMission, float], None] | None = None) -> Recorded:
    """Run ``cfg`` in virtual time, recording events, metrics and each vehicle's lowest *true*
    (simulator) pack voltage while airborne."""
    vm = VirtualMission(cfg, faults=faults)
    events: list[dict[str, Any]] = []
    metrics: list[dict[str, Any]] = []
    low: dict[int, float] = {sid: math.inf for sid in vm.vehicles}

    def sink(station: GroundStation, now_s: float) -> bool:
        events.extend(station.take_events())
        metrics.extend(station.take_metrics())
        for sid, sim in vm.vehicles.items():
            if not sim.landed:
                low[sid] = min(low[sid], sim.voltage_v)
        if before_tick is not None:
            before_tick(vm, now_s)
        return bool(until(station, now_s)) if until is not None else False

    vm.run(duration_s, sink)
    events.extend(vm.station.take_events())
    return Recorded(vm, events, metrics, low)


def shutdown_after_dockings(dockings: int, covering: int | None = None) -> Callable[[GroundStation, float], bool]:
    """Once ``dockings`` dockings succeeded (and vehicle ``covering``, if given, is in COVER), shut
    the mission down (everyone returns and docks); the run then stops when the mission finished."""
    def watch(station: GroundStation, now_s: float) -> bool:
        plan = station.planner
        ready = covering is None or plan.vehicle(covering).phase.value == "cover"
        if plan.dockings_succeeded >= dockings and ready and not plan.ending:
            station.request_shutdown(now_s, "return")
        return False
    return watch


class BatteryTamper:
    """Wraps a SimVehicle: rewrites the pack voltage its BATTERY_STATUS frames carry.

    ``tamper(t_s, cells_mv) -> cells_mv`` gets the vehicle time and the cell voltages (mV); every
    other frame passes untouched. Attribute reads fall through to the vehicle (true voltage etc.).
    """

    def __init__(self, vehicle: Any, tamper: Callable[[float, list[int]], list[int]]) -> None:
        self._vehicle = vehicle
        self._tamper = tamper
        self._parser = new_parser()
        self._enc = FrameEncoder(vehicle.system_id, 1)
        self.tampered = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._vehicle, name)

    def receive(self, datagram: bytes, now_s: float) -> None:
        self._vehicle.receive(datagram, now_s)

    def advance(self, now_s: float) -> list[bytes]:
        out = []
        for frame in self._vehicle.advance(now_s):
            if len(frame) > 9 and frame[0] == 0xFD and int.from_bytes(frame[7:10], "little") == 147:
                msg = self._parser.parse_char(frame)
                cells = [c for c in msg.voltages if c != 0xFFFF]
                new = self._tamper(now_s, list(cells))
                if new != cells:
                    self.tampered += 1
                    voltages = list(new) + [0xFFFF] * (10 - len(new))
                    frame = self._enc.encode(mavlink.MAVLink_battery_status_message, msg.id, msg.battery_function,
                                             msg.type, msg.temperature, voltages, msg.current_battery,
                                             msg.current_consumed, msg.energy_consumed, msg.battery_remaining,
                                             msg.time_remaining, msg.charge_state, list(msg.voltages_ext),
                                             msg.mode, msg.fault_bitmask)
            out.append(frame)
        return out


def tamper_fleet(vm: VirtualMission, system_id: int, tamper: Callable[[float, list[int]], list[int]]) -> BatteryTamper:
    link = vm.fleet.links[system_id]
    wrapper = BatteryTamper(link.vehicle, tamper)
    link.vehicle = wrapper  # type: ignore[assignment]
    return wrapper
