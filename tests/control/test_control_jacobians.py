"""Centroid Jacobians (boundary integrals, SPEC §2) against central finite differences."""

from __future__ import annotations

import numpy as np
import pytest
from control_helpers import (
    PENT_GAUSS,
    PENTAGON,
    RECT,
    RECT_GAUSS,
    fd_centroid_jacobian,
    random_inside,
)

from gcs.control import (
    ConvexRegion,
    GridDensity,
    UniformDensity,
    centroid_jacobians,
    compute_partition,
)
from gcs.control.density import Density

CONFIGS_PER_REGION = 25


def relative_mismatch(x: np.ndarray, region: ConvexRegion, density: Density) -> float:
    part = compute_partition(x, region, density)
    jac = centroid_jacobians(part, density).dense()
    fd = fd_centroid_jacobian(x, region, density, h_m=2e-7 * region.diameter_m)
    return float(np.abs(jac - fd).max() / np.abs(fd).max())


@pytest.mark.parametrize(
    ("kind", "tol"), [("uniform", 1e-5), ("gaussian", 1e-4)], ids=["uniform", "gaussian"]
)
def test_jacobians_match_finite_differences_at_50_configurations(kind: str, tol: float) -> None:
    rng = np.random.default_rng(2026 if kind == "uniform" else 4052)
    worst = 0.0
    count = 0
    for region, gauss in ((RECT, RECT_GAUSS), (PENTAGON, PENT_GAUSS)):
        density: Density = UniformDensity() if kind == "uniform" else gauss
        for _ in range(CONFIGS_PER_REGION):
            n = int(rng.integers(2, 15))
            x = random_inside(region, n, rng, margin_m=0.02)
            worst = max(worst, relative_mismatch(x, region, density))
            count += 1
    assert count >= 50
    assert worst <= tol, f"worst relative mismatch {worst:.2e}"


def test_jacobian_blocks_only_for_neighbours_and_zero_otherwise() -> None:
    rng = np.random.default_rng(9)
    x = random_inside(RECT, 12, rng)
    part = compute_partition(x, RECT)
    jac = centroid_jacobians(part)
    fd = fd_centroid_jacobian(x, RECT, UniformDensity(), 1e-6)
    for i in range(12):
        nbrs = set(part.neighbours(i).tolist())
        for j in range(12):
            block_fd = fd[2 * i : 2 * i + 2, 2 * j : 2 * j + 2]
            if i != j and j not in nbrs:
                np.testing.assert_array_equal(jac.block(i, j), np.zeros((2, 2)))
                assert np.abs(block_fd).max() < 1e-7
            else:
                np.testing.assert_allclose(jac.block(i, j), block_fd, atol=1e-6)


def test_single_generator_has_zero_jacobian() -> None:
    part = compute_partition([[1.0, 2.0]], RECT)
    jac = centroid_jacobians(part)
    np.testing.assert_array_equal(jac.diagonal, np.zeros((1, 2, 2)))


def test_two_generator_jacobian_closed_form() -> None:
    # Q = [0, 2] x [0, 3]; x1 = (a, 1), x2 = (b, 1): the bisector is north = (a + b)/2, so
    # C1 = ((a + b)/4, 1.5), dC1n/da = dC1n/db = 1/4 and C2 = ((a + b)/4 + 1, 1.5); moving a
    # generator north keeps the bisector east-west, so the north columns are known exactly
    q = ConvexRegion([[0, 0], [2, 0], [2, 3], [0, 3]])
    part = compute_partition([[0.5, 1.0], [1.5, 1.0]], q)
    jac = centroid_jacobians(part).dense()
    expect = np.zeros((4, 4))
    expect[0, 0] = expect[0, 2] = 0.25
    expect[2, 0] = expect[2, 2] = 0.25
    np.testing.assert_allclose(jac[:, [0, 2]], expect[:, [0, 2]], atol=1e-14)


def test_grid_density_jacobians_match_finite_differences() -> None:
    # a smooth field sampled on a fine grid; quadrature limits the agreement
    cell = 0.1
    r, c = np.meshgrid(np.arange(35), np.arange(50), indexing="ij")
    north = (r + 0.5) * cell
    east = (c + 0.5) * cell
    grid = GridDensity([0.0, 0.0], cell, 0.2 + np.exp(-((north - 1.2) ** 2 + (east - 2.0) ** 2)))
    rng = np.random.default_rng(31)
    worst = 0.0
    for _ in range(3):
        x = random_inside(RECT, 6, rng, margin_m=0.1)
        worst = max(worst, relative_mismatch(x, RECT, grid))
    assert worst <= 2e-3
