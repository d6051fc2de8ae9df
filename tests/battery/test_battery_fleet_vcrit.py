"""The control tick's v_crit (``BatteryHealth.critical_voltages_v``), bit for bit: against eq 24
(``vehicle_critical_voltage_v``) where no model rate above 1 is measured, against eq 24 with the
budget rate (t_E + t_B + t_land) where one is; and its plain-float path against its array path
(the array path for more than ``SCALAR_FLEET_MAX`` vehicles and with the fast paths off)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from gcs.battery import model as battery_mod
from gcs.battery.budget import TravelBudget, critical_voltage_v, travel_time_s, vehicle_critical_voltage_v
from gcs.battery.files import load_voltage_model
from gcs.battery.health import BatteryHealth
from gcs.battery.model import VoltageModel
from gcs.common import fastpaths
from gcs.common.errors import BatteryModelError

MODEL = Path(__file__).resolve().parents[2] / "config" / "battery" / "lipo3s-hover.yaml"
V_EMPTY_V, KAPPA, TOL_M, MARGIN_S = 9.9, 1.0, 0.1, 30.0
RATES = (math.nan, 0.8, 1.0, math.nextafter(1.0, 2.0), 1.4, 3.0, 20.0)
"""Not measured, below, at and just above 1, and well above (up to the health's max_ratio)."""


def _models() -> list[VoltageModel]:
    """Two models (two groups in the array path): the shipped one and a pack 0.05 V lower."""
    shipped = load_voltage_model(MODEL)
    lower = VoltageModel((shipped.coefficients[0] - 0.05, *shipped.coefficients[1:]), shipped.window_s)
    return [shipped, lower]


def _fleet(n: int, models: list[VoltageModel], rng: np.random.Generator) -> tuple[BatteryHealth, TravelBudget]:
    access = rng.uniform(-5.0, 105.0, (n, 2))
    base = access + rng.normal(0.0, 2.0, (n, 2))
    base[0] = access[0]  # a zero-length leg
    speed = rng.uniform(0.5, 5.0, n)
    if n > 1:
        speed[-1] = np.inf  # no limit: pure eq 23
    budget = TravelBudget(access, base, KAPPA, speed, TOL_M, rng.uniform(2.0, 8.0, n))
    health = BatteryHealth(list(range(1, n + 1)), [models[i % 2] for i in range(n)], V_EMPTY_V, budget)
    health.model_rate[:] = [RATES[i % len(RATES)] for i in range(n)]
    return health, budget


def _reference(health: BatteryHealth, budget: TravelBudget, pos: np.ndarray) -> np.ndarray:
    """Each vehicle on its own through the array references."""
    out = []
    for i, rate in enumerate(health.model_rate.tolist()):
        model, one = health.models[i], slice(i, i + 1)
        if math.isfinite(rate) and rate > 1.0:
            d_m = np.linalg.norm(pos[one] - budget.access_ned_m[one], axis=1)  # as (N, 2) rows are
            t_e = float(np.asarray(travel_time_s(d_m, KAPPA, budget.speed_limit_m_s[one], TOL_M))[0])
            spent = rate * (t_e + (float(budget.leg_s[i]) + float(budget.landing_s[i])))
            out.append(float(critical_voltage_v(model, V_EMPTY_V, spent, 0.0, MARGIN_S)))
        else:
            out.append(float(vehicle_critical_voltage_v(model, V_EMPTY_V, pos[one], budget.access_ned_m[one],
                                                        budget.base_ned_m[one], KAPPA, budget.speed_limit_m_s[one],
                                                        TOL_M, MARGIN_S)[0]))
    return np.array(out)


def _positions(budget: TravelBudget, k: int, rng: np.random.Generator) -> np.ndarray:
    n = len(budget.access_ned_m)
    pos = rng.uniform(-20.0, 120.0, (n, 2)) * (100.0 if k % 10 == 0 else 1.0)  # sometimes far: F(t0)
    if k % 3 == 1:
        pos[k % n] = budget.access_ned_m[k % n]  # at x_E
    return pos


@pytest.mark.parametrize("n", [1, 7, 100])
def test_equals_eq_24_and_the_scaled_budget_and_both_paths_agree(n: int, monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(n)
    fast_models = _models()
    health, budget = _fleet(n, fast_models, rng)
    monkeypatch.setattr(fastpaths, "ENABLED", False)
    slow_models = _models()
    monkeypatch.undo()
    slow, _ = _fleet(n, slow_models, np.random.default_rng(n))
    assert health._scalar_ok is (n <= battery_mod.SCALAR_FLEET_MAX) and not slow._scalar_ok
    saturated = 0
    for k in range(30):
        pos = _positions(budget, k, rng)
        got = health.critical_voltages_v(pos, MARGIN_S)
        assert got.shape == (n,) and np.array_equal(got, _reference(health, budget, pos))
        assert np.array_equal(slow.critical_voltages_v(pos, MARGIN_S), got)
        saturated += int(np.sum(got == np.array([m.v_full_v for m in health.models])))
    assert saturated > 0  # some budgets were longer than the model: return at once


def test_the_scaled_budget_adds_the_landing_and_never_lowers_v_crit() -> None:
    rng = np.random.default_rng(3)
    health, budget = _fleet(len(RATES), _models(), rng)
    pos = budget.access_ned_m + 3.0
    scaled = health.critical_voltages_v(pos, MARGIN_S)
    health.model_rate[:] = np.nan
    eq_24 = health.critical_voltages_v(pos, MARGIN_S)
    above = np.array([math.isfinite(r) and r > 1.0 for r in RATES])
    assert np.array_equal(scaled[~above], eq_24[~above])
    assert np.all(scaled[above] > eq_24[above])  # even at 1 + ulp: the landing joins the budget


@pytest.mark.parametrize("n", [3, 100])
def test_non_finite_positions_give_nan_or_raise_like_the_reference(n: int) -> None:
    health, budget = _fleet(n, _models(), np.random.default_rng(5))
    pos = budget.access_ned_m + 1.0
    pos[1, 0] = np.nan
    got = health.critical_voltages_v(pos, MARGIN_S)
    assert np.isnan(got[1]) and np.isfinite(np.delete(got, 1)).all()
    assert np.array_equal(np.delete(got, 1), np.delete(_reference(health, budget, pos), 1))
    pos[1, 0] = np.inf
    with pytest.raises(BatteryModelError, match="distance_m"):
        health.critical_voltages_v(pos, MARGIN_S)
    with pytest.raises(BatteryModelError, match="pos_ned_m"):
        health.critical_voltages_v(np.zeros((n + 1, 2)), MARGIN_S)
    with pytest.raises(BatteryModelError, match="margin_s"):
        health.critical_voltages_v(budget.access_ned_m, -1.0)


def test_a_budget_of_another_fleet_is_refused() -> None:
    model = load_voltage_model(MODEL)
    budget = TravelBudget(np.zeros((2, 2)), np.ones((2, 2)), KAPPA, np.ones(2), TOL_M, np.ones(2))
    with pytest.raises(BatteryModelError, match="budget"):
        BatteryHealth([1, 2, 3], [model] * 3, V_EMPTY_V, budget)
