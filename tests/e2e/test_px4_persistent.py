"""The persistent mission on an all-PX4 fleet (the simulator's PX4 v1.14 personality: back in
OFFBOARD after each disarm, AUTO.TAKEOFF -> AUTO.LOITER by itself, ~1 m landing drift, EVENTs and
messages outside pymavlink's dialect), on the virtual clock: every relaunch succeeds."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from gcs.config.schema import MissionConfig
from gcs.lab.harness import VirtualMission
from gcs.mavlink.autopilots import AutopilotKind


def test_three_px4_vehicles_fly_three_cycles_each_every_docking_counted(demo_cfg: MissionConfig) -> None:
    vehicles = tuple(dataclasses.replace(v, autopilot=AutopilotKind.PX4) for v in demo_cfg.vehicles)
    cfg = dataclasses.replace(demo_cfg, vehicles=vehicles,
                              mission=dataclasses.replace(demo_cfg.mission, cycles=3, duration_s=1800.0))
    vm = VirtualMission(cfg)
    events: list[dict[str, Any]] = []
    vm.run(1800.0, lambda station, now_s: events.extend(station.take_events()))
    plan = vm.station.planner
    counters = plan.counters()
    assert vm.station.finished
    assert [(v.phase.value, v.cycles_done) for v in plan.vehicles] == [("done", 3)] * 3
    assert counters["launches"] == 9 and counters["dockings_succeeded"] == counters["dockings_attempted"] == 9
    assert counters["released"] == 0 and counters["overrides"] == 0
    assert not [e for e in events if e["event"] in ("fault", "command_failed", "action_failed")]
    # every relaunch found the vehicle back in OFFBOARD: the hold step before the arm made it armable
    holds = [e for e in events if e["event"] == "action" and e["action"] == "set_mode"]
    assert len(holds) >= 18
    for sid, sim in vm.vehicles.items():
        assert sim.counters.swaps == 3
        assert sum(e.kind == "rejected_event" for e in sim.events) == 0
        # PX4 re-homes where it arms and, once disarmed, where it landed (~1 m off its base): the
        # station's HOME_POSITION moved, and its takeoffs (above that home) and landings (at the
        # base) stayed right, every docking counted
        home = vm.station.fleet.records[sid].home
        assert home is not None and 0.5 < math.hypot(home.pos_ned_m[0], home.pos_ned_m[1]) < 1.5
    # PX4's messages outside pymavlink's dialect are frames of an unknown id, not drops
    codec = vm.station.codec
    assert set(codec.counters) <= {"frames", "encoded"}, codec.counters
    assert {8, 380, 411} <= set(codec.unknown_ids)
