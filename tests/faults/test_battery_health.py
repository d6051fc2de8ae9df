"""BatteryHealth (pure): the model rate on synthetic discharges, the scaled v_crit against eq 24,
the disagreement events and the sensor-bias bound."""

from __future__ import annotations

import numpy as np
import pytest
from fault_helpers import demo_cfg

from gcs.battery.budget import critical_voltage_v, travel_time_s
from gcs.battery.files import load_voltage_model
from gcs.battery.health import BatteryHealth, TravelBudget

MODEL = load_voltage_model(demo_cfg().battery_model)  # type: ignore[arg-type]
V_EMPTY_V = 9.9
ACCESS = np.array([[0.0, 0.0], [3.0, 0.0]])
BASE = np.array([[-1.0, 0.0], [4.0, 0.0]])
BUDGET = TravelBudget(ACCESS, BASE, 1.0, np.array([1.0, 1.0]), 0.1, np.array([6.0, 6.0]))


def _health() -> BatteryHealth:
    return BatteryHealth([1, 2], [MODEL, MODEL], V_EMPTY_V, BUDGET)


def _fly(health: BatteryHealth, rates: tuple[float, float], t_end_s: float = 60.0, t_model0_s: float = 300.0) -> None:
    """Feed the discharge F(t0 + rate * t) at 2 Hz of vehicle time."""
    for t in np.arange(0.0, t_end_s, 0.5):
        volts = np.array([MODEL.voltage_v(t_model0_s + r * t) for r in rates])
        health.update(np.array([t, t]), volts, np.array([True, True]), float(t))


@pytest.mark.parametrize("rates", [(1.0, 1.33), (0.8, 2.5), (1.1, 5.0)])
def test_the_model_rate_is_the_measured_over_the_model_slope(rates: tuple[float, float]) -> None:
    health = _health()
    _fly(health, rates)
    assert health.model_rate == pytest.approx(np.array(rates), rel=0.01)
    events = health.take_events()
    flagged = {e["system_id"] for e in events if e["event"] == "battery_model_disagreement"}
    assert flagged == {i + 1 for i, r in enumerate(rates) if r > health.params.disagreement_ratio}
    assert health.take_events() == []  # once per crossing


def test_scaled_v_crit_is_eq_24_with_the_budget_times_the_rate() -> None:
    health = _health()
    _fly(health, (1.0, 2.0))
    pos = np.array([[1.5, 0.5], [1.0, 0.0]])
    out = health.critical_voltages_v(pos, 30.0)
    t_b = travel_time_s(1.0, 1.0, 1.0, 0.1)
    for i, rate in enumerate(health.model_rate.tolist()):
        t_e = travel_time_s(np.linalg.norm(pos[i] - ACCESS[i]), 1.0, 1.0, 0.1)
        eq_24 = critical_voltage_v(MODEL, V_EMPTY_V, t_e, t_b, 30.0)
        scaled = critical_voltage_v(MODEL, V_EMPTY_V, rate * (t_e + t_b + 6.0), 0.0, 30.0)
        assert out[i] == pytest.approx(scaled if rate > 1.0 else eq_24, abs=1e-9)
        if rate > 1.5:
            assert out[i] > eq_24
    assert health.model_rate[1] > 1.5


def test_ground_time_resets_the_samples_and_a_swap_keeps_the_rate() -> None:
    health = _health()
    _fly(health, (1.5, 1.5))
    health.update(np.array([100.0, 100.0]), np.array([12.5, 12.5]), np.array([False, False]), 100.0)
    assert health.model_rate == pytest.approx(np.array([1.5, 1.5]), rel=0.01)  # kept for the next sortie


def test_a_pack_reading_above_4_2_v_per_cell_at_rest_bounds_the_bias() -> None:
    health = _health()
    health.observe_rest(0, 12.9, 3, 0.0)
    health.observe_rest(1, 12.55, 3, 0.0)
    assert health.bias_v[0] == pytest.approx(0.27, abs=1e-9) and health.bias_v[1] == 0.0
    assert health.correct(np.array([11.0, 11.0])) == pytest.approx(np.array([10.73, 11.0]))
    events = health.take_events()
    assert [e["event"] for e in events] == ["voltage_sensor_bias"] and events[0]["system_id"] == 1
    health.observe_rest(0, 12.905, 3, 1.0)  # not a new bound
    assert health.take_events() == []
