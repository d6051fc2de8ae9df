"""Closed-form moments (Owen's T, erfc), the cell builders, and the twin-edge sums, against
independent computations (scipy's adaptive quadrature, shapely, the other code paths)."""

from __future__ import annotations

import numpy as np
import pytest
from control_helpers import PENT_GAUSS, PENTAGON, fd_centroid_jacobian, random_inside
from scipy import integrate
from scipy.special import erf
from shapely.geometry import Polygon

from gcs.control import (
    ConvexRegion,
    GaussianMixtureDensity,
    centroid_jacobians,
    compute_partition,
)
from gcs.control import cells as cells_mod
from gcs.control import moments as moments_mod
from gcs.control import partition as partition_mod
from gcs.control.cells import clip_cells, enumerate_cells, scalar_cells
from gcs.control.moments import (
    RowSum,
    gaussian_polygon_moments,
    gaussian_segment_moments,
    quadrature_segment_moments,
    uniform_segment_moments,
)

# bumps of very different widths; one centre sits on a polygon corner, one far from everything
BUMPS = GaussianMixtureDensity([[2.0, 1.0], [0.3, 0.2], [10.0, 10.0]], [0.7, 1.5, 0.5], [1.0, 0.5, 2.0])
POLYGONS = [
    np.array([[0, 0], [3, 0], [3, 2], [0, 2]], dtype=float),  # contains two centres
    np.array([[2, 1], [4, 1], [3, 3]], dtype=float),  # a centre on its corner
    np.array([[5, 5], [9, 5], [9, 9.5]], dtype=float),  # in the tails of every bump
    np.array([[0.3, 0.2], [1, 0.2], [0.3, 1]], dtype=float),  # a centre on its corner
    np.array([[1.0, 0.5], [3.0, 0.5], [2.0, 1.5]], dtype=float),  # a centre on its edge (h = 0)
]


def flat(polys: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    owner, a, b = [], [], []
    for i, p in enumerate(polys):
        for k in range(len(p)):
            owner.append(i)
            a.append(p[k])
            b.append(p[(k + 1) % len(p)])
    return np.array(owner), np.array(a), np.array(b)


def quad_polygon(p: np.ndarray, density: GaussianMixtureDensity) -> tuple[float, np.ndarray]:
    """Mass and first moment by scipy's adaptive 2-D quadrature over a fan of triangles."""
    mass, mom = 0.0, np.zeros(2)
    for k in range(1, len(p) - 1):
        p0, p1, p2 = p[0], p[k], p[k + 1]
        jac = abs((p1 - p0)[0] * (p2 - p0)[1] - (p1 - p0)[1] * (p2 - p0)[0])

        def at(u: float, v: float, p0: np.ndarray = p0, p1: np.ndarray = p1, p2: np.ndarray = p2) -> np.ndarray:
            return p0 + u * (p1 - p0) + v * (p2 - p0)

        for comp in (None, 0, 1):

            def f(v: float, u: float, comp: int | None = comp) -> float:
                q = at(u, v)
                val = float(density.evaluate(q[None])[0])
                return val if comp is None else val * q[comp]

            val = integrate.dblquad(f, 0, 1, 0, lambda u: 1 - u, epsabs=1e-14, epsrel=1e-12)[0] * jac
            if comp is None:
                mass += val
            else:
                mom[comp] += val
    return mass, mom


def test_gaussian_polygon_moments_match_adaptive_quadrature() -> None:
    owner, a, b = flat(POLYGONS)
    mass, mom, _ = gaussian_polygon_moments(a, b, RowSum(owner, len(POLYGONS)), BUMPS)
    for i, p in enumerate(POLYGONS):
        m_ref, mom_ref = quad_polygon(p, BUMPS)
        assert mass[i] == pytest.approx(m_ref, rel=1e-11, abs=1e-15)
        np.testing.assert_allclose(mom[i], mom_ref, rtol=1e-10, atol=1e-15)


def test_far_cell_error_is_at_rounding_level_of_the_bump_total() -> None:
    # a cell holding ~4e-14 of the bump's mass: the winding number is snapped exactly, so what is
    # left is Owen's T's absolute accuracy (~1e-17), not the O(1e-2) angle terms cancelling
    owner, a, b = flat([POLYGONS[2]])
    narrow = GaussianMixtureDensity([[0.0, 0.0]], [1.0], [1.0])
    mass, mom, _ = gaussian_polygon_moments(a, b, RowSum(owner, 1), narrow)
    total = 2.0 * np.pi
    ref = 2.7358574873779167e-13  # 200 x 200 Gauss-Legendre on the collapsed triangle
    assert abs(mass[0] - ref) <= 1e-15 * total
    # the first moment is a sum of line integrals (erfc): relative accuracy is kept
    np.testing.assert_allclose(mom[0], ref * np.array([5.27292264, 5.1004124]), rtol=1e-7)


def test_gaussian_segment_moments_match_quadrature_and_each_other() -> None:
    a = np.array([[0.0, 0.0], [1.0, 3.0], [0.3, -1.0], [2.0, 2.0]])
    b = np.array([[3.0, 1.0], [2.5, -1.0], [0.3, 1.4], [2.0, 2.0]])  # one through a centre, one empty
    floored = GaussianMixtureDensity(BUMPS.centres_ned_m, BUMPS.sigmas_m, BUMPS.weights, floor=0.3)
    exact = gaussian_segment_moments(a, b, floored)
    coarse = quadrature_segment_moments(a, b, floored)
    m0, m1, m2 = exact.global_moments()
    for e in range(len(a)):
        length = float(np.linalg.norm(b[e] - a[e]))

        def q(t: float, e: int = e) -> np.ndarray:
            return a[e] + t * (b[e] - a[e])

        def rho(t: float, length: float = length) -> float:
            return float(floored.evaluate(q(t)[None])[0]) * length

        ref0 = integrate.quad(rho, 0, 1, epsabs=1e-14)[0]
        ref1 = [integrate.quad(lambda t, i=i: rho(t) * q(t)[i], 0, 1, epsabs=1e-14)[0] for i in range(2)]
        ref2 = [
            [integrate.quad(lambda t, i=i, j=j: rho(t) * q(t)[i] * q(t)[j], 0, 1, epsabs=1e-14)[0] for j in range(2)]
            for i in range(2)
        ]
        assert m0[e] == pytest.approx(ref0, rel=1e-12, abs=1e-14)
        np.testing.assert_allclose(m1[e], ref1, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(m2[e], ref2, rtol=1e-12, atol=1e-12)
    # the composite Gauss-Legendre rule (used for grids) agrees on these smooth integrands
    np.testing.assert_allclose(coarse.n0, exact.n0, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(coarse.n2, exact.n2, rtol=1e-7, atol=1e-12)


def test_uniform_segment_moments_closed_form() -> None:
    a = np.array([[1.0, 2.0]])
    b = np.array([[4.0, 6.0]])
    m0, m1, m2 = uniform_segment_moments(a, b).global_moments()
    assert m0[0] == pytest.approx(5.0)
    np.testing.assert_allclose(m1[0], 5.0 * np.array([2.5, 4.0]))
    # int_0^1 q q^T 5 dt with q = a + t (b - a)
    d = b[0] - a[0]
    expect = 5.0 * (np.outer(a[0], a[0]) + (np.outer(a[0], d) + np.outer(d, a[0])) / 2 + np.outer(d, d) / 3)
    np.testing.assert_allclose(m2[0], expect, rtol=1e-14)


@pytest.mark.parametrize("n", [2, 3, 5, 8, 12])
def test_scalar_enumerated_and_clipped_cells_agree(n: int, monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(300 + n)
    x = random_inside(PENTAGON, n, rng)
    small = scalar_cells(x, PENTAGON)
    assert small is not None
    ps, cs, ls = small.padded()
    pe, ce, le = enumerate_cells(x, PENTAGON)
    monkeypatch.setattr(cells_mod, "_ENUMERATE_MAX", 0)
    monkeypatch.setattr(cells_mod, "_SCALAR_MAX", 0)
    pc, cc, lc = clip_cells(x, PENTAGON)
    for k in range(n):
        a = Polygon(ps[k, : cs[k]])
        assert a.is_valid and a.exterior.is_ccw
        for other, cnt in ((pe, ce), (pc, cc)):
            assert a.symmetric_difference(Polygon(other[k, : cnt[k]])).area <= 1e-12
        # the same edges, labelled by the same neighbours (corners may start elsewhere)
        assert sorted(ls[k, : cs[k]].tolist()) == sorted(le[k, : ce[k]].tolist())


def test_scalar_cells_defer_coincident_generators_to_the_split_rule() -> None:
    x = np.array([[1.0, 1.0], [1.0, 1.0], [3.0, 2.0]])
    assert scalar_cells(x, PENTAGON) is None
    part = compute_partition(x, PENTAGON)
    assert (part.labels == partition_mod.SPLIT).any()
    assert part.masses.sum() == pytest.approx(PENTAGON.area_m2, rel=1e-12)


def test_row_sum_dense_and_bincount_modes_agree(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(5)
    extra = rng.permutation(30)[:10]
    first = rng.integers(0, 6, 30)
    # an extra entry never repeats a (target, source) pair (the RowSum contract)
    targets = np.concatenate([first, (first[extra] + rng.integers(1, 6, 10)) % 6])
    sources = np.concatenate([np.arange(30), extra])
    signs = np.concatenate([np.ones(30), -np.ones(10)])
    cols = rng.normal(size=(30, 7))
    expect = np.zeros((6, 7))
    for t, s, g in zip(targets, sources, signs):
        expect[t] += g * cols[s]
    dense = RowSum(targets, 6, sources, signs, rows=30)
    monkeypatch.setattr(moments_mod, "_DENSE_MAX", 0)
    sparse = RowSum(targets, 6, sources, signs, rows=30)
    assert dense._dense is not None and sparse._dense is None
    np.testing.assert_allclose(dense(cols), expect, atol=1e-13)
    np.testing.assert_allclose(sparse(cols), expect, atol=1e-13)


@pytest.mark.parametrize("n", [24, 60])
def test_twin_edges_counted_once_give_the_same_partition(n: int, monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(n)
    x = random_inside(PENTAGON, n, rng)
    fast = compute_partition(x, PENTAGON, PENT_GAUSS)
    assert len(fast.pair_i) > partition_mod._TWINS_MIN_EDGES  # the twin path ran
    monkeypatch.setattr(partition_mod, "_TWINS_MIN_EDGES", 10**9)
    every = compute_partition(x, PENTAGON, PENT_GAUSS)
    np.testing.assert_allclose(fast.masses, every.masses, rtol=1e-12)
    np.testing.assert_allclose(fast.centroids_ned_m, every.centroids_ned_m, atol=1e-12)
    ja = centroid_jacobians(fast).dense()
    jb = centroid_jacobians(every).dense()
    np.testing.assert_allclose(ja, jb, atol=1e-10 * np.abs(jb).max())


@pytest.mark.parametrize("n", [20, 45])
def test_gaussian_jacobians_match_differences_on_the_array_paths(n: int) -> None:
    # n = 20 runs vertex enumeration, n = 45 sequential clipping (and the twin-edge sums)
    rng = np.random.default_rng(7 * n)
    x = random_inside(PENTAGON, n, rng, margin_m=0.02)
    jac = centroid_jacobians(compute_partition(x, PENTAGON, PENT_GAUSS)).dense()
    fd = fd_centroid_jacobian(x, PENTAGON, PENT_GAUSS, h_m=2e-7 * PENTAGON.diameter_m)
    assert np.abs(jac - fd).max() / np.abs(fd).max() <= 1e-5


def test_cell_moments_of_a_square_against_erf_closed_form_to_1e12() -> None:
    square = ConvexRegion([[0, 0], [10, 0], [10, 10], [0, 10]])
    g = GaussianMixtureDensity([[3.0, 4.0]], [2.0], [1.0], floor=0.1)
    part = compute_partition([[5.0, 5.0]], square, g)
    # int_0^10 exp(-(t - c)^2 / 8) dt per axis, and the first moment c i0 + s^2 (e(0) - e(10))
    i0 = [2.0 * np.sqrt(np.pi / 2) * (erf((10 - c) / (2 * np.sqrt(2))) + erf(c / (2 * np.sqrt(2)))) for c in (3.0, 4.0)]
    i1 = [c * i + 4.0 * (np.exp(-(c**2) / 8) - np.exp(-((10 - c) ** 2) / 8)) for c, i in zip((3.0, 4.0), i0)]
    mass = 0.1 * 100 + i0[0] * i0[1]
    assert part.masses[0] == pytest.approx(mass, rel=1e-13)
    first = 0.1 * 100 * np.array([5.0, 5.0]) + np.array([i1[0] * i0[1], i0[0] * i1[1]])
    np.testing.assert_allclose(part.centroids_ned_m[0], first / mass, rtol=1e-13)


def test_faint_cells_without_a_floor_get_centroids_accurate_to_their_own_mass() -> None:
    # 2 m cells 9 and 11 sigma from a floor-less bump: Owen's T alone would put their centroids
    # ~0.08 and ~0.4 m off; such cells are integrated by quadrature instead
    import numpy.polynomial.legendre as leg

    bump = GaussianMixtureDensity([[0.0, 0.0]], [1.0], [1.0])
    nodes, weights = leg.leggauss(120)
    u = (nodes + 1) / 2
    uu, vv = np.meshgrid(u, u, indexing="ij")
    ww = np.outer(weights, weights) / 4
    for lo in ((9.0, 0.0), (11.0, 2.0)):
        corners = np.array([lo, (lo[0] + 2, lo[1]), (lo[0] + 2, lo[1] + 2), (lo[0], lo[1] + 2)])
        part = compute_partition([[lo[0] + 1, lo[1] + 1]], ConvexRegion(corners), bump)
        ref_m, ref_l = 0.0, np.zeros(2)
        for p0, p1, p2 in ((corners[0], corners[1], corners[2]), (corners[0], corners[2], corners[3])):
            # 120 x 120 Gauss-Legendre on the collapsed triangle
            pts = p0 + uu[..., None] * (p1 - p0) + (uu * vv)[..., None] * (p2 - p1)
            jac = uu * abs((p1 - p0)[0] * (p2 - p1)[1] - (p1 - p0)[1] * (p2 - p1)[0])
            f = bump.evaluate(pts) * ww * jac
            ref_m += f.sum()
            ref_l += (f[..., None] * pts).sum(axis=(0, 1))
        assert part.masses[0] < 1e-8 * 2 * np.pi  # faint
        assert part.masses[0] == pytest.approx(ref_m, rel=1e-9)
        np.testing.assert_allclose(part.centroids_ned_m[0], ref_l / ref_m, atol=1e-7)


def test_edge_a_hair_from_a_bump_centre_raises_no_overflow() -> None:
    # warnings are errors in the suite: t / h must not overflow for |h| ~ 1e-310
    tiny = 1e-310
    a = np.array([[-1.0, tiny], [1.0, tiny], [0.0, 1.0]])
    b = np.roll(a, -1, axis=0)
    owner = np.zeros(3, dtype=np.intp)
    mass, _, _ = gaussian_polygon_moments(a, b, RowSum(owner, 1), GaussianMixtureDensity([[0, 0]], [1.0], [1.0]))
    ref, _, _ = gaussian_polygon_moments(
        np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 1.0]]), np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]]),
        RowSum(owner, 1), GaussianMixtureDensity([[0, 0]], [1.0], [1.0]),
    )
    assert mass[0] == pytest.approx(ref[0], rel=1e-12)
