"""Battery faults on the simulated fleet: a worn pack and a biased voltage sensor (the ground
model notices, the fail-safe fires in time, the vehicle lands with charge left), and telemetry
spikes and dropouts (no false return, no masked one)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from fault_helpers import (
    BatteryTamper,
    Recorded,
    demo_cfg,
    run_recorded,
    short_cfg,
    tamper_fleet,
)

from gcs.battery.files import load_voltage_model, save_voltage_model
from gcs.battery.model import VoltageModel
from gcs.config.schema import MissionConfig
from gcs.lab.harness import VirtualMission
from gcs.station.binding import BIND_WINDOW_S
from gcs.station.ground_station import GroundStation

V_EMPTY_V = 9.9
NOMINAL_CAPACITY = 0.1
"""The simulated pack the ground model below is made for: the hover model compressed in time."""


def _solo(cfg: MissionConfig) -> MissionConfig:
    """Vehicle 1 alone (field_count 1): the battery faults concern one pack, and it runs 3x faster."""
    mission = dataclasses.replace(cfg.mission, field_count=1)
    return dataclasses.replace(cfg, vehicles=cfg.vehicles[:1], mission=mission)


@pytest.fixture(scope="module")
def matched_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shipped hover model F(t) time-scaled to the nominal small pack: F_k(t) = F(t / k)."""
    base = load_voltage_model(demo_cfg().battery_model)  # type: ignore[arg-type]
    t0, t1 = base.window_s
    model = VoltageModel(base.coefficients, (t0 * NOMINAL_CAPACITY, t1 * NOMINAL_CAPACITY))
    return save_voltage_model(model, None, tmp_path_factory.mktemp("model") / "small-pack.yaml")


def _battery_cfg(model: Path, capacity: float, bias_v: float = 0.0) -> MissionConfig:
    # v_s 10.0 V: alpha never sends it home first, so the fail-safe (eq 20) is what brings it back;
    # margin 10 s: the budget is mostly travel, so a wrong travel budget would show.
    cfg = short_cfg(demo_cfg(), capacity={1: capacity}, bias_v={1: bias_v}, v_s_v=10.0)
    ground = load_voltage_model(model)
    cfg = dataclasses.replace(cfg, vehicles=tuple(dataclasses.replace(v, battery_model=model, voltage_model=ground)
                                                  for v in cfg.vehicles),
                              control=dataclasses.replace(cfg.control, margin_s=10.0))
    return _solo(cfg)


def _docked(station: GroundStation, now_s: float) -> bool:
    return station.planner.vehicle(1).cycles_done >= 1


def _one(rec: Recorded, kind: str) -> dict:
    found = rec.kinds(kind, 1)
    assert len(found) == 1, (kind, found)
    return found[0]


@pytest.fixture(scope="module")
def nominal(matched_model: Path) -> Recorded:
    return run_recorded(_battery_cfg(matched_model, NOMINAL_CAPACITY), 300.0, until=_docked)


def test_a_pack_that_matches_the_model_raises_no_disagreement(nominal: Recorded) -> None:
    assert not nominal.kinds("battery_model_disagreement")
    rate = nominal.vm.station.health.model_rate[0]
    assert 0.9 < rate < 1.15
    _one(nominal, "failsafe")
    assert nominal.counters["dockings_succeeded"] == 1
    assert nominal.min_true_air_voltage_v[1] > V_EMPTY_V


def test_a_worn_pack_is_reported_and_the_fail_safe_fires_earlier(matched_model: Path, nominal: Recorded) -> None:
    rec = run_recorded(_battery_cfg(matched_model, 0.75 * NOMINAL_CAPACITY), 300.0, until=_docked)
    disagreement = _one(rec, "battery_model_disagreement")
    assert 1.2 < disagreement["ratio"] < 1.6  # ~1/0.75, a little more while moving
    row = rec.vm.station.status_rows()[0]
    assert row["battery_model_disagreement"] and 1.2 < row["model_rate"] < 1.6
    failsafe = _one(rec, "failsafe")
    assert disagreement["t_s"] < failsafe["t_s"]
    # v_crit grew with the rate: the fail-safe fires at a higher voltage than on a matching pack.
    assert failsafe["v_crit_v"] > _one(nominal, "failsafe")["v_crit_v"] + 0.05
    assert rec.counters["dockings_succeeded"] == 1
    sim = rec.vm.vehicles[1]
    assert rec.min_true_air_voltage_v[1] > V_EMPTY_V and sim.counters.depletions == 0


def test_a_sensor_biased_high_is_bounded_at_rest_and_the_vehicle_lands_with_charge(matched_model: Path) -> None:
    rec = run_recorded(_battery_cfg(matched_model, NOMINAL_CAPACITY, bias_v=0.3), 300.0, until=_docked)
    bias = _one(rec, "voltage_sensor_bias")
    # at rest, from the first samples once its slot is bound (2 heartbeats and positions: ~1 s)
    assert bias["t_s"] <= BIND_WINDOW_S and 0.2 < bias["bias_v"] <= 0.3  # a lower bound: the pack reads above 4.2 V/cell
    assert rec.vm.station.status_rows()[0]["voltage_bias_v"] == pytest.approx(bias["bias_v"])
    failsafe = _one(rec, "failsafe")
    true_at_failsafe_v = failsafe["voltage_v"] + bias["bias_v"] - 0.3
    assert true_at_failsafe_v > V_EMPTY_V + 0.5
    assert rec.counters["dockings_succeeded"] == 1
    assert rec.min_true_air_voltage_v[1] > V_EMPTY_V


# ----------------------------------------------------------------- spikes and dropouts

def _spiky(t_s: float, cells_mv: list[int], state: dict[str, int]) -> list[int]:
    """Every 4th sample a glitch (0 V, a dropped cell, +1 V/cell, a cell at 65.5 V), and every
    20 s a 1 s burst of dead-cell readings."""
    state["n"] = n = state.get("n", 0) + 1
    if int(t_s) % 20 == 10:
        return [0] + cells_mv[1:]
    kind = n % 16
    if kind == 3:
        return [0] * len(cells_mv)
    if kind == 7:
        return cells_mv[:-1]
    if kind == 11:
        return [c + 1000 for c in cells_mv]
    if kind == 15:
        return [65534] + cells_mv[1:]
    return cells_mv


def _run_tampered(cfg: MissionConfig, tampered: bool) -> tuple[Recorded, int]:
    """Run to vehicle 1's docking, its BATTERY_STATUS glitched by ``_spiky`` if ``tampered``;
    returns the run and how many frames were rewritten."""
    wrappers: list[BatteryTamper] = []
    state: dict[str, int] = {}

    def before_tick(vm: VirtualMission, now_s: float) -> None:
        if tampered and not wrappers:
            wrappers.append(tamper_fleet(vm, 1, lambda t, cells: _spiky(t, cells, state)))

    rec = run_recorded(cfg, 300.0, until=_docked, before_tick=before_tick)
    return rec, (wrappers[0].tampered if wrappers else 0)


@pytest.mark.parametrize("scenario", ["alpha-return", "fail-safe"])
def test_spikes_and_dropouts_neither_fake_nor_mask_a_return(scenario: str) -> None:
    cfg = _solo(short_cfg(demo_cfg(), capacity={1: 0.08}, v_s_v=11.5 if scenario == "alpha-return" else 10.0))
    clean, _ = _run_tampered(cfg, tampered=False)
    spiky, tampered = _run_tampered(cfg, tampered=True)
    assert tampered > 30
    record = spiky.vm.station.fleet.records[1]
    assert record.voltage_filter.rejected + record.voltage_filter.invalid >= tampered - 2
    kind = "returning" if scenario == "alpha-return" else "failsafe"
    assert len(spiky.kinds(kind, 1)) == len(clean.kinds(kind, 1)) == 1
    assert spiky.kinds(kind, 1)[0]["t_s"] == pytest.approx(clean.kinds(kind, 1)[0]["t_s"], abs=1.5)
    if scenario == "alpha-return":
        assert spiky.counters["failsafe_activations"] == 0 and not spiky.kinds("covering", 1)
    assert spiky.counters["dockings_succeeded"] == 1
    assert spiky.min_true_air_voltage_v[1] > V_EMPTY_V
