"""The mission machine's alpha(v) on one float (``gcs.mission.types.alpha_of``) gives the control
core's bits (``gcs.control.energy.alpha``, scipy's expit, on arrays), tails included."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.control.energy import alpha
from gcs.mission.types import alpha_of


@pytest.mark.parametrize("gamma_alpha", [10.0, 0.37, 1000.0])
def test_alpha_of_equals_the_control_cores_alpha_bit_for_bit(gamma_alpha: float) -> None:
    v_s_v = 11.0
    rng = np.random.default_rng(7)
    volts = np.concatenate([
        rng.uniform(9.0, 13.0, 5000),  # the working range
        v_s_v + rng.uniform(-800.0, 800.0, 2000) / gamma_alpha,  # both saturations, exp near overflow
        v_s_v - np.array([700.0, 709.0, 709.78, 709.8, 745.0, 746.0]) / gamma_alpha,  # the underflow edge
        [v_s_v, math.nextafter(v_s_v, 0.0), math.inf, -math.inf, math.nan],
    ])
    ref = alpha(volts, gamma_alpha, v_s_v)
    got = np.array([alpha_of(v, v_s_v, gamma_alpha) for v in volts.tolist()])
    assert np.array_equal(got, ref, equal_nan=True)
    assert (got == 0.0).any() and (got == 1.0).any() and ((got > 0.0) & (got < 1e-300)).any()
