"""VoltageModel and fit_voltage_model: the shipped curve, the inverse, slope, errors."""

from __future__ import annotations

from functools import cache, lru_cache
from pathlib import Path

import numpy as np
import pytest

from gcs.battery.model import FitReport, VoltageModel, fit_voltage_model
from gcs.common.errors import BatteryModelError

ROOT = Path(__file__).resolve().parents[2]
CSV = ROOT / "gcs" / "data" / "lipo3s-hover-discharge.csv"


@lru_cache(maxsize=1)
def hover_samples() -> tuple[np.ndarray, np.ndarray]:
    data = np.loadtxt(CSV, delimiter=",", skiprows=1)
    return data[:, 0], data[:, 1]


@cache
def hover_fit(t_max_s: float) -> tuple[VoltageModel, FitReport]:
    t, v = hover_samples()
    keep = t <= t_max_s
    return fit_voltage_model(t[keep], v[keep], degree=9)


def test_fit_of_shipped_curve_on_0_1050_is_accurate_and_monotone() -> None:
    model, report = hover_fit(1050.0)
    assert report.window_s == (0.0, 1050.0)
    assert report.n_samples == 1051
    assert report.degree == 9
    assert report.rmse_v <= 2e-3
    assert report.rmse_v == pytest.approx(0.7e-3, abs=0.2e-3)  # SPEC §5: ~0.7 mV noise-free
    assert report.monotone and model.is_monotone()
    grid = np.linspace(0.0, 1050.0, 20001)
    assert np.all(np.diff(np.asarray(model.voltage_v(grid))) < 0.0)


@pytest.mark.parametrize(
    ("voltage_v", "t_ref_s"),
    [(12.0, 68.0), (11.0, 881.0), (10.5, 990.0), (10.0, 1043.0), (9.9, 1050.0)],
)
def test_spec_reference_figures(voltage_v: float, t_ref_s: float) -> None:
    model, _ = hover_fit(1056.0)  # the shipped default's window (reaches below 9.9 V)
    assert model.time_at_voltage_s(voltage_v, clip=False) == pytest.approx(t_ref_s, abs=2.0)


def test_inverse_round_trip_on_a_grid() -> None:
    model, _ = hover_fit(1056.0)
    t = np.linspace(0.0, 1056.0, 2001)
    t_back = np.asarray(model.time_at_voltage_s(model.voltage_v(t)))
    assert t_back.shape == t.shape
    np.testing.assert_allclose(t_back, t, rtol=0.0, atol=1e-6)
    assert isinstance(model.time_at_voltage_s(11.0), float)


def test_slope_matches_central_difference_of_f() -> None:
    model, _ = hover_fit(1056.0)
    t = np.linspace(5.0, 1050.0, 200)
    h = 1e-3
    fd = (np.asarray(model.voltage_v(t + h)) - np.asarray(model.voltage_v(t - h))) / (2 * h)
    slope = np.asarray(model.slope_v_s(model.voltage_v(t)))
    np.testing.assert_allclose(slope, fd, rtol=1e-6, atol=1e-9)
    assert np.all(slope < 0.0)


def test_runtime_left_is_difference_of_inverse_times() -> None:
    model, _ = hover_fit(1056.0)
    t_empty = model.time_at_voltage_s(9.9)
    v = np.asarray(model.voltage_v(np.array([0.0, 300.0, 1000.0])))
    np.testing.assert_allclose(model.runtime_left_s(v, 9.9), t_empty - np.array([0, 300, 1000]),
                               atol=1e-6)
    assert model.runtime_left_s(9.85, 9.9) < 0.0  # past empty


def test_inverse_outside_range_clamps_or_raises() -> None:
    model, _ = hover_fit(1056.0)
    t0, t1 = model.window_s
    assert model.time_at_voltage_s(13.0) == t0
    assert model.time_at_voltage_s(5.0) == t1
    with pytest.raises(BatteryModelError, match="outside the model's range"):
        model.time_at_voltage_s([11.0, 13.0], clip=False)
    with pytest.raises(BatteryModelError, match="outside the model's range"):
        model.runtime_left_s(11.0, v_empty_v=9.0)
    out = np.asarray(model.time_at_voltage_s([np.nan, 11.0]))
    assert np.isnan(out[0]) and np.isfinite(out[1])


def test_fit_is_shift_invariant_in_time() -> None:
    t, v = hover_samples()
    keep = t <= 1000.0
    base, _ = fit_voltage_model(t[keep], v[keep])
    shifted, report = fit_voltage_model(t[keep] + 5000.0, v[keep])
    assert report.window_s == (5000.0, 6000.0)
    np.testing.assert_allclose(shifted.coefficients, base.coefficients, rtol=1e-8, atol=1e-10)


def test_fit_of_noisy_quantised_samples_stays_close_to_the_curve() -> None:
    t, v = hover_samples()
    keep = t <= 1050.0
    rng = np.random.default_rng(7)
    noisy = np.round((v[keep] + rng.normal(0.0, 0.005, keep.sum())) * 1000.0) / 1000.0
    model, report = fit_voltage_model(t[keep], noisy)
    clean, _ = hover_fit(1050.0)
    assert report.monotone
    assert report.rmse_v == pytest.approx(0.005, rel=0.15)
    grid = np.linspace(0.0, 1050.0, 500)
    assert np.max(np.abs(np.asarray(model.voltage_v(grid)) - clean.voltage_v(grid))) < 0.01


def _ramp(n: int) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0.0, 100.0, n)
    return t, 12.0 - 0.01 * t


@pytest.mark.parametrize(
    ("t_s", "voltage_v", "kwargs", "match"),
    [
        (*_ramp(10), {}, "too few samples"),
        (np.array([0.0, 1.0, np.nan] + list(range(3, 30))), _ramp(30)[1], {}, "t_s: .*non-finite"),
        (_ramp(30)[0], np.r_[_ramp(30)[1][:-1], np.inf], {}, "voltage_v: .*non-finite"),
        (np.r_[0.0, 2.0, 1.0, np.arange(3.0, 30.0)], _ramp(30)[1], {}, "strictly increasing"),
        (_ramp(30)[0], 10.0 + 0.01 * _ramp(30)[0], {}, "does not fall"),
        (_ramp(30)[0], _ramp(29)[1], {}, "equal length"),
        (*_ramp(30), {"degree": 0}, "degree"),
        (*_ramp(30), {"degree": 2.5}, "degree"),
    ],
)
def test_fit_rejects_bad_input(t_s: np.ndarray, voltage_v: np.ndarray, kwargs: dict[str, object],
                               match: str) -> None:
    with pytest.raises(BatteryModelError, match=match):
        fit_voltage_model(t_s, voltage_v, **kwargs)  # type: ignore[arg-type]


def test_non_monotone_fit_is_refused_unless_asked() -> None:
    t = np.linspace(0.0, 100.0, 200)
    v = 12.0 - 0.01 * t + 0.2 * np.exp(-((t - 50.0) / 5.0) ** 2)  # a bump: rises for a while
    with pytest.raises(BatteryModelError, match="not strictly decreasing"):
        fit_voltage_model(t, v)
    model, report = fit_voltage_model(t, v, require_monotone=False)
    assert not report.monotone and not model.is_monotone()


def test_model_validation() -> None:
    with pytest.raises(BatteryModelError, match="window_s"):
        VoltageModel(coefficients=(11.0, -1.0), window_s=(10.0, 10.0))
    with pytest.raises(BatteryModelError, match="coefficients"):
        VoltageModel(coefficients=(11.0,), window_s=(0.0, 1.0))
    with pytest.raises(BatteryModelError, match="finite"):
        VoltageModel(coefficients=(11.0, float("nan")), window_s=(0.0, 1.0))
    assert not VoltageModel(coefficients=(11.0, 1.0), window_s=(0.0, 1.0)).is_monotone()
    line = VoltageModel(coefficients=(11.0, -1.0), window_s=(0.0, 100.0))
    assert line.is_monotone()
    assert line.voltage_v(50.0) == pytest.approx(11.0)
    assert line.slope_v_s(11.0) == pytest.approx(-0.02)  # dF/dt = -1 V per half window


