"""The operator's commands (``GroundStation.operator_command``) on the whole stack, virtual clock:
each goes through the mission's own paths, is logged, and the simulated vehicles do what it says."""

from __future__ import annotations

import math
from typing import Any

import pytest
from e2e_helpers import CONFIG_DIR, phases_of

from gcs.config.loader import load_config
from gcs.config.schema import MissionConfig
from gcs.lab.harness import VirtualMission
from gcs.mission.types import Phase
from gcs.station.ground_station import GroundStation
from gcs.station.operator import OperatorCommandError


@pytest.fixture(scope="module")
def demo_cfg() -> MissionConfig:
    return load_config(CONFIG_DIR / "demo-3.yaml")


class Run:
    """A virtual demo-3 mission with its events collected."""

    def __init__(self, cfg: MissionConfig) -> None:
        self.vm = VirtualMission(cfg)
        self.events: list[dict[str, Any]] = []

    @property
    def station(self) -> GroundStation:
        return self.vm.station

    def run_until(self, done: Any, limit_s: float) -> None:
        """Fly until ``done(station)`` (checked every tick) or ``limit_s`` more mission seconds."""
        def sink(station: GroundStation, now_s: float) -> bool:
            self.events.extend(station.take_events())
            return bool(done(station))

        self.vm.run(limit_s, sink)
        self.events.extend(self.station.take_events())

    def phase(self, system_id: int) -> Phase:
        return self.station.planner.vehicle(system_id).phase


def _both_covering(station: GroundStation) -> bool:
    """Vehicles 1 and 2 in the field, 3 on standby: the steady state after the initial launches."""
    return all(station.planner.vehicle(s).phase == Phase.COVER for s in (1, 2))


def test_return_vehicle_sends_it_home_and_a_standby_vehicle_takes_its_slot(demo_cfg: MissionConfig) -> None:
    run = Run(demo_cfg)
    run.run_until(_both_covering, 120.0)
    assert run.phase(1) == Phase.COVER
    t0 = run.vm.now_s
    volts_at_return = run.station.planner.vehicle(1).obs.voltage_v
    assert volts_at_return is not None and volts_at_return > demo_cfg.control.v_s_v  # not a low-battery return
    record = run.station.operator_command("return_vehicle", t0, system_id=1, via="test")
    assert record["accepted"] and record["event"] == "operator_command" and record["system_id"] == 1
    assert run.phase(1) == Phase.EXIT
    run.run_until(lambda st: st.planner.vehicle(1).phase == Phase.SWAP, 120.0)
    assert run.phase(1) == Phase.SWAP
    logged = [e for e in run.events if e["event"] == "operator_command"]
    assert logged == [record]
    after = run.events[run.events.index(record):]
    seq = [p for _, p in phases_of(after, 1)]
    assert seq[:3] == ["exit", "land", "swap"], seq
    sim = run.vm.vehicles[1]
    north, east = run.station.fleet.records[1].position_ned_m
    base = demo_cfg.vehicles[0].base_ned_m
    assert math.dist((north, east), base) < 0.5 and not sim.armed
    assert any(e["event"] == "release" and e["system_id"] == 3 and t0 <= e["t_s"] <= t0 + 0.2 for e in run.events)
    # a vehicle on the ground cannot be sent home; nothing changes, and that is logged too
    refused = run.station.operator_command("return_vehicle", run.vm.now_s, system_id=1)
    assert not refused["accepted"] and "not flying" in refused["detail"] and run.phase(1) == Phase.SWAP


def test_hold_launches_keeps_the_freed_slot_waiting_until_resumed(demo_cfg: MissionConfig) -> None:
    run = Run(demo_cfg)
    run.run_until(_both_covering, 120.0)
    assert run.station.operator_command("hold_launches", run.vm.now_s)["accepted"]
    assert not run.station.operator_command("hold_launches", run.vm.now_s)["accepted"]  # already held
    assert run.station.operator_command("return_vehicle", run.vm.now_s, system_id=1)["accepted"]
    run.run_until(lambda st: False, 30.0)
    assert run.phase(3) == Phase.STANDBY and run.station.planner.pending_releases == 1
    assert not any(e["event"] == "launch" and e["system_id"] == 3 for e in run.events)
    resumed_s = run.vm.now_s
    assert run.station.operator_command("resume_launches", resumed_s)["accepted"]
    run.run_until(lambda st: st.planner.vehicle(3).phase == Phase.LAUNCH, 5.0)
    launch = next(e for e in run.events if e["event"] == "launch" and e["system_id"] == 3)
    assert launch["t_s"] >= resumed_s and run.station.planner.pending_releases == 0


@pytest.mark.parametrize(("command", "mode", "landing_phase"), [("return_all", "return", Phase.EXIT),
                                                                 ("land_all", "land", Phase.LAND)])
def test_return_all_and_land_all_are_the_missions_own_shutdown(demo_cfg: MissionConfig, command: str, mode: str,
                                                               landing_phase: Phase) -> None:
    run = Run(demo_cfg)
    run.run_until(_both_covering, 120.0)
    record = run.station.operator_command(command, run.vm.now_s)
    assert record["accepted"] and "system_id" not in record
    plan = run.station.planner
    assert plan.ending and plan.end_reason == "shutdown" and plan.end_mode == mode
    run.run_until(lambda st: False, 1.0)
    assert run.phase(1) == landing_phase
    run.run_until(lambda st: st.finished, 120.0)
    assert run.station.finished
    assert not any(e["event"] == "launch" and e["t_s"] > record["t_s"] for e in run.events)
    assert all(not sim.armed for sim in run.vm.vehicles.values())
    if mode == "land":  # landed where it was, inside Q: not at its base
        north, east = run.station.fleet.records[1].position_ned_m
        assert math.dist((north, east), demo_cfg.vehicles[0].base_ned_m) > 0.5
    again = run.station.operator_command(command, run.vm.now_s)
    assert not again["accepted"] and again["detail"] == "the mission has ended"


def test_unknown_commands_and_vehicles_are_refused_and_not_logged(demo_cfg: MissionConfig) -> None:
    station = GroundStation(demo_cfg)
    with pytest.raises(OperatorCommandError, match="command: unknown operator command 'fly_away'"):
        station.operator_command("fly_away", 0.0)
    with pytest.raises(OperatorCommandError, match="system_id: 9 is not a vehicle of the fleet"):
        station.operator_command("return_vehicle", 0.0, system_id=9)
    with pytest.raises(OperatorCommandError, match="system_id: None"):
        station.operator_command("return_vehicle", 0.0)
    assert station.take_events() == []
