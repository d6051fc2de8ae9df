"""SlopeEstimator: a filtered dv/dt from quantised, noisy, irregular samples."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.battery.slope import (
    SlopeEstimator,
    SlopeState,
    slope_from_state,
    update_slope_state,
)
from gcs.common.errors import BatteryModelError


def test_recovers_the_slope_of_a_quantised_noisy_ramp() -> None:
    rng = np.random.default_rng(11)
    slope_true = -1.2e-3  # V/s, mid-discharge at hover
    est = SlopeEstimator(time_constant_s=20.0, min_span_s=5.0)
    t = np.cumsum(rng.uniform(0.05, 0.15, 1500))  # ~10 Hz with jitter
    v = np.round((11.6 + slope_true * t + rng.normal(0.0, 0.003, t.size)) * 1000.0) / 1000.0
    out = np.array([est.update(ti, vi) for ti, vi in zip(t, v)])
    assert np.isnan(out[0]) and not math.isnan(out[-1])
    settled = out[t > 60.0]
    assert np.max(np.abs(settled - slope_true)) < 0.15 * abs(slope_true)
    assert abs(np.mean(settled) - slope_true) < 0.03 * abs(slope_true)
    # Raw differencing of the same samples is useless: that is why the filter exists.
    raw = np.diff(v) / np.diff(t)
    assert np.std(raw) > 20 * abs(slope_true)


def test_exact_on_a_clean_ramp_and_not_ready_before_min_span() -> None:
    est = SlopeEstimator(time_constant_s=5.0, min_span_s=2.0)
    for ti in np.arange(0.0, 1.9, 0.5):
        assert math.isnan(est.update(ti, 12.0 - 0.01 * ti))
    assert not est.ready
    for ti in np.arange(2.0, 50.0, 0.5):
        slope = est.update(ti, 12.0 - 0.01 * ti)
    assert est.ready
    assert slope == pytest.approx(-0.01, rel=1e-9)


def test_restarts_on_time_going_back_and_on_a_battery_swap() -> None:
    est = SlopeEstimator(time_constant_s=10.0, min_span_s=1.0)
    for ti in np.arange(0.0, 30.0, 0.5):
        est.update(ti, 11.0 - 0.002 * ti)
    assert est.ready
    assert math.isnan(est.update(3.0, 10.9))  # vehicle rebooted: time_boot restarted
    assert est.state.t_first_s == 3.0
    for ti in np.arange(3.5, 10.0, 0.5):
        est.update(ti, 10.9 - 0.002 * (ti - 3.0))
    assert est.ready
    assert math.isnan(est.update(10.5, 12.4))  # fresh pack: +1.5 V
    est.update(11.0, float("nan"))  # ignored
    assert est.state.t_last_s == 10.5
    est.reset()
    assert est.state.empty


def test_update_is_pure() -> None:
    s0 = SlopeState()
    s1 = update_slope_state(s0, 0.0, 12.0, 10.0)
    s2 = update_slope_state(s1, 1.0, 11.99, 10.0)
    assert s0.empty and s1.s_w == 1.0 and s2 != s1
    assert update_slope_state(s2, 1.0, 11.99, 10.0).s_w > s2.s_w  # same time: one more sample
    assert slope_from_state(s2, min_span_s=0.5) == pytest.approx(-0.01)


def test_rejects_bad_parameters() -> None:
    with pytest.raises(BatteryModelError, match="time_constant_s"):
        SlopeEstimator(time_constant_s=0.0)
    with pytest.raises(BatteryModelError, match="min_span_s"):
        SlopeEstimator(min_span_s=-1.0)
