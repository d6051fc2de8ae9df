"""The mission journal: atomic writes, validation against the config, and a resume on the
virtual clock (the same simulated vehicles fly on while the station is dead, then a new station
built from the journal takes them back)."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any

import pytest
from restart_helpers import CONFIG_DIR

from gcs.common.errors import ConfigError
from gcs.config.loader import load_config
from gcs.config.schema import MissionConfig
from gcs.edge.journal import (
    MissionJournal,
    load_journal,
    resume_mission_time_s,
    resume_station,
    write_json_atomic,
)
from gcs.lab.harness import sim_setups
from gcs.mavlink.autopilots import AutopilotKind
from gcs.mission.types import Phase
from gcs.station.ground_station import GroundStation
from vehicle_sim.fleet import FleetStepper

DT_S = 0.05


@pytest.fixture(scope="module")
def cfg() -> MissionConfig:
    base = load_config(CONFIG_DIR / "demo-3.yaml")
    # The autopilot failsafes stay on (set up before the first launch, journaled); the station's
    # downtime here (up to 40 s) is shorter than their GCS-loss timeout, so the vehicles hover on
    # (a longer one lands them by their own failsafe: test_failsafes_on_resume).
    fs = base.autopilot_failsafes
    fs = dataclasses.replace(fs, gcs_loss=dataclasses.replace(fs.gcs_loss, timeout_s=120.0))
    return dataclasses.replace(base, mission=dataclasses.replace(base.mission, field_count=3, launch_interval_s=2.0,
                                                                 duration_s=400.0), autopilot_failsafes=fs)


class Lockstep:
    """A station and a simulated fleet on one virtual clock; the station can die and be replaced."""

    def __init__(self, cfg: MissionConfig) -> None:
        self.fleet = FleetStepper(sim_setups(cfg), seed=cfg.sim.seed)
        self.station: GroundStation | None = GroundStation(cfg)
        self.now_s, self.steps = 0.0, 0
        self.events: list[dict[str, Any]] = []
        self.journal: MissionJournal | None = None

    def run(self, duration_s: float) -> None:
        end = self.steps + round(duration_s / DT_S)
        while self.steps < end:
            self.steps += 1
            now_s = self.now_s = self.steps * DT_S
            arrived = self.fleet.step(now_s)
            station = self.station
            if station is None:  # the service is dead: telemetry goes nowhere
                continue
            for sid, datagram in arrived:
                station.handle_bytes(datagram, ("sim", sid), now_s)
            if self.steps % 2 == 0:  # 10 Hz control
                if not station.started:
                    station.start(now_s)
                station.tick(now_s)
                for datagram, target in station.take_outbox():
                    self.fleet.deliver(datagram, now_s, target)
                new = station.take_events()
                self.events += new
                if self.journal is not None and new:
                    self.journal.write(station, now_s, 1000.0 + now_s, len(new))


def test_atomic_write_replaces_the_file_and_leaves_no_temp(tmp_path: Path) -> None:
    path = tmp_path / "journal.json"
    write_json_atomic(path, {"a": 1})
    write_json_atomic(path, {"a": 2, "t": float("inf")})
    assert json.loads(path.read_text().replace("Infinity", "1e999")) == {"a": 2, "t": float("inf")}
    assert sorted(os.listdir(tmp_path)) == ["journal.json"]


def test_journal_refuses_another_fleet_and_garbage(cfg: MissionConfig, tmp_path: Path) -> None:
    station = GroundStation(cfg)
    station.start(0.0)
    path = tmp_path / "journal.json"
    MissionJournal(path).write(station, 0.0, 1000.0, 1)
    assert load_journal(path, cfg).event_seq == 1
    other = dataclasses.replace(cfg, vehicles=cfg.vehicles[:2])
    with pytest.raises(ConfigError, match=r"journal: .* is for another fleet .*\[1, 2\]"):
        load_journal(path, other)
    px4 = dataclasses.replace(cfg, vehicles=tuple(dataclasses.replace(v, autopilot=AutopilotKind.PX4) for v in cfg.vehicles))
    with pytest.raises(ConfigError, match="another fleet"):
        load_journal(path, px4)
    path.write_text("{not json")
    with pytest.raises(ConfigError, match="not a valid journal"):
        load_journal(path, cfg)
    with pytest.raises(ConfigError, match="cannot read"):
        load_journal(tmp_path / "missing.json", cfg)
    path.write_text(json.dumps({"version": 1, "fleet": json.loads(json.dumps(
        [{"system_id": v.system_id, "autopilot": v.autopilot.value, "base_ned_m": list(v.base_ned_m)} for v in cfg.vehicles]))}))
    with pytest.raises(ConfigError, match="invalid journal"):
        load_journal(path, cfg)


def test_resume_mission_time_counts_the_downtime() -> None:
    from gcs.edge.journal import JournalRecord

    record = JournalRecord(t_s=100.0, wall_time_s=5000.0, event_seq=3, writes=2, planner={},
                           station_counters={}, invariants={}, restarts=0)
    assert resume_mission_time_s(record, 5004.0, speedup=5.0) == pytest.approx(120.0)
    assert resume_mission_time_s(record, 4000.0) == 100.0  # a clock stepped back: no negative downtime


def test_resume_on_the_virtual_clock_takes_every_vehicle_back(cfg: MissionConfig, tmp_path: Path) -> None:
    path = tmp_path / "journal.json"
    run = Lockstep(cfg)
    run.journal = MissionJournal(path)
    run.run(40.0)
    assert run.station is not None
    assert [vm.phase for vm in run.station.planner.vehicles] == [Phase.COVER] * 3
    logged = len(run.events)
    # The station dies; 10 s later a new one is built from the journal.
    run.station = None
    run.run(10.0)
    record = load_journal(path, cfg)
    assert record.event_seq == logged and record.planner["counters"]["launches"] == 3
    station = GroundStation(cfg)
    plan = resume_station(station, record, run.now_s)
    assert [(vm.phase, vm.resume_phase) for vm in plan.vehicles] == [(Phase.LOST, Phase.COVER)] * 3
    assert all(vm.pending is None for vm in plan.vehicles)
    run.station, run.journal = station, MissionJournal.resuming(path, record)
    run.run(5.0)
    after = run.events[logged:]
    assert [e["event"] for e in after][0] == "resumed"
    assert {e["system_id"] for e in after if e["event"] == "recovered"} == {1, 2, 3}
    modes = [e for e in after if e["event"] == "action" and e["action"] == "set_mode"]
    assert {e["system_id"] for e in modes} == {1, 2, 3}  # GUIDED / OFFBOARD re-asserted
    assert [vm.phase for vm in station.planner.vehicles] == [Phase.COVER] * 3
    assert not [e for e in after if e["event"] in ("command_failed", "fault", "invariant_violation")]
    # The mission runs on to its end: counters continue, cycles go on, the journal follows.
    run.run(400.0)
    assert station.finished
    end = next(e for e in run.events if e["event"] == "mission_end")
    assert end["launches"] > 3 and end["dockings_succeeded"] >= 3
    assert end["invariants"]["total"] == 0
    assert load_journal(path, cfg).event_seq == len(run.events)
    assert load_journal(path, cfg).restarts == 1


def test_a_vehicle_that_landed_while_the_station_was_dead(cfg: MissionConfig, tmp_path: Path) -> None:
    path = tmp_path / "journal.json"
    run = Lockstep(cfg)
    run.journal = MissionJournal(path)
    run.run(40.0)
    run.station = None
    # Vehicle 2 is landed by hand (RC) at its base while nobody watches.
    from gcs.mavlink.codec import MavlinkCodec

    codec = MavlinkCodec(src_system=250)
    run.fleet.deliver(codec.encode_command_long(2, 21, (0.0, 0.0, 0.0, float("nan"), float("nan"), float("nan"), 0.0)),
                      run.now_s, 2)
    run.run(40.0)
    assert run.fleet.vehicles[2].landed
    station = GroundStation(cfg)
    resume_station(station, load_journal(path, cfg), run.now_s)
    run.station = station
    run.run(30.0)
    v2 = station.planner.vehicle(2)
    assert v2.phase in (Phase.LAND, Phase.SWAP, Phase.STANDBY, Phase.FAULTED), v2.phase
    recovered = [e for e in run.events if e["event"] == "phase" and e.get("system_id") == 2 and e["from"] == "lost"]
    assert recovered and recovered[0]["reason"] in ("landed at base while lost", "landed away from base while lost")


def test_resume_does_not_hand_slots_to_the_standby_vehicle(cfg: MissionConfig, tmp_path: Path) -> None:
    two = dataclasses.replace(cfg, mission=dataclasses.replace(cfg.mission, field_count=2))
    path = tmp_path / "journal.json"
    run = Lockstep(two)
    run.journal = MissionJournal(path)
    run.run(40.0)
    run.station = None
    run.run(30.0)  # longer than LOST_RELEASE_S since the last journal write
    station = GroundStation(two)
    resume_station(station, load_journal(path, two), run.now_s)
    run.station = station
    logged = len(run.events)
    run.run(20.0)
    after = run.events[logged:]
    assert not [e for e in after if e["event"] in ("lost_slot_released", "launch")], after
    assert [vm.phase for vm in station.planner.vehicles] == [Phase.COVER, Phase.COVER, Phase.STANDBY]
