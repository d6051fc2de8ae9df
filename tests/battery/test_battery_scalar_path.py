"""VoltageModel's scalar path (one float in, one float out) gives the array path's bits."""

from __future__ import annotations

import math
import random
from pathlib import Path

import numpy as np
import pytest

from gcs.battery.files import load_voltage_model
from gcs.battery.model import VoltageModel
from gcs.common.errors import BatteryModelError

MODEL = Path(__file__).resolve().parents[2] / "config" / "battery" / "lipo3s-hover.yaml"


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


@pytest.mark.parametrize("seed", range(3))
def test_scalar_equals_array_bit_for_bit(seed: int) -> None:
    model = load_voltage_model(MODEL)
    rng = random.Random(seed)
    volts = [rng.uniform(model.v_end_v - 0.3, model.v_full_v + 0.3) for _ in range(3000)]
    volts += [model.v_end_v, model.v_full_v, math.nan, math.inf, -math.inf]
    for v in volts:
        for scalar in (v, np.float64(v)):
            t = model.time_at_voltage_s(scalar)
            assert type(t) is float and _same(t, float(model.time_at_voltage_s(np.array([v]))[0]))
            s = model.slope_v_s(scalar)
            assert type(s) is float and _same(s, float(model.slope_v_s(np.array([v]))[0]))
    t0, t1 = model.window_s
    for _ in range(3000):
        t = rng.uniform(t0 - 50.0, t1 + 50.0)
        assert model.voltage_v(t) == float(model.voltage_v(np.array([t]))[0])


def test_scalar_clip_false_still_raises() -> None:
    model = load_voltage_model(MODEL)
    with pytest.raises(BatteryModelError, match="outside"):
        model.time_at_voltage_s(model.v_full_v + 1.0, clip=False)


def test_non_monotone_model_keeps_the_array_path() -> None:
    wavy = VoltageModel(coefficients=(11.0, -1.0, 0.0, 0.9), window_s=(0.0, 100.0))
    assert wavy._scalar is None
    assert _same(wavy.time_at_voltage_s(11.0), float(wavy.time_at_voltage_s(np.array([11.0]))[0]))
