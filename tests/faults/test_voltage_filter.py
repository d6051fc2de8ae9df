"""VoltageFilter (pure): spikes, 0 V, NaN and dropped cells are rejected; real steps persist through."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.battery.voltage_filter import VoltageFilter, VoltageFilterParams
from gcs.common.errors import BatteryModelError

RATE_HZ = 2.0


def _ramp(t_s: np.ndarray, v0: float = 12.0, slope_v_s: float = -0.01) -> np.ndarray:
    return v0 + slope_v_s * t_s


def _run(samples: list[tuple[float, float | None]]) -> list[float]:
    f = VoltageFilter()
    return [f.update(t, v) for t, v in samples]


@pytest.mark.parametrize("bad", [0.0, math.nan, -1.0, 1e6, None, 30.0, 3.0, 12.0 * 2 / 3])
def test_a_lone_bad_sample_does_not_move_the_output(bad: float | None) -> None:
    t = np.arange(0.0, 20.0, 1.0 / RATE_HZ)
    v = _ramp(t)
    f = VoltageFilter()
    out = []
    for i, (ti, vi) in enumerate(zip(t, v)):
        out.append(f.update(float(ti), bad if i == 20 else float(vi)))
    assert np.max(np.abs(np.array(out[21:]) - v[21:])) < 0.02


def test_a_burst_shorter_than_persist_is_rejected_and_counted() -> None:
    f = VoltageFilter()
    t = np.arange(0.0, 30.0, 1.0 / RATE_HZ)
    out = [f.update(float(ti), 7.5 if 10.0 <= ti < 11.5 else 11.5) for ti in t]  # 3 samples of a dead cell
    assert min(out) > 11.4
    assert f.rejected == 3 and f.steps == 0


def test_a_persistent_drop_is_a_real_sag_and_is_accepted() -> None:
    params = VoltageFilterParams()
    f = VoltageFilter(params)
    t = np.arange(0.0, 30.0, 1.0 / RATE_HZ)
    out = np.array([f.update(float(ti), 9.0 if ti >= 10.0 else 11.5) for ti in t])
    accepted_at = t[np.argmax(out < 10.0)]
    assert 10.0 + params.persist_s - 1e-9 <= accepted_at <= 10.0 + params.persist_s + 1.0 / RATE_HZ + 1e-9
    assert out[-1] == pytest.approx(9.0) and f.steps == 1


def test_a_battery_swap_is_accepted_after_persist() -> None:
    f = VoltageFilter()
    out = [f.update(i * 0.5, 10.4 if i < 20 else 12.6) for i in range(40)]
    assert out[-1] == pytest.approx(12.6) and out[20] == pytest.approx(10.4)


def test_a_steep_real_ramp_is_tracked_with_bounded_lag() -> None:
    t = np.arange(0.0, 60.0, 1.0 / RATE_HZ)
    v = _ramp(t, 11.0, -0.05)  # a small pack near its knee
    rng = np.random.default_rng(1)
    noisy = v + rng.normal(0.0, 0.01, t.size)
    out = np.array(_run([(float(a), float(b)) for a, b in zip(t, noisy)]))
    lag_v = out[10:] - v[10:]
    assert np.all(lag_v < 0.08) and np.all(lag_v > -0.03)


def test_scattered_garbage_never_becomes_a_step() -> None:
    rng = np.random.default_rng(2)
    f = VoltageFilter()
    for i in range(400):
        t = i * 0.5
        garbage = rng.random() < 0.3
        f.update(t, float(rng.uniform(0.0, 30.0)) if garbage else 11.5 - 0.001 * t)
    assert abs(f.value_v - (11.5 - 0.001 * 199.5)) < 0.05


def test_vehicle_time_going_back_keeps_the_value() -> None:
    f = VoltageFilter()
    for i in range(20):
        f.update(100.0 + i * 0.5, 11.2)
    assert f.update(0.2, 3.0) == pytest.approx(11.2)  # right after a reboot: still gated
    assert f.update(0.7, 11.19) == pytest.approx(11.2, abs=0.01)


def test_bad_params_raise() -> None:
    with pytest.raises(BatteryModelError, match="persist_s"):
        VoltageFilterParams(persist_s=0.0)
