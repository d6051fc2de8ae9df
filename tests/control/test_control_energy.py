"""Energy weighting and the terms of E_C (SPEC §3): gradients and voltage terms vs differences."""

from __future__ import annotations

import numpy as np
import pytest
from control_helpers import (
    PENT_GAUSS,
    PENTAGON,
    RECT,
    RECT_GAUSS,
    boundary_access_points,
    random_inside,
)

from gcs.control import (
    ControlInputs,
    ControlParams,
    ConvexRegion,
    UniformDensity,
    alpha,
    alpha_prime,
    compute_step,
)
from gcs.control.density import Density


def test_alpha_is_an_increasing_sigmoid_centred_at_v_s() -> None:
    v = np.linspace(9.0, 13.0, 401)
    a = alpha(v, 10.0, 11.0)
    assert alpha(np.array([11.0]), 10.0, 11.0)[0] == pytest.approx(0.5)
    assert np.all(np.diff(a) > 0)
    assert a[0] < 1e-8 and a[-1] > 1 - 1e-8
    # extreme arguments neither overflow nor warn (warnings are errors in this suite)
    ext = alpha(np.array([-1e6, 1e6]), 10.0, 11.0)
    assert ext.tolist() == [0.0, 1.0]
    h = 1e-6
    fd = (alpha(v + h, 10.0, 11.0) - alpha(v - h, 10.0, 11.0)) / (2 * h)
    np.testing.assert_allclose(alpha_prime(v, 10.0, 11.0), fd, rtol=1e-6, atol=1e-9)


def _inputs(
    x: np.ndarray, v: np.ndarray, vdot: np.ndarray, region: ConvexRegion, density: Density
) -> ControlInputs:
    n = len(x)
    return ControlInputs(
        positions_ned_m=x,
        voltages_v=v,
        voltage_slopes_v_s=vdot,
        access_points_ned_m=boundary_access_points(region, n),
        covering=np.ones(n, dtype=bool),
        docking=np.zeros(n, dtype=bool),
        v_crit_v=np.full(n, 9.0),
        speed_limit_m_s=np.full(n, 1e9),
        region=region,
        density=density,
    )


CASES = [(RECT, UniformDensity()), (PENTAGON, UniformDensity()), (RECT, RECT_GAUSS), (PENTAGON, PENT_GAUSS)]


@pytest.mark.parametrize(("region", "density"), CASES)
def test_gradient_of_e_c_is_minus_2_gamma_d(region: ConvexRegion, density: Density) -> None:
    # dE_C/dx_i = -2 gamma (e_i - S_i): checks S_i (eq 14) including the neighbour terms
    rng = np.random.default_rng(77)
    params = ControlParams(law="paper", gamma=1.7)
    for _ in range(4):
        n = int(rng.integers(3, 9))
        x = random_inside(region, n, rng)
        v = rng.uniform(10.5, 11.6, n)  # g spans ~0.01 .. 0.998
        vdot = np.zeros(n)
        step = compute_step(_inputs(x, v, vdot, region, density), params)
        grad = -2.0 * params.gamma * step.d_ned_m
        h = 2e-7 * region.diameter_m
        fd = np.zeros((n, 2))
        for i in range(n):
            for k in range(2):
                xp, xm = x.copy(), x.copy()
                xp[i, k] += h
                xm[i, k] -= h
                ep = compute_step(_inputs(xp, v, vdot, region, density), params).e_c
                em = compute_step(_inputs(xm, v, vdot, region, density), params).e_c
                fd[i, k] = (ep - em) / (2 * h)
        np.testing.assert_allclose(grad, fd, atol=1e-5 * np.abs(fd).max())
        # and S is not trivially zero: the neighbour terms matter
        assert step.terms is not None
        assert np.abs(step.terms.s_ned_m).max() > 1e-3 * np.abs(step.terms.errors_ned_m).max()


@pytest.mark.parametrize(("region", "density"), CASES[:3])
def test_voltage_term_g_is_de_c_dv_times_slope(region: ConvexRegion, density: Density) -> None:
    rng = np.random.default_rng(78)
    params = ControlParams(law="paper", gamma=0.8, gamma_alpha=6.0)
    n = 6
    x = random_inside(region, n, rng)
    v = rng.uniform(10.6, 11.4, n)
    vdot = rng.uniform(-0.01, -0.001, n)
    step = compute_step(_inputs(x, v, vdot, region, density), params)
    assert step.terms is not None
    h = 1e-6
    for i in range(n):
        vp, vm = v.copy(), v.copy()
        vp[i] += h
        vm[i] -= h
        de_dv = (
            compute_step(_inputs(x, vp, vdot, region, density), params).e_c
            - compute_step(_inputs(x, vm, vdot, region, density), params).e_c
        ) / (2 * h)
        assert step.terms.g_terms[i] == pytest.approx(de_dv * vdot[i], rel=1e-6, abs=1e-12)
    # H_i = e_i . (C_i - x_Ei)
    e = step.terms.errors_ned_m
    xe = boundary_access_points(region, n)
    np.testing.assert_allclose(step.terms.h_m2, np.einsum("ij,ij->i", e, step.centroids_ned_m - xe))


def test_targets_blend_centroid_and_access_point() -> None:
    rng = np.random.default_rng(4)
    x = random_inside(RECT, 5, rng)
    xe = boundary_access_points(RECT, 5)
    v = np.array([14.0, 11.0, 8.5, 12.0, 11.0])
    inp = _inputs(x, v, np.zeros(5), RECT, UniformDensity())
    inp = ControlInputs(**{**inp.__dict__, "v_crit_v": np.full(5, 5.0)})
    step = compute_step(inp, ControlParams(law="lloyd"))
    g = alpha(v, 10.0, 11.0)
    np.testing.assert_allclose(step.alpha, g)
    np.testing.assert_allclose(
        step.targets_ned_m, g[:, None] * step.centroids_ned_m + (1 - g)[:, None] * xe, atol=1e-15
    )
    np.testing.assert_allclose(step.targets_ned_m[0], step.centroids_ned_m[0], atol=1e-6)
    np.testing.assert_allclose(step.targets_ned_m[2], xe[2], atol=1e-4)
    assert step.e_c == pytest.approx(np.sum((step.targets_ned_m - x) ** 2))
