"""The whole mission through the MAVLink path on the virtual clock: real bytes, no sockets."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from e2e_helpers import first, phases_of

from gcs.config.schema import MissionConfig
from gcs.lab.harness import VirtualMission
from gcs.mission.planner import LOST_RELEASE_S
from gcs.station.ground_station import GroundStation
from vehicle_sim.faults import Faults


def _run(cfg: MissionConfig, duration_s: float,
         **kwargs: Any) -> tuple[VirtualMission, list[dict[str, Any]], list[dict[str, Any]]]:
    vm = VirtualMission(cfg, **kwargs)
    events: list[dict[str, Any]] = []
    metrics: list[dict[str, Any]] = []

    def sink(station: GroundStation, now_s: float) -> None:
        events.extend(station.take_events())
        metrics.extend(station.take_metrics())

    vm.run(duration_s, sink)
    return vm, events, metrics


@pytest.fixture(scope="module")
def cycle_run(demo_cfg: MissionConfig) -> tuple[VirtualMission, list[dict[str, Any]], list[dict[str, Any]]]:
    return _run(demo_cfg, 260.0)


def test_launch_cover_return_swap_redeploy(cycle_run: Any) -> None:
    vm, events, _ = cycle_run
    seq = [p for _, p in phases_of(events, 1)]
    # Vehicle 1 (smallest pack) flies a whole cycle and is redeployed on a fresh pack.
    expected = ["launch", "transit_in", "cover", "exit", "land", "swap", "standby", "launch"]
    it = iter(seq)
    assert all(p in it for p in expected), seq
    returning = first(events, "returning", 1)
    assert returning is not None and returning["voltage_v"] < 11.2
    docked = first(events, "docking_succeeded", 1)
    assert docked is not None
    sim1 = vm.vehicles[1]
    assert sim1.counters.swaps >= 1
    assert vm.station.planner.counters()["failsafe_activations"] == 0


def test_standby_released_when_a_vehicle_exits_and_coverage_recovers(cycle_run: Any) -> None:
    _, events, metrics = cycle_run
    exit_1 = next(t for t, p in phases_of(events, 1) if p == "exit")
    release = first(events, "release", after_s=exit_1 - 1e-6)
    assert release is not None and release["system_id"] == 3 and release["t_s"] == pytest.approx(exit_1)
    cover_3 = next(t for t, p in phases_of(events, 3) if p == "cover")
    before = max(m["coverage"] for m in metrics if exit_1 - 60 < m["t_s"] < exit_1 - 20)
    dip = min(m["coverage"] for m in metrics if exit_1 <= m["t_s"] <= cover_3)
    after = max(m["coverage"] for m in metrics if cover_3 < m["t_s"] < cover_3 + 30)
    assert dip < before - 0.05  # the return costs coverage...
    assert after > before - 0.02  # ...and the standby vehicle restores it
    assert before > 0.35  # two unit discs cover ~40% of Q at best


def test_px4_offboard_only_after_setpoints_stream(cycle_run: Any) -> None:
    vm, events, _ = cycle_run
    actions = [e for e in events if e["event"] == "action" and e.get("system_id") == 3]
    # AUTO.LOITER (set_mode), arm, AUTO.TAKEOFF, then OFFBOARD (set_mode)
    assert [a["action"] for a in actions][:4] == ["set_mode", "arm", "takeoff", "set_mode"]
    mode_action = actions[3]
    assert vm.station.first_setpoint_s[3] < mode_action["t_s"]
    assert not [e for e in events if e["event"] == "command_failed" and e.get("system_id") == 3]
    assert vm.vehicles[3].mode_name == "OFFBOARD" or any(p == "cover" for _, p in phases_of(events, 3))


def test_setpoints_are_bounded_and_never_lapse(cycle_run: Any) -> None:
    vm, _, _ = cycle_run
    station = vm.station
    assert 0.1 < station.max_setpoint_speed_m_s <= max(v.speed_limit_m_s for v in station.cfg.vehicles) + 1e-9
    assert station.counters["setpoints"] > 1000
    assert station.min_air_voltage_v > station.cfg.control.v_empty_v


def test_a_silent_vehicle_leaves_the_partition_and_the_rest_keep_flying(demo_cfg: MissionConfig) -> None:
    vm, events, metrics = _run(demo_cfg, 80.0, faults={2: Faults(silent_after_s=45.0)})
    lost = first(events, "link_lost", 2)
    assert lost is not None and 45.0 < lost["t_s"] <= 45.0 + demo_cfg.link.heartbeat_timeout_s + 0.2
    station = vm.station
    step = station.last_step
    # After LOST_RELEASE_S the standby vehicle 3 takes the lost vehicle's slot (gcs.mission).
    released = first(events, "lost_slot_released", 2)
    assert released is not None and released["t_s"] == pytest.approx(lost["t_s"] + LOST_RELEASE_S, abs=0.2)
    assert step is not None and list(step.generator_indices) == [0, 2]  # vehicle 2 is not a generator
    v1 = [m["vehicles"][0] for m in metrics if m["t_s"] > lost["t_s"] + 1]
    assert all(row["phase"] == "cover" and row["alive"] for row in v1)
    # Until then vehicle 1 owns all of Q: it heads for Q's centroid.
    centroid = np.array(station.region.centroid_ned_m)
    alone = [row for m, row in zip([m for m in metrics if m["t_s"] > lost["t_s"] + 1], v1) if m["t_s"] < released["t_s"]]
    pos = np.array([alone[-1]["north_m"], alone[-1]["east_m"]])
    assert np.linalg.norm(pos - centroid) < 0.3
    assert math.isfinite(metrics[-1]["coverage"]) and metrics[-1]["coverage"] > 0.15


def test_invariants_hold_in_a_normal_run(cycle_run: Any) -> None:
    vm, events, metrics = cycle_run
    station = vm.station
    assert station.invariants.summary()["total"] == 0
    assert not [e for e in events if e["event"] == "invariant_violation"]
    assert all(m["violations"] == 0 for m in metrics)
    # The monitor did see every vehicle's setpoint stream (each flew in this run).
    assert np.all(np.isfinite(station.invariants.last_setpoint_s))
