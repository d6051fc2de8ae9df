"""Densities: evaluation, validation, and the accuracy of cell moments (grid files: tests/mission/test_config_files.py)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import erf

from gcs.common.errors import GeometryError
from gcs.control import (
    ConvexRegion,
    GaussianMixtureDensity,
    GridDensity,
    UniformDensity,
    compute_partition,
)
from gcs.control.density import triangle_rule
from gcs.control.partition import clip_cells

SQUARE = ConvexRegion([[0, 0], [100, 0], [100, 100], [0, 100]])
BENCH_GAUSS = GaussianMixtureDensity(
    [(25, 30), (70, 75), (60, 20), (30, 80)], [8, 12, 10, 15], [1, 0.8, 0.6, 0.5], floor=0.01
)


def gauss_rect_moments(
    g: GaussianMixtureDensity, lo: np.ndarray, hi: np.ndarray
) -> tuple[float, np.ndarray]:
    """Closed-form mass and first moment of the mixture over the box [lo, hi] (erf)."""
    mass = g.floor * float(np.prod(hi - lo))
    mom = g.floor * np.prod(hi - lo) * (lo + hi) / 2.0
    for c, s, w in zip(g.centres_ned_m, g.sigmas_m, g.weights):
        i0 = s * np.sqrt(np.pi / 2) * (erf((hi - c) / (s * np.sqrt(2))) - erf((lo - c) / (s * np.sqrt(2))))
        i1 = c * i0 + s * s * (np.exp(-((lo - c) ** 2) / (2 * s * s)) - np.exp(-((hi - c) ** 2) / (2 * s * s)))
        mass += w * i0[0] * i0[1]
        mom = mom + w * np.array([i1[0] * i0[1], i0[0] * i1[1]])
    return float(mass), mom


def fine_reference_centroids(x: np.ndarray, region: ConvexRegion, density: object) -> np.ndarray:
    """Centroids of the same cells by a much finer fixed rule (10x10 points on 4**3 sub-triangles)."""
    poly, cnt, _ = clip_cells(x, region)
    coef, w = triangle_rule(10, 3)
    out = np.zeros((len(x), 2))
    for i in range(len(x)):
        p = poly[i, : cnt[i]]
        m, mom = 0.0, np.zeros(2)
        for k in range(1, cnt[i] - 1):
            tri = np.array([p[0], p[k], p[k + 1]])
            e1, e2 = tri[1] - tri[0], tri[2] - tri[0]
            area = 0.5 * (e1[0] * e2[1] - e1[1] * e2[0])
            pts = coef @ tri
            f = density.evaluate(pts) * w * area  # type: ignore[attr-defined]
            m += f.sum()
            mom += (f[:, None] * pts).sum(axis=0)
        out[i] = mom / m
    return out


def test_gaussian_evaluate_matches_formula() -> None:
    g = GaussianMixtureDensity([[1.0, 2.0], [-1.0, 0.0]], [0.5, 2.0], [2.0, 1.0], floor=0.1)
    p = np.array([[1.0, 2.0], [0.0, 0.0], [3.0, -1.0]])
    expect = 0.1 + 2.0 * np.exp(-((p - [1, 2]) ** 2).sum(1) / (2 * 0.25)) + np.exp(
        -((p - [-1, 0]) ** 2).sum(1) / 8.0
    )
    np.testing.assert_allclose(g.evaluate(p), expect, rtol=1e-14)
    assert g.length_scale_m == 0.5
    np.testing.assert_array_equal(UniformDensity().evaluate(p), np.ones(3))


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (([[0, 0]], [0.0], [1.0]), "sigmas must be > 0"),
        (([[0, 0]], [1.0], [-1.0]), "weights must be >= 0"),
        (([[0, 0]], [1.0, 2.0], [1.0]), "shape"),
        (([0, 0], [1.0], [1.0]), "shape"),
        (([[0, 0]], [1.0], [0.0]), "identically zero"),
        (([[0, np.inf]], [1.0], [1.0]), "finite"),
    ],
)
def test_gaussian_validation(args: tuple[object, object, object], match: str) -> None:
    with pytest.raises(GeometryError, match=match):
        GaussianMixtureDensity(*args)  # type: ignore[arg-type]
    with pytest.raises(GeometryError, match="floor"):
        GaussianMixtureDensity([[0, 0]], [1.0], [1.0], floor=-1.0)


def test_single_cell_gaussian_moments_match_closed_form() -> None:
    # one generator: its cell is the whole square; erf closed form for mass and centroid
    part = compute_partition([[40.0, 40.0]], SQUARE, BENCH_GAUSS)
    mass, mom = gauss_rect_moments(BENCH_GAUSS, np.array([0.0, 0.0]), np.array([100.0, 100.0]))
    assert part.masses[0] == pytest.approx(mass, rel=1e-12)
    np.testing.assert_allclose(part.centroids_ned_m[0], mom / mass, atol=1e-12 * SQUARE.diameter_m)


def test_gaussian_cell_moments_on_grid_of_rectangles_match_closed_form() -> None:
    # generators on a lattice: the cells are axis-aligned boxes, known in closed form
    xs = np.array([[12.5 + 25 * i, 10 + 20 * j] for i in range(4) for j in range(5)], dtype=float)
    part = compute_partition(xs, SQUARE, BENCH_GAUSS)
    for k, p in enumerate(xs):
        lo = np.array([p[0] - 12.5, p[1] - 10.0])
        hi = np.array([p[0] + 12.5, p[1] + 10.0])
        mass, mom = gauss_rect_moments(BENCH_GAUSS, lo, hi)
        assert part.masses[k] == pytest.approx(mass, rel=1e-12)
        np.testing.assert_allclose(part.centroids_ned_m[k], mom / mass, atol=1e-12 * SQUARE.diameter_m)


@pytest.mark.parametrize("n", [2, 7, 32, 100, 500])
def test_gaussian_centroids_within_1e4_of_diameter_vs_fine_reference(n: int) -> None:
    rng = np.random.default_rng(100 + n)
    x = rng.uniform(0, 100, (n, 2))
    got = compute_partition(x, SQUARE, BENCH_GAUSS).centroids_ned_m
    idx = np.arange(n) if n <= 32 else rng.choice(n, 32, replace=False)
    ref = fine_reference_centroids(x, SQUARE, BENCH_GAUSS)[idx]
    err = np.abs(got[idx] - ref).max() / SQUARE.diameter_m
    assert err <= 1e-4
    # the moments are closed forms: agreement is at the fine rule's own rounding level
    assert err <= 1e-12


def test_grid_bilinear_reproduces_linear_field_and_moments() -> None:
    # phi = 1 + 0.2 north + 0.1 east sampled at cell centres; bilinear is exact for it
    cell = 0.5
    origin = np.array([-1.0, -1.0])
    r, c = np.meshgrid(np.arange(14), np.arange(16), indexing="ij")
    north = origin[0] + (r + 0.5) * cell
    east = origin[1] + (c + 0.5) * cell
    grid = GridDensity(origin, cell, 1.0 + 0.2 * north + 0.1 * east)
    pts = np.array([[0.3, 0.7], [2.0, 3.3], [4.1, 5.2]])
    np.testing.assert_allclose(grid.evaluate(pts), 1 + 0.2 * pts[:, 0] + 0.1 * pts[:, 1], rtol=1e-12)
    q = ConvexRegion(np.array([[0, 0], [4, 0], [5, 3], [2, 5.5], [0, 4]], dtype=float))
    x = np.array([[1.0, 1.0], [3.0, 2.0], [2.0, 4.0]])
    part = compute_partition(x, q, grid)
    unif = compute_partition(x, q, UniformDensity())
    # int (1 + 0.2 n + 0.1 e) = M + 0.2 L_n + 0.1 L_e with the uniform moments
    expect = unif.masses + 0.2 * unif.moments_ned_m[:, 0] + 0.1 * unif.moments_ned_m[:, 1]
    np.testing.assert_allclose(part.masses, expect, rtol=1e-10)


def test_grid_centre_values_and_errors() -> None:
    rng = np.random.default_rng(5)
    values = rng.uniform(0.5, 2.0, (6, 8))
    origin = np.array([-2.0, 1.0])
    # centre of cell (r, c) holds values[r, c]
    centre = origin + (np.array([2, 5]) + 0.5) * 0.75
    assert GridDensity(origin, 0.75, values).evaluate(centre[None])[0] == pytest.approx(values[2, 5])
    with pytest.raises(GeometryError, match="> 0"):
        GridDensity([0, 0], 1.0, [[1.0, 0.0]])
    with pytest.raises(GeometryError, match="cell size"):
        GridDensity([0, 0], 0.0, [[1.0]])
