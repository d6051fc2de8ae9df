"""FleetCriticalVoltage: the control tick's v_crit against vehicle_critical_voltage_v (bit for bit
on the array path; within 2 ulp on the Python-float path, whose math.log may differ by an ulp)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gcs.battery import model as battery_mod
from gcs.battery.budget import FleetCriticalVoltage, vehicle_critical_voltage_v
from gcs.battery.files import load_voltage_model
from gcs.common.errors import BatteryModelError

MODEL = Path(__file__).resolve().parents[2] / "config" / "battery" / "lipo3s-hover.yaml"


@pytest.mark.parametrize("n", [1, 7, 100])
def test_equals_reference(n: int) -> None:
    model = load_voltage_model(MODEL)
    rng = np.random.default_rng(n)
    access = rng.uniform(-5, 105, (n, 2))
    base = access + rng.normal(0, 2, (n, 2))
    base[0] = access[0]  # a zero-length leg
    speed = rng.uniform(0.5, 5.0, n)
    speed[-1] = np.inf
    fleet = FleetCriticalVoltage(model, 9.9, access, base, 1.0, speed, 0.1, 30.0)
    for k in range(50):
        pos = rng.uniform(-20, 120, (n, 2)) * (10.0 if k % 10 == 0 else 1.0)
        pos[k % n] = access[k % n]  # at x_E
        ref = vehicle_critical_voltage_v(model, 9.9, pos, access, base, 1.0, speed, 0.1, 30.0)
        got = fleet(pos)
        assert got.shape == (n,) and np.array_equal(np.isnan(got), np.isnan(ref))
        if n <= battery_mod.SCALAR_FLEET_MAX:
            np.testing.assert_array_max_ulp(got, ref, maxulp=2)
        else:
            assert np.array_equal(got, ref, equal_nan=True)


def test_non_finite_positions_take_the_reference_and_its_errors() -> None:
    model = load_voltage_model(MODEL)
    access = np.zeros((2, 2))
    fleet = FleetCriticalVoltage(model, 9.9, access, access + 1.0, 1.0, 1.0, 0.1, 30.0)
    pos = np.array([[np.nan, 0.0], [1.0, 1.0]])
    ref = vehicle_critical_voltage_v(model, 9.9, pos, access, access + 1.0, 1.0, 1.0, 0.1, 30.0)
    assert np.array_equal(fleet(pos), ref, equal_nan=True)
    with pytest.raises(BatteryModelError, match="distance_m"):
        fleet(np.array([[np.inf, 0.0], [1.0, 1.0]]))


def test_bad_arguments_raise_at_construction() -> None:
    model = load_voltage_model(MODEL)
    with pytest.raises(BatteryModelError, match="kappa"):
        FleetCriticalVoltage(model, 9.9, np.zeros((1, 2)), np.ones((1, 2)), 0.0, 1.0, 0.1, 30.0)
    with pytest.raises(BatteryModelError):
        FleetCriticalVoltage(model, 99.0, np.zeros((1, 2)), np.ones((1, 2)), 1.0, 1.0, 0.1, 30.0)
