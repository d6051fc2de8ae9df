"""The simulator's LiPo pack (vehicle_sim/physics/battery.py) against the bundled hover curve and SPEC section 5."""

from __future__ import annotations

import csv
import dataclasses
import random
from pathlib import Path
from typing import Any

import pytest

from vehicle_sim.params import BatteryParams
from vehicle_sim.physics import battery as bat

CSV_PATH = Path(__file__).resolve().parents[2] / "gcs" / "data" / "lipo3s-hover-discharge.csv"


def _load_csv() -> tuple[list[float], list[float], list[float]]:
    t, v, soc = [], [], []
    with CSV_PATH.open() as fh:
        for row in csv.DictReader(fh):
            t.append(float(row["t_s"]))
            v.append(float(row["V_pack"]))
            soc.append(float(row["SoC"]))
    return t, v, soc


def _hover(params: BatteryParams, dt_s: float, until_s: float) -> tuple[list[float], list[float], list[float]]:
    """Constant hover power from a fresh pack; samples every whole second."""
    power = params.hover_power_w
    state = bat.fresh_state(params, power)
    ts, vs, socs = [0.0], [state.voltage_v], [1.0]
    per_s = int(round(1.0 / dt_s))
    t = 0.0
    while t < until_s and not state.depleted:
        for _ in range(per_s):
            state = bat.step(state, power, dt_s, params)
        t += 1.0
        ts.append(t)
        vs.append(state.voltage_v)
        socs.append(1.0 - state.used_as / params.capacity_as)
    return ts, vs, socs


def _time_at_voltage_s(ts: list[float], vs: list[float], v_target: float) -> float:
    for i in range(1, len(vs)):
        if vs[i] <= v_target < vs[i - 1]:
            return ts[i - 1] + (ts[i] - ts[i - 1]) * (vs[i - 1] - v_target) / (vs[i - 1] - vs[i])
    raise AssertionError(f"never reached {v_target} V")


@pytest.mark.parametrize("dt_s", [1.0, 0.1])
def test_hover_curve_matches_bundled_csv(dt_s: float) -> None:
    t_ref, v_ref, soc_ref = _load_csv()
    ts, vs, socs = _hover(BatteryParams(), dt_s, t_ref[-1])
    assert len(ts) >= len(t_ref)
    worst_v = max(abs(vs[i] - v_ref[i]) for i in range(len(t_ref)))
    worst_soc = max(abs(socs[i] - soc_ref[i]) for i in range(len(t_ref)))
    assert worst_v < 0.002          # a few mV (measured ~0.06 mV)
    assert worst_soc < 2e-4         # the CSV's SoC is 1 - used/capacity, printed to 4 decimals


def test_hover_reaches_spec_reference_voltages() -> None:
    ts, vs, _ = _hover(BatteryParams(), 0.1, 1100.0)
    assert _time_at_voltage_s(ts, vs, 9.9) == pytest.approx(1050.0, abs=10.0)
    for v, t_ref in [(12.0, 68.0), (11.0, 881.0), (10.5, 990.0), (10.0, 1043.0)]:
        assert _time_at_voltage_s(ts, vs, v) == pytest.approx(t_ref, abs=2.0)


def test_worn_pack_empties_proportionally_sooner() -> None:
    full = _time_at_voltage_s(*_hover(BatteryParams(), 0.1, 1100.0)[:2], 9.9)
    worn = _time_at_voltage_s(*_hover(BatteryParams(capacity_scale=0.75), 0.1, 1100.0)[:2], 9.9)
    assert worn / full == pytest.approx(0.75, abs=0.02)


def test_depletion_latches_and_stops_delivering() -> None:
    params = BatteryParams()
    state = bat.fresh_state(params, params.hover_power_w)
    steps = 0
    while not state.depleted:
        state = bat.step(state, params.hover_power_w, 0.5, params)
        steps += 1
        assert steps < 5000
    assert 1070.0 <= steps * 0.5 <= 1090.0
    assert state.current_a == 0.0
    again = bat.step(state, params.hover_power_w, 10.0, params)
    assert again == state
    assert bat.solve_pack(params.capacity_as, params.hover_power_w, params) is None


def test_power_demand_grows_with_speed_and_climb() -> None:
    p = BatteryParams()
    hover = bat.power_demand_w(0.0, 0.0, True, True, p)
    assert hover == pytest.approx(p.hover_power_w)
    assert bat.power_demand_w(1.0, 0.0, True, True, p) > hover
    assert bat.power_demand_w(3.0, 0.0, True, True, p) > bat.power_demand_w(1.0, 0.0, True, True, p)
    assert bat.power_demand_w(0.0, 1.0, True, True, p) > hover
    assert 0.5 * hover <= bat.power_demand_w(0.0, -1.0, True, True, p) < hover
    assert bat.power_demand_w(0.0, 0.0, False, True, p) == p.armed_idle_power_w
    assert bat.power_demand_w(0.0, 0.0, False, False, p) == p.idle_power_w


def test_higher_power_discharges_faster_and_sags_more() -> None:
    p = BatteryParams()
    a = bat.step(bat.fresh_state(p, 79.0), 79.0, 100.0, p)
    b = bat.step(bat.fresh_state(p, 120.0), 120.0, 100.0, p)
    assert b.used_as > a.used_as
    assert b.voltage_v < a.voltage_v


def test_measurement_quantised_biased_and_seeded() -> None:
    p = BatteryParams(voltage_bias_v=0.3)
    state = bat.fresh_state(p, p.hover_power_w)
    cells = bat.measure_cells_mv(state, p, None)
    assert len(cells) == 3 and all(isinstance(c, int) for c in cells)
    assert sum(cells) == pytest.approx((state.voltage_v + 0.3) * 1000.0, abs=3.0)
    noisy = dataclasses.replace(p, cell_noise_v=0.005)
    a = [bat.measure_cells_mv(state, noisy, random.Random(4)) for _ in range(1)]
    b = [bat.measure_cells_mv(state, noisy, random.Random(4)) for _ in range(1)]
    assert a == b
    spread = {bat.measure_cells_mv(state, noisy, rng)[0] for rng in [random.Random(1)] for _ in range(50)}
    assert len(spread) > 5


def test_step_does_not_mutate_its_input() -> None:
    p = BatteryParams()
    state = bat.fresh_state(p, 79.0)
    before = dataclasses.astuple(state)
    new = bat.step(state, 79.0, 1.0, p)
    assert dataclasses.astuple(state) == before
    assert new.used_as > state.used_as


@pytest.mark.parametrize("kwargs", [{"cells": 0}, {"capacity_scale": 0.0}, {"soc_full": 1.0},
                                    {"cell_noise_v": -1.0}])
def test_invalid_battery_params_rejected(kwargs: dict[str, Any]) -> None:
    with pytest.raises(ValueError):
        BatteryParams(**kwargs)
