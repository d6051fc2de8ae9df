"""travel_time_s (bounded docking law, eq 23) and the critical voltage (eq 24)."""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gcs.battery.budget import (
    critical_voltage_v,
    travel_time_s,
    vehicle_critical_voltage_v,
)
from gcs.battery.model import VoltageModel, fit_voltage_model
from gcs.common.errors import BatteryModelError

CSV = Path(__file__).resolve().parents[2] / "gcs" / "data" / "lipo3s-hover-discharge.csv"
# SPEC §6 default region 3:2 (north x east) with one vehicle's access point and base (DESIGN).
REGION_N_M, REGION_E_M = 3.236, 4.854
ACCESS_NED_M = np.array([0.0, 0.8])
BASE_NED_M = np.array([-1.0, 0.8])


@lru_cache(maxsize=1)
def model() -> VoltageModel:
    data = np.loadtxt(CSV, delimiter=",", skiprows=1)
    keep = data[:, 1] >= 9.8
    return fit_voltage_model(data[keep, 0], data[keep, 1])[0]


def simulate_bounded_law(distance_m: float, kappa: float, v_max: float, tol_m: float) -> float:
    """Integrate x' = sat((kappa/2)(goal - x), v_max) in 2-D until |x - goal| = tol."""
    goal = np.array([1.0, -2.0])
    direction = np.array([0.6, 0.8])
    x0 = goal + distance_m * direction

    def rhs(_t: float, x: np.ndarray) -> np.ndarray:
        u = 0.5 * kappa * (goal - x)
        speed = float(np.linalg.norm(u))
        return u if speed <= v_max else u * (v_max / speed)

    def arrived(_t: float, x: np.ndarray) -> float:
        return float(np.linalg.norm(x - goal)) - tol_m

    arrived.terminal = True  # type: ignore[attr-defined]
    sol = solve_ivp(rhs, (0.0, 1e4), x0, events=arrived, rtol=1e-10, atol=1e-12, max_step=0.05)
    assert sol.t_events[0].size == 1
    return float(sol.t_events[0][0])


@pytest.mark.parametrize(
    ("distance_m", "kappa", "v_max", "tol_m"),
    [
        (5.0, 1.0, 1.0, 0.1),   # saturated leg, then exponential
        (1.5, 1.0, 1.0, 0.1),   # never saturated (d < d_sat = 2 m)
        (20.0, 2.0, 0.5, 0.05),
        (3.0, 1.0, 0.5, 2.5),   # tolerance beyond d_sat: constant speed all the way
    ],
)
def test_travel_time_matches_numerical_integration(distance_m: float, kappa: float,
                                                   v_max: float, tol_m: float) -> None:
    expected = simulate_bounded_law(distance_m, kappa, v_max, tol_m)
    assert travel_time_s(distance_m, kappa, v_max, tol_m) == pytest.approx(expected, rel=5e-3)


def test_travel_time_without_limit_is_eq_23() -> None:
    d = np.array([0.5, 2.0, 7.0])
    expected = (2.0 / 1.5) * np.log(d / 0.1)
    np.testing.assert_allclose(travel_time_s(d, 1.5, math.inf, 0.1), expected, rtol=1e-12)
    # A limit the law never reaches changes nothing.
    np.testing.assert_allclose(travel_time_s(d, 1.5, 100.0, 0.1), expected, rtol=1e-12)
    # A binding limit only adds time.
    assert np.all(np.asarray(travel_time_s(d, 1.5, 0.5, 0.1)) >= expected - 1e-12)


def test_travel_time_inside_tolerance_is_zero_and_broadcasts() -> None:
    t = np.asarray(travel_time_s([0.0, 0.1, 0.05, 1.0], 1.0, [1.0, 1.0, 1.0, math.inf], 0.1))
    assert t.shape == (4,)
    np.testing.assert_array_equal(t[:3], 0.0)
    assert t[3] == pytest.approx(2.0 * math.log(10.0))
    assert isinstance(travel_time_s(1.0, 1.0, 1.0, 0.1), float)
    assert math.isnan(float(np.asarray(travel_time_s([np.nan], 1.0, 1.0, 0.1))[0]))
    grid = np.linspace(0.0, 30.0, 301)
    assert np.all(np.diff(np.asarray(travel_time_s(grid, 1.0, 1.0, 0.1))) >= 0.0)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((-1.0, 1.0, 1.0, 0.1), "distance_m"),
        ((1.0, 0.0, 1.0, 0.1), "kappa"),
        ((1.0, 1.0, 0.0, 0.1), "speed_limit_m_s"),
        ((1.0, 1.0, 1.0, 0.0), "tolerance_m"),
        (("far", 1.0, 1.0, 0.1), "distance_m"),
    ],
)
def test_travel_time_rejects_bad_arguments(args: tuple[object, ...], match: str) -> None:
    with pytest.raises(BatteryModelError, match=match):
        travel_time_s(*args)  # type: ignore[arg-type]


def test_critical_voltage_is_f_of_budgeted_time() -> None:
    m = model()
    assert critical_voltage_v(m, 9.9, 0.0, 0.0, 0.0) == pytest.approx(9.9, abs=1e-9)
    t_empty = m.time_at_voltage_s(9.9)
    v = np.asarray(critical_voltage_v(m, 9.9, np.array([5.0, 40.0]), 4.6, 30.0))
    np.testing.assert_allclose(m.time_at_voltage_s(v), t_empty - np.array([39.6, 74.6]), atol=1e-6)
    # A budget longer than the whole model: return now (F(t0)).
    assert critical_voltage_v(m, 9.9, 2000.0, 0.0, 0.0) == pytest.approx(m.v_full_v)
    assert critical_voltage_v(m, 9.9, math.inf, 0.0, 0.0) == pytest.approx(m.v_full_v)
    with pytest.raises(BatteryModelError, match="margin_s"):
        critical_voltage_v(m, 9.9, 1.0, 1.0, -1.0)
    with pytest.raises(BatteryModelError, match="outside the model's range"):
        critical_voltage_v(m, 5.0, 1.0, 1.0, 1.0)


def test_vehicle_critical_voltage_falls_as_the_vehicle_nears_its_access_point() -> None:
    # From the far corner of Q straight to x_E.
    far = np.array([REGION_N_M, REGION_E_M])
    s = np.linspace(0.0, 1.0, 60)
    path = far + s[:, None] * (ACCESS_NED_M - far)
    n = path.shape[0]
    v_crit = vehicle_critical_voltage_v(
        model(), 9.9, path, np.tile(ACCESS_NED_M, (n, 1)), np.tile(BASE_NED_M, (n, 1)),
        kappa=1.0, speed_limit_m_s=1.0, tolerance_m=0.1, margin_s=30.0,
    )
    assert v_crit.shape == (n,)
    outside_tol = np.linalg.norm(path - ACCESS_NED_M, axis=1) > 0.1
    assert np.all(np.diff(v_crit[outside_tol]) < 0.0)  # strictly, while outside the tolerance
    assert np.all(np.diff(v_crit) <= 0.0)
    assert v_crit[-1] == pytest.approx(v_crit[outside_tol][-1], abs=0.02)


def test_vehicle_critical_voltage_is_below_v_s_in_the_papers_geometry() -> None:
    north, east = np.meshgrid(np.linspace(0, REGION_N_M, 15), np.linspace(0, REGION_E_M, 20))
    pos = np.column_stack([north.ravel(), east.ravel()])
    n = pos.shape[0]
    v_crit = vehicle_critical_voltage_v(
        model(), 9.9, pos, np.tile(ACCESS_NED_M, (n, 1)), np.tile(BASE_NED_M, (n, 1)),
        kappa=1.0, speed_limit_m_s=np.full(n, 1.0), tolerance_m=0.1, margin_s=30.0,
    )
    assert np.all(v_crit < 11.0)  # v_s = 11 V (SPEC §6)
    assert np.all(v_crit > 9.9)


def test_vehicle_critical_voltage_checks_shapes() -> None:
    with pytest.raises(BatteryModelError, match=r"\(N, 2\)"):
        vehicle_critical_voltage_v(model(), 9.9, np.zeros((3, 2)), np.zeros((2, 2)),
                                   np.zeros((3, 2)), 1.0, 1.0, 0.1, 30.0)
