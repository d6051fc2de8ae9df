"""Helpers for the config and mission tests: a valid mapping and a fake fleet (no sockets)."""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from gcs.config.loader import parse_config
from gcs.config.schema import MissionConfig
from gcs.mission.planner import (
    Action,
    ActionResult,
    Arm,
    Disarm,
    Land,
    MissionPlanner,
    Observation,
    SetMode,
    Takeoff,
)
from gcs.mission.types import LaunchProgram

CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"


def demo_mapping() -> dict[str, Any]:
    """A fresh copy of config/demo-3.yaml as a mapping."""
    return copy.deepcopy(yaml.safe_load((CONFIG_DIR / "demo-3.yaml").read_text()))


def make_config(**mission: Any) -> MissionConfig:
    """demo-3 with ``mission`` keys overridden."""
    data = demo_mapping()
    data["mission"].update(mission)
    return parse_config(data, CONFIG_DIR)


def launch_programs(cfg: MissionConfig) -> dict[int, LaunchProgram]:
    """Each vehicle's launch program: its autopilot profile, as the ground station hands it in."""
    from gcs.station.ground_station import autopilot_profiles

    return dict(autopilot_profiles(cfg))




@dataclass
class FakeVehicle:
    """What the fake autopilot knows of itself: a docked, charged vehicle at its base."""
    system_id: int
    pos: tuple[float, float]
    alt_m: float = 0.0
    armed: bool = False
    landed: bool = True
    voltage_v: float = 12.4
    alive: bool = True
    v_crit_v: float = 10.3
    switched: bool = False
    guided: bool | None = None
    mode_rx_s: float | None = None
    mode: str | None = None  # the HEARTBEAT's mode name when not guided (None: LOITER)
    failsafe_rx_s: float | None = None  # the autopilot's last failsafe report

    def observe(self) -> Observation:
        mode = "" if self.guided is None else ("GUIDED" if self.guided else (self.mode or "LOITER"))
        return Observation(system_id=self.system_id, alive=self.alive, position_ned_m=self.pos,
                           altitude_m=self.alt_m, armed=self.armed, landed=self.landed,
                           voltage_v=self.voltage_v, v_crit_v=self.v_crit_v,
                           switched_to_docking=self.switched, guided=self.guided, mode_name=mode,
                           mode_rx_s=self.mode_rx_s, failsafe_rx_s=self.failsafe_rx_s,
                           failsafe_text="" if self.failsafe_rx_s is None else "Failsafe activated")


@dataclass
class FakeFleet:
    """Executes the planner's actions instantly (or fails those listed in ``fail``) and moves
    vehicles with goals straight onto them: hand-built observations, no physics."""
    cfg: MissionConfig
    planner: MissionPlanner
    vehicles: dict[int, FakeVehicle] = field(default_factory=dict)
    fail: dict[tuple[int, str], str] = field(default_factory=dict)
    log: list[Action] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)

    @classmethod
    def build(cls, cfg: MissionConfig) -> FakeFleet:
        fleet = cls(cfg, MissionPlanner(cfg, launch=launch_programs(cfg)))
        for v in cfg.vehicles:
            fleet.vehicles[v.system_id] = FakeVehicle(v.system_id, v.base_ned_m)
        return fleet

    def execute(self, action: Action, now_s: float) -> None:
        self.log.append(action)
        v = self.vehicles[action.system_id]
        kind = type(action).__name__.lower()
        if (v.system_id, kind) in self.fail or not v.alive:
            reason = self.fail.get((v.system_id, kind), "no link")
            self.planner.handle_result(ActionResult(action.action_id, v.system_id, False, reason),
                                       now_s)
            return
        if isinstance(action, Arm):
            v.armed = True
        elif isinstance(action, Disarm):
            v.armed = False
        elif isinstance(action, Takeoff):
            v.alt_m, v.landed = action.altitude_m, False
        elif isinstance(action, Land):
            v.alt_m, v.landed = 0.0, True
        else:
            assert isinstance(action, SetMode) and action.mode in ("guided", "hold")
        self.planner.handle_result(ActionResult(action.action_id, v.system_id, True), now_s)

    def step(self, now_s: float, move: bool = True) -> list[Action]:
        actions = self.planner.update(now_s, [v.observe() for v in self.vehicles.values()])
        for a in actions:
            self.execute(a, now_s)
        if move:
            view = self.planner.control_view()
            for i, sid in enumerate(view.system_ids):
                g = view.goal_ned_m[i]
                if view.streaming[i] and not math.isnan(g[0]):
                    self.vehicles[int(sid)].pos = (float(g[0]), float(g[1]))
        self.events += self.planner.drain_events()
        return actions

    def run(self, t0_s: float, t1_s: float, dt_s: float = 1.0, move: bool = True) -> float:
        t = t0_s
        while t < t1_s - 1e-9:
            t += dt_s
            self.step(t, move)
        return t

    def phase(self, sid: int) -> str:
        return self.planner.vehicle(sid).phase.value

    def kinds(self, kind: str, sid: int | None = None) -> list[dict[str, Any]]:
        return [e for e in self.events if e["event"] == kind
                and (sid is None or e.get("system_id") == sid)]
