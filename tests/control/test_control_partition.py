"""Partition: exactness against shapely, invariants, neighbours, and degenerate inputs."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from control_helpers import PENT_GAUSS, PENTAGON, RECT, RECT_GAUSS, random_inside
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import MultiPoint, Point, Polygon

from gcs.common.errors import GeometryError
from gcs.control import ConvexRegion, UniformDensity, compute_partition
from gcs.control.density import Density
from gcs.control.partition import SPLIT, Partition, clip_cells, enumerate_cells

CASES: list[tuple[ConvexRegion, Density]] = [
    (RECT, UniformDensity()),
    (PENTAGON, UniformDensity()),
    (RECT, RECT_GAUSS),
    (PENTAGON, PENT_GAUSS),
]


def shapely_cells(x: np.ndarray, region: ConvexRegion) -> list[Polygon]:
    """Reference clipped Voronoi cells from shapely/GEOS, in generator order."""
    q = Polygon(region.vertices_ned_m)
    vor = shapely.voronoi_polygons(MultiPoint(x), extend_to=q.buffer(10 * region.diameter_m))
    out: list[Polygon | None] = [None] * len(x)
    for g in vor.geoms:
        for k, p in enumerate(x):
            if g.contains(Point(p)):
                out[k] = g.intersection(q)
    assert all(c is not None for c in out)
    return out  # type: ignore[return-value]


def total_mass(region: ConvexRegion, density: Density) -> float:
    return float(compute_partition(region.centroid_ned_m[None], region, density).masses[0])


@pytest.mark.parametrize("n", [2, 3, 5, 9, 12, 13, 40, 150])
def test_uniform_cells_match_shapely_voronoi(n: int) -> None:
    rng = np.random.default_rng(n)
    for region in (RECT, PENTAGON):
        x = random_inside(region, n, rng, margin_m=0.0)
        part = compute_partition(x, region)
        ref = shapely_cells(x, region)
        scale = region.area_m2
        for k in range(n):
            assert part.masses[k] == pytest.approx(ref[k].area, abs=1e-10 * scale)
            np.testing.assert_allclose(
                part.centroids_ned_m[k], ref[k].centroid.coords[0], atol=1e-10 * region.diameter_m
            )
            assert Polygon(part.cell(k)).symmetric_difference(ref[k]).area <= 1e-10 * scale


@pytest.mark.parametrize(("region", "density"), CASES)
def test_masses_sum_to_integral_and_centroids_in_cells(region: ConvexRegion, density: Density) -> None:
    rng = np.random.default_rng(11)
    whole = total_mass(region, density)
    # exact for uniform; quadrature-limited (different triangulations) for the Gaussian
    rel = 1e-12 if isinstance(density, UniformDensity) else 1e-6
    for n in (1, 2, 6, 11, 30):
        part = compute_partition(random_inside(region, n, rng), region, density)
        assert part.masses.sum() == pytest.approx(whole, rel=rel)
        for k in range(n):
            cell = Polygon(part.cell(k))
            assert cell.buffer(1e-9).contains(Point(part.centroids_ned_m[k]))
            assert np.all(region.contains(part.cell(k), tol_m=1e-9))


@pytest.mark.parametrize(("region", "density"), CASES)
def test_single_generator_centroid_is_region_centroid(region: ConvexRegion, density: Density) -> None:
    part = compute_partition([[1.0, 1.0]], region, density)
    assert part.counts[0] == len(region.vertices_ned_m)
    if isinstance(density, UniformDensity):
        np.testing.assert_allclose(part.centroids_ned_m[0], region.centroid_ned_m, atol=1e-12)
        assert part.masses[0] == pytest.approx(region.area_m2)
    assert len(part.pair_i) == 0


@pytest.mark.parametrize(("region", "density"), CASES)
def test_permuting_generators_permutes_outputs(region: ConvexRegion, density: Density) -> None:
    rng = np.random.default_rng(3)
    for n in (7, 25):
        x = random_inside(region, n, rng)
        perm = rng.permutation(n)
        a = compute_partition(x, region, density)
        b = compute_partition(x[perm], region, density)
        np.testing.assert_allclose(b.masses, a.masses[perm], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(b.centroids_ned_m, a.centroids_ned_m[perm], atol=1e-12)
        inv = np.argsort(perm)
        pairs_a = {(int(i), int(j)) for i, j in zip(a.pair_i, a.pair_j)}
        pairs_b = {(int(perm[i]), int(perm[j])) for i, j in zip(b.pair_i, b.pair_j)}
        assert pairs_a == pairs_b and len(inv) == n


def test_neighbours_symmetric_and_shared_edges_on_bisectors() -> None:
    rng = np.random.default_rng(8)
    x = random_inside(PENTAGON, 40, rng)
    part = compute_partition(x, PENTAGON)
    pairs = set(zip(part.pair_i.tolist(), part.pair_j.tolist()))
    assert pairs and all((j, i) in pairs for i, j in pairs)
    for p in range(len(part.pair_i)):
        i, j = part.pair_i[p], part.pair_j[p]
        for e in (part.edge_a_ned_m[p], part.edge_b_ned_m[p]):
            assert np.linalg.norm(e - x[i]) == pytest.approx(np.linalg.norm(e - x[j]), abs=1e-9)
    assert set(part.neighbours(0).tolist()) == {j for i, j in pairs if i == 0}


def test_enumeration_and_clipping_agree() -> None:
    rng = np.random.default_rng(21)
    for n in (2, 4, 8, 12):
        x = random_inside(PENTAGON, n, rng)
        pe, ce, le = enumerate_cells(x, PENTAGON)
        from gcs.control import cells as mod

        saved = mod._ENUMERATE_MAX
        mod._ENUMERATE_MAX = 0
        try:
            pc, cc, lc = clip_cells(x, PENTAGON)
        finally:
            mod._ENUMERATE_MAX = saved
        for k in range(n):
            a = Polygon(pe[k, : ce[k]])
            b = Polygon(pc[k, : cc[k]])
            assert a.symmetric_difference(b).area <= 1e-12


def test_two_generators_split_along_the_bisector() -> None:
    q = ConvexRegion([[0, 0], [2, 0], [2, 3], [0, 3]])
    part = compute_partition([[0.5, 1.0], [1.5, 1.0]], q)
    np.testing.assert_allclose(part.masses, [3.0, 3.0])
    np.testing.assert_allclose(part.centroids_ned_m, [[0.5, 1.5], [1.5, 1.5]])
    assert sorted(zip(part.pair_i.tolist(), part.pair_j.tolist())) == [(0, 1), (1, 0)]


def test_generator_on_the_boundary() -> None:
    # an agent at its access point on the west edge and one at a corner
    x = np.array([[0.0, 0.8], [1.5, 2.4], [3.236, 4.854]])
    part = compute_partition(x, RECT)
    ref = shapely_cells(x, RECT)
    for k in range(3):
        assert part.masses[k] == pytest.approx(ref[k].area, abs=1e-10)
    assert np.all(np.isfinite(part.centroids_ned_m))


@pytest.mark.parametrize("n", [5, 20, 80])
def test_collinear_generators_give_strips(n: int) -> None:
    # generators on the line north = 1.0 at increasing east: cells are vertical strips
    east = np.sort(np.random.default_rng(n).uniform(0.1, 4.7, n))
    x = np.stack([np.full(n, 1.0), east], axis=1)
    part = compute_partition(x, RECT)
    bounds = np.concatenate([[0.0], 0.5 * (east[1:] + east[:-1]), [4.854]])
    np.testing.assert_allclose(part.masses, 3.236 * np.diff(bounds), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(part.centroids_ned_m[:, 1], 0.5 * (bounds[1:] + bounds[:-1]), atol=1e-9)


@pytest.mark.parametrize("m", [2, 3])
@pytest.mark.parametrize("n_other", [0, 4, 20])
def test_coincident_generators_split_their_cell(m: int, n_other: int) -> None:
    rng = np.random.default_rng(m * 10 + n_other)
    others = random_inside(RECT, n_other, rng, margin_m=0.3) if n_other else np.zeros((0, 2))
    x = np.concatenate([others, np.repeat([[1.6, 2.4]], m, axis=0)])
    part = compute_partition(x, RECT, RECT_GAUSS)
    assert np.all(np.isfinite(part.centroids_ned_m)) and np.all(part.masses > 0)
    assert part.masses.sum() == pytest.approx(total_mass(RECT, RECT_GAUSS), rel=1e-6)
    unif = compute_partition(x, RECT)
    assert unif.masses.sum() == pytest.approx(RECT.area_m2, rel=1e-12)
    group = np.arange(n_other, n_other + m)
    cents = part.centroids_ned_m[group]
    assert np.min(np.linalg.norm(cents[:, None] - cents[None], axis=2) + np.eye(m)) > 1e-3
    # the wedges cover exactly the cell the point would have alone
    alone = compute_partition(np.concatenate([others, [[1.6, 2.4]]]), RECT)
    assert unif.masses[group].sum() == pytest.approx(alone.masses[-1], rel=1e-12)
    # equal-angle wedges about the point, the first boundary pointing north, counter-clockwise:
    # with no neighbours and m = 2, index 0 gets the east side of the north line, 1 the west
    if n_other == 0 and m == 2:
        np.testing.assert_allclose(unif.masses, [3.236 * (4.854 - 2.4), 3.236 * 2.4], rtol=1e-12)
    assert np.any(part.labels == SPLIT)
    # deterministic
    again = compute_partition(x, RECT, RECT_GAUSS)
    np.testing.assert_array_equal(again.centroids_ned_m, part.centroids_ned_m)


def test_generator_outside_region_gets_finite_outputs() -> None:
    x = np.array([[1.0, 1.0], [1.2, 1.1], [-5.0, -5.0]])
    part: Partition = compute_partition(x, RECT)
    assert np.all(np.isfinite(part.centroids_ned_m))
    assert part.masses.sum() == pytest.approx(RECT.area_m2)


@pytest.mark.parametrize(
    ("x", "match"),
    [(np.zeros((0, 2)), "shape"), (np.zeros((3,)), "shape"), ([[0.0, np.nan]], "finite")],
)
def test_bad_generators_raise(x: object, match: str) -> None:
    with pytest.raises(GeometryError, match=match):
        compute_partition(x, RECT)  # type: ignore[arg-type]


@pytest.mark.parametrize(("rows", "cols"), [(2, 2), (2, 3), (3, 4), (4, 5)])
def test_cocircular_lattice_cells_and_point_contacts(rows: int, cols: int) -> None:
    # a lattice: 4 generators about every interior Voronoi vertex (degenerate corners)
    hn, he = 3.236 / rows, 4.854 / cols
    x = np.array([[(r + 0.5) * hn, (c + 0.5) * he] for r in range(rows) for c in range(cols)])
    part = compute_partition(x, RECT)
    np.testing.assert_allclose(part.masses, hn * he, rtol=1e-12)
    np.testing.assert_allclose(part.centroids_ned_m, x, atol=1e-12)
    assert np.all(part.counts == 4)
    expect = set()
    for r in range(rows):
        for c in range(cols):
            k = r * cols + c
            if c + 1 < cols:
                expect |= {(k, k + 1), (k + 1, k)}
            if r + 1 < rows:
                expect |= {(k, k + cols), (k + cols, k)}
    # diagonal generators touch at a point only: not neighbours
    assert set(zip(part.pair_i.tolist(), part.pair_j.tolist())) == expect


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    st.lists(
        st.tuples(
            st.sampled_from([0.0, 0.5, 1.0, 1.618, 3.236]) | st.floats(0.0, 3.236),
            st.sampled_from([0.0, 1.2, 2.427, 4.854]) | st.floats(0.0, 4.854),
        ),
        min_size=1,
        max_size=60,
    )
)
def test_property_partition_of_arbitrary_generators(points: list[tuple[float, float]]) -> None:
    # lattice values make duplicates, boundary points and collinear sets likely
    x = np.array(points, dtype=float)
    part = compute_partition(x, RECT)
    assert np.all(np.isfinite(part.centroids_ned_m)) and np.all(np.isfinite(part.masses))
    assert part.masses.sum() == pytest.approx(RECT.area_m2, rel=1e-9)
    assert np.all(part.masses >= 0.0)
    for k in range(len(x)):
        if part.counts[k]:
            assert Polygon(part.cell(k)).buffer(1e-9).contains(Point(part.centroids_ned_m[k]))
