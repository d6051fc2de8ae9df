"""Signing in the virtual-time stack (``gcs.simharness``): the mission key reaches the simulated
fleet, a signed mission flies, duplicated datagrams are dropped as replays without harm, and a fleet
holding another key never gets in."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

from gcs.config.files import read_signing_key
from gcs.config.loader import load_config
from gcs.config.schema import MissionConfig, SigningConfig
from gcs.edge.status import summary_line
from gcs.lab.harness import VirtualMission, sim_setups
from gcs.mavlink.codec import MavlinkCodec
from gcs.mavlink.signing import SigningKey, verify_frame
from gcs.mission.types import Phase
from vehicle_sim.faults import Faults
from vehicle_sim.params import SigningParams

CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"


def signed_cfg(tmp_path: Path) -> MissionConfig:
    cfg = load_config(CONFIG_DIR / "demo-3.yaml")
    path = tmp_path / "mission.key"
    path.write_bytes(bytes(range(32)))
    os.chmod(path, 0o600)
    signing = SigningConfig(key_file=path, key=read_signing_key(path))
    return dataclasses.replace(cfg, link=dataclasses.replace(cfg.link, signing=signing))


def next_outbox(vm: VirtualMission) -> list[bytes]:
    """The datagrams of one more control tick."""
    vm.station.tick(vm.now_s + 0.1)
    return [data for data, _ in vm.station.take_outbox()]


def test_unsigned_mission_has_no_signer(tmp_path: Path) -> None:
    vm = VirtualMission(load_config(CONFIG_DIR / "demo-3.yaml"))
    assert vm.station.signing is None and all(v.signer is None for v in vm.vehicles.values())
    assert "signing" not in summary_line(vm.station, 0.0)
    vm.run(2.0)
    out = next_outbox(vm)
    assert out and all(verify_frame(d, SigningKey(bytes(32)))[1] == "unsigned" for d in out)


def test_signed_virtual_mission_reaches_cover_with_nothing_rejected(tmp_path: Path) -> None:
    cfg = signed_cfg(tmp_path)
    vm = VirtualMission(cfg)
    vm.run(60.0, on_tick=lambda st, now_s: st.planner.vehicle(1).phase is Phase.COVER)
    assert vm.station.planner.vehicle(1).phase is Phase.COVER
    station = vm.station
    assert station.signing is not None and station.counters["signing_rejected"] == 0
    assert station.signing.counters["verified"] > 100
    for vehicle in vm.vehicles.values():
        assert vehicle.signer is not None and vehicle.counters.signing_rejected == 0
    out = next_outbox(vm)
    key = cfg.link.signing.key  # type: ignore[union-attr]
    assert any(d[7] == 84 for d in out) and all(verify_frame(d, key) == (True, "ok") for d in out)  # setpoints too
    assert all(len(MavlinkCodec().decode_frames(d)) == 1 for d in out)


def test_duplicated_datagrams_are_dropped_as_replays_and_the_mission_flies(tmp_path: Path) -> None:
    cfg = signed_cfg(tmp_path)
    faults = {v.system_id: Faults(duplicate_prob=0.2) for v in cfg.vehicles}
    vm = VirtualMission(cfg, faults=faults)
    vm.run(60.0, on_tick=lambda st, now_s: st.planner.vehicle(1).phase is Phase.COVER)
    station = vm.station
    assert station.planner.vehicle(1).phase is Phase.COVER
    assert station.counters["signing_replay"] > 10
    assert station.counters["signing_rejected"] == station.counters["signing_replay"]
    assert sum(v.signer.counters["replay"] for v in vm.vehicles.values()) > 0  # type: ignore[union-attr]
    events = [e for e in station.take_events() if e["event"] == "signing_rejected"]
    assert {e["reason"] for e in events} == {"replay"}
    # One event a second at most; each says how many it stands for; the counters are exact.
    assert all(b["t_s"] - a["t_s"] >= 1.0 for a, b in zip(events, events[1:]))
    assert len(events) + sum(e["suppressed"] for e in events) + station.rejections.suppressed.get("signing", 0) \
        == station.counters["signing_rejected"]
    assert station.rejection_counters()["signing"] == station.counters["signing_rejected"]


def test_fleet_with_another_key_never_connects(tmp_path: Path) -> None:
    cfg = signed_cfg(tmp_path)
    other = SigningParams(key=bytes(range(1, 33)))
    setups = [dataclasses.replace(s, params=dataclasses.replace(s.params, signing=other)) for s in sim_setups(cfg)]
    vm = VirtualMission(cfg, setups=setups)
    vm.run(20.0)
    station = vm.station
    assert all(r.heartbeat is None for r in station.fleet.records.values())
    assert all(vm_.phase is Phase.STANDBY for vm_ in station.planner.vehicles)
    assert station.counters["signing_rejected"] == station.counters["signing_bad_signature"] > 100
    for vehicle in vm.vehicles.values():
        assert not vehicle.armed and vehicle.signer is not None and vehicle.signer.counters["bad_signature"] > 0
    assert f"signing_rejected={station.counters['signing_rejected']}" in summary_line(station, vm.now_s)
