"""The battery's plain-float paths give the array paths' bits: VoltageModel's F, F^-1 and
F'(F^-1) of one float, and the travel budget's t_E of one vehicle (``TravelBudget.to_access_one``
against ``travel_time_s``).

The array reference is evaluated over every point at once (it is elementwise: a few points are
also checked one by one against a one-element array, the old per-point form), so the sample is
large and cheap: a seeded uniform sample over the model's range and beyond it, plus the edges
(the window's voltages and their neighbouring floats, every knot of the tabulated inverse and the
midpoints between knots, NaN and infinities).
"""

from __future__ import annotations

import math
import random
from pathlib import Path

import numpy as np
import pytest

from gcs.battery.budget import TravelBudget, travel_time_s
from gcs.battery.files import load_voltage_model
from gcs.battery.model import VoltageModel
from gcs.common import fastpaths
from gcs.common.errors import BatteryModelError

MODEL = Path(__file__).resolve().parents[2] / "config" / "battery" / "lipo3s-hover.yaml"


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def _voltages(model: VoltageModel) -> list[float]:
    """9000 seeded points over [v_end - 0.3, v_full + 0.3] V and the edges of the scalar path."""
    rng = random.Random(0)
    volts = [rng.uniform(model.v_end_v - 0.3, model.v_full_v + 0.3) for _ in range(9000)]
    for v in (model.v_end_v, model.v_full_v):
        volts += [v, math.nextafter(v, math.inf), math.nextafter(v, -math.inf)]
    knots = model._table_v  # the bracket search's boundaries (white box: the knots themselves)
    assert knots is not None
    volts += knots.tolist() + (0.5 * (knots[1:] + knots[:-1])).tolist()
    return volts + [math.nan, math.inf, -math.inf]


def test_scalar_inverse_and_slope_equal_the_array_path_bit_for_bit() -> None:
    model = load_voltage_model(MODEL)
    assert model.scalar_path
    volts = _voltages(model)
    ref_t = model.time_at_voltage_s(np.array(volts))
    ref_s = model.slope_v_s(np.array(volts))
    assert isinstance(ref_t, np.ndarray) and isinstance(ref_s, np.ndarray)
    for k, v in enumerate(volts):
        for scalar in (v, np.float64(v)):  # a fresh float, then the memo (np.float64 hashes alike)
            t = model.time_at_voltage_s(scalar)
            s = model.slope_v_s(scalar)
            assert type(t) is float and _same(t, float(ref_t[k])), (v, t, ref_t[k])
            assert type(s) is float and _same(s, float(ref_s[k])), (v, s, ref_s[k])
    for k in [*range(9000, 9006), *range(len(volts) - 3, len(volts)), *range(0, len(volts), 97)]:  # one-element arrays
        assert _same(float(np.asarray(model.time_at_voltage_s(np.array([volts[k]])))[0]), float(ref_t[k]))


def test_scalar_voltage_equals_the_array_path_bit_for_bit() -> None:
    model = load_voltage_model(MODEL)
    t0, t1 = model.window_s
    rng = random.Random(1)
    times = [rng.uniform(t0 - 50.0, t1 + 50.0) for _ in range(9000)] + [t0, t1, 0.5 * (t0 + t1), math.nan]
    ref = model.voltage_v(np.array(times))
    assert isinstance(ref, np.ndarray)
    for k, t in enumerate(times):
        v = model.voltage_v(t)
        assert type(v) is float and _same(v, float(ref[k]))


def test_scalar_clip_false_still_raises() -> None:
    model = load_voltage_model(MODEL)
    with pytest.raises(BatteryModelError, match="outside"):
        model.time_at_voltage_s(model.v_full_v + 1.0, clip=False)


def test_non_monotone_model_keeps_the_array_path() -> None:
    wavy = VoltageModel(coefficients=(11.0, -1.0, 0.0, 0.9), window_s=(0.0, 100.0))
    assert not wavy.scalar_path
    assert _same(float(wavy.time_at_voltage_s(11.0)), float(np.asarray(wavy.time_at_voltage_s(np.array([11.0])))[0]))


def test_fast_paths_off_leave_every_model_on_the_array_path(monkeypatch: pytest.MonkeyPatch) -> None:
    fast = load_voltage_model(MODEL)
    monkeypatch.setattr(fastpaths, "ENABLED", False)
    slow = load_voltage_model(MODEL)
    assert fast.scalar_path and not slow.scalar_path
    for v in (9.9, 10.7, 11.3, 12.0):
        t = slow.time_at_voltage_s(v)
        assert type(t) is float and t == fast.time_at_voltage_s(v)
        assert slow.slope_v_s(v) == fast.slope_v_s(v)


def _budget(n: int, rng: np.random.Generator) -> TravelBudget:
    access = rng.uniform(-50.0, 50.0, (n, 2))
    access[: n // 4] = 0.0  # x_E at the origin: positions below give exact distances
    speed = rng.choice([0.3, 1.0, 2.5, math.inf], n)
    return TravelBudget(access, access + rng.normal(0.0, 3.0, (n, 2)), 1.3, speed, 0.1, rng.uniform(2.0, 8.0, n))


def test_travel_to_access_one_equals_the_array_path_bit_for_bit() -> None:
    rng = np.random.default_rng(2)
    n = 4000
    budget = _budget(n, rng)
    pos = budget.access_ned_m + rng.normal(0.0, 1.0, (n, 2)) * rng.choice([0.05, 1.0, 10.0, 300.0], (n, 1))
    # the branch points of the law at x_E = 0: inside / at / just past the tolerance, at the
    # knee d_sat = 2 v_max / kappa and its neighbouring floats, at x_E itself
    speed = np.broadcast_to(budget.speed_limit_m_s, (n,))
    d_sat = np.where(np.isinf(speed), 7.0, 2.0 * speed / 1.3)
    edges = [0.0, 0.05, 0.1, math.nextafter(0.1, 1.0)]
    for i in range(n // 4):
        d = edges[i % 4] if i % 8 < 4 else float(d_sat[i]) * (1.0, 1.0 + 2.0**-52, 1.0 - 2.0**-53, 1.0)[i % 4]
        pos[i] = (d, 0.0) if i % 2 else (0.0, d)
    ref = budget.to_access_s(pos)
    assert np.array_equal(ref, np.asarray(travel_time_s(np.linalg.norm(pos - budget.access_ned_m, axis=1), 1.3,
                                                        speed, 0.1)))
    got = np.array([budget.to_access_one(i, north, east) for i, (north, east) in enumerate(pos.tolist())])
    assert np.array_equal(got, ref)
    assert (ref == 0.0).sum() >= n // 16 and np.isinf(speed).any()  # the sample reached the branches
    np.testing.assert_array_equal(budget.seconds(pos), ref + budget.fixed_s)
    np.testing.assert_array_equal(budget.fixed_s, budget.leg_s + budget.landing_s)


def test_travel_budget_checks_its_arguments() -> None:
    with pytest.raises(BatteryModelError, match="kappa"):
        TravelBudget(np.zeros((1, 2)), np.ones((1, 2)), 0.0, np.ones(1), 0.1, np.ones(1))
    with pytest.raises(BatteryModelError, match=r"\(N, 2\)"):
        TravelBudget(np.zeros((2, 2)), np.ones((3, 2)), 1.0, np.ones(2), 0.1, np.ones(2))
    budget = TravelBudget(np.zeros((2, 2)), np.ones((2, 2)), 1.0, np.ones(2), 0.1, np.ones(2))
    with pytest.raises(BatteryModelError, match="pos_ned_m"):
        budget.to_access_s(np.zeros((3, 2)))
    with pytest.raises(BatteryModelError, match="distance_m"):
        budget.to_access_s(np.array([[math.inf, 0.0], [0.0, 0.0]]))
    assert np.isnan(budget.to_access_s(np.array([[math.nan, 0.0], [0.0, 0.0]]))[0])
