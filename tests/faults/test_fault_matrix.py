"""The fault matrix: the whole mission on the simulated fleet in virtual time, each fault asserted
by its outcome (dockings, fail-safe, the simulator's true pack voltage, the partition)."""

from __future__ import annotations

import dataclasses

import pytest
from fault_helpers import (
    Recorded,
    demo_cfg,
    run_recorded,
    short_cfg,
    shutdown_after_dockings,
)

from gcs.config.schema import MissionConfig
from gcs.lab.harness import VirtualMission
from gcs.mavlink.autopilots import AutopilotKind
from gcs.mavlink.profiles import profile_for
from gcs.mission.planner import LOST_RELEASE_S
from gcs.station.ground_station import GroundStation
from vehicle_sim.faults import Faults

V_EMPTY_V = 9.9


@pytest.fixture(scope="module")
def cfg() -> MissionConfig:
    return short_cfg(demo_cfg())


@pytest.fixture(scope="module")
def long_packs() -> MissionConfig:
    """Packs that outlast the run: nobody returns while a link fault plays out."""
    return short_cfg(demo_cfg(), capacity={1: 0.3, 2: 0.3, 3: 0.3})


def _phases(rec: Recorded, system_id: int) -> list[tuple[float, str]]:
    return [(e["t_s"], e["to"]) for e in rec.kinds("phase", system_id)]


LINK_FAULTS = {
    "loss-10pct": Faults(loss_prob=0.10),
    "loss-30pct": Faults(loss_prob=0.30),
    "delay-200ms-jitter-100ms": Faults(delay_s=0.2, jitter_s=0.1),
    "duplicate-20pct-reorder-20pct": Faults(duplicate_prob=0.2, reorder_prob=0.2, reorder_window_s=0.3),
}


@pytest.mark.parametrize("name", list(LINK_FAULTS))
def test_link_faults_on_every_link_the_mission_still_docks_everyone(cfg: MissionConfig, name: str) -> None:
    faults = LINK_FAULTS[name]
    # The autopilot failsafes are set up over the faulty link too; at 30 % loss five GCS heartbeats
    # (1 Hz) in a row are lost now and then, so the vehicles' GCS-loss timeout is a lossy link's
    fs = cfg.autopilot_failsafes
    cfg = dataclasses.replace(cfg, autopilot_failsafes=dataclasses.replace(
        fs, gcs_loss=dataclasses.replace(fs.gcs_loss, timeout_s=20.0)))
    rec = run_recorded(cfg, 300.0, faults={v.system_id: faults for v in cfg.vehicles},
                       until=shutdown_after_dockings(1, covering=3))
    c = rec.counters
    assert rec.vm.station.finished, (name, c)
    # both initial launches and the standby vehicle's release; at 30 % loss a takeoff refused on the
    # ground (its arm lost) aborts that launch once and the vehicle is launched again
    assert c["launches"] == 3 or (name == "loss-30pct" and c["launches"] == 4), c
    assert c["dockings_attempted"] == c["dockings_succeeded"] == 3, c
    assert c["failsafe_activations"] == 0
    assert min(rec.min_true_air_voltage_v.values()) > V_EMPTY_V + 0.3, rec.min_true_air_voltage_v
    assert max(m["coverage"] for m in rec.metrics) > 0.35
    for sid in (1, 2, 3):
        assert "cover" in [p for _, p in _phases(rec, sid)]
    channel = rec.vm.fleet.counters()[1]
    if faults.loss_prob:
        assert channel["downlink"]["dropped"] > 0 and channel["uplink"]["dropped"] > 0
    if faults.duplicate_prob:
        assert channel["downlink"]["duplicated"] > 0 and channel["downlink"]["reordered"] > 0


def test_a_10_s_telemetry_blackout_marks_the_vehicle_lost_and_it_resumes(long_packs: MissionConfig) -> None:
    cfg = long_packs
    rec = run_recorded(cfg, 70.0, faults={2: Faults(blackout_windows_s=((40.0, 50.0),))})
    lost = rec.kinds("link_lost", 2)
    back = rec.kinds("link_back", 2)
    assert len(lost) == 1 and 40.0 < lost[0]["t_s"] <= 40.0 + cfg.link.heartbeat_timeout_s + 0.2
    assert len(back) == 1 and 50.0 <= back[0]["t_s"] <= 51.5
    phases = [p for t, p in _phases(rec, 2) if t >= lost[0]["t_s"]]
    assert phases[:2] == ["lost", "cover"], phases  # resumed covering, mode re-asserted
    assert not rec.kinds("lost_slot_released")  # shorter than LOST_RELEASE_S: it keeps its slot
    # While it was lost it left the partition; vehicle 1 kept covering throughout.
    during = [m for m in rec.metrics if lost[0]["t_s"] + 0.5 < m["t_s"] < back[0]["t_s"]]
    assert during and all(not m["vehicles"][1]["alive"] for m in during)
    assert all(m["vehicles"][0]["phase"] == "cover" for m in rec.metrics if m["t_s"] > 20.0)
    assert rec.vm.station.last_step is not None and list(rec.vm.station.last_step.generator_indices) == [0, 1]
    assert rec.vm.vehicles[2].mode_name == "GUIDED"


def test_a_vehicle_silent_for_good_hands_its_slot_to_the_standby_vehicle(long_packs: MissionConfig) -> None:
    cfg = long_packs
    rec = run_recorded(cfg, 85.0, faults={2: Faults(silent_after_s=40.0)})
    lost = rec.kinds("link_lost", 2)
    assert len(lost) == 1 and not rec.kinds("link_back", 2)
    released = rec.kinds("lost_slot_released", 2)
    assert len(released) == 1 and released[0]["t_s"] == pytest.approx(lost[0]["t_s"] + LOST_RELEASE_S, abs=0.2)
    launch_3 = [t for t, p in _phases(rec, 3) if p == "launch"]
    assert launch_3 and launch_3[0] == pytest.approx(released[0]["t_s"], abs=0.2)
    assert "cover" in [p for _, p in _phases(rec, 3)]
    assert all(m["vehicles"][0]["phase"] == "cover" for m in rec.metrics if m["t_s"] > 20.0)
    step = rec.vm.station.last_step
    assert step is not None and list(step.generator_indices) == [0, 2]
    assert rec.metrics[-1]["coverage"] > 0.3
    assert rec.vm.station.planner.vehicle(2).phase.value == "lost"  # its record stays, slot given up


@pytest.mark.parametrize("autopilot", [AutopilotKind.ARDUCOPTER, AutopilotKind.PX4])
def test_a_reboot_in_the_air_renews_streams_reasserts_the_mode_and_keeps_the_mission(
        long_packs: MissionConfig, autopilot: AutopilotKind) -> None:
    vehicles = tuple(dataclasses.replace(v, autopilot=autopilot) if v.system_id == 1 else v for v in long_packs.vehicles)
    cfg = dataclasses.replace(long_packs, vehicles=vehicles)
    reboot_s = 30.0
    seen: dict[str, object] = {}

    def before_tick(vm: VirtualMission, now_s: float) -> None:
        sim = vm.vehicles[1]
        if "mode" not in seen and now_s >= reboot_s:
            seen["mode_before"] = sim.mode_name
            sim.reboot(now_s)
            seen["mode"] = sim.mode_name
            seen["rates"] = dict(sim.stream_rates_hz())

    rec = run_recorded(cfg, 50.0, before_tick=before_tick)
    sim = rec.vm.vehicles[1]
    guided = profile_for(autopilot).guided_mode
    assert seen["mode_before"] == guided and seen["mode"] != guided  # the reboot dropped it to a hold mode
    assert rec.kinds("link_reboot", 1) and rec.kinds("mode_reasserted", 1)
    assert sim.mode_name == guided and sim.armed and not sim.landed
    # Stream requests renewed: the telemetry rates are the station's again, not the boot defaults.
    rate = cfg.link.telemetry_rate_hz
    assert sim.stream_rates_hz().get(33) == pytest.approx(rate) and seen["rates"] != sim.stream_rates_hz()
    record = rec.vm.station.fleet.records[1]
    assert record.position_rx_s is not None and rec.vm.now_s - record.position_rx_s < 0.5
    # Mission state kept: vehicle 1 never left COVER, and it moves under the law again.
    t_cover = next(t for t, p in _phases(rec, 1) if p == "cover")
    assert t_cover < reboot_s and [p for t, p in _phases(rec, 1) if t > t_cover] == []
    assert rec.vm.station.planner.vehicle(1).phase.value == "cover"
    assert not rec.kinds("command_failed", 1)
    assert max(abs(v) for v in sim.state.vel_ned_m_s[:2]) < 1.5


def test_link_counters_reach_the_status_line(cfg: MissionConfig) -> None:
    from gcs.edge.status import summary_line

    station = GroundStation(cfg)
    station.handle_bytes(b"\xfd\x09garbage-not-a-frame", ("x", 1), 0.0)
    assert "dropped=" in summary_line(station, 0.0) and not summary_line(station, 0.0).endswith("dropped=0")
