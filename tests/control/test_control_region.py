"""ConvexRegion: validation, orientation, measures and queries."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.common.errors import GeometryError
from gcs.control import ConvexRegion


def test_rectangle_measures_and_ccw_storage() -> None:
    # given clockwise in (north, east): stored counter-clockwise, positive shoelace area
    q = ConvexRegion([[0, 0], [0, 4], [3, 4], [3, 0]])
    v = q.vertices_ned_m
    cross = v[:, 0] * np.roll(v, -1, 0)[:, 1] - np.roll(v, -1, 0)[:, 0] * v[:, 1]
    assert cross.sum() > 0
    assert q.area_m2 == pytest.approx(12.0)
    np.testing.assert_allclose(q.centroid_ned_m, [1.5, 2.0])
    assert q.diameter_m == pytest.approx(5.0)
    assert q.edges.shape == (4, 2, 2)
    np.testing.assert_allclose(q.edges[:, 1], np.roll(q.edges[:, 0], -1, axis=0))


def test_outward_normals_point_out_and_edge_lookup() -> None:
    q = ConvexRegion([[0, 0], [0, 4], [3, 4], [3, 0]])
    for i, (a, b) in enumerate(q.edges):
        mid = 0.5 * (a + b)
        n = q.outward_normal(i)
        assert np.linalg.norm(n) == pytest.approx(1.0)
        assert q.contains(mid - 0.01 * n) and not q.contains(mid + 0.01 * n)
        assert q.edge_containing(mid, 1e-6) == i
    assert q.edge_containing([1.5, 2.0], 1e-6) is None
    assert q.edge_containing([0.0, 0.8], 1e-6) is not None
    west = q.edge_containing([0.0, 0.8], 1e-6)
    assert west is not None
    np.testing.assert_allclose(q.outward_normal(west), np.array([-1.0, 0.0]))
    assert q.edge_containing([-1e-7, 2.0], 1e-6) is not None
    with pytest.raises(GeometryError, match="out of range"):
        q.outward_normal(7)


def test_contains_points_and_tolerance() -> None:
    q = ConvexRegion([[0, 0], [2, 0], [0, 2]])
    inside = q.contains(np.array([[0.5, 0.5], [1.0, 1.0], [1.2, 1.2], [-1e-7, 0.5]]), tol_m=1e-6)
    assert np.asarray(inside).tolist() == [True, True, False, True]
    assert not q.contains([-1e-3, 0.5], tol_m=1e-6)


def test_redundant_vertices_are_dropped() -> None:
    q = ConvexRegion([[0, 0], [1, 0], [2, 0], [2, 2], [2, 2], [0, 2]])
    assert len(q.vertices_ned_m) == 4
    assert q.area_m2 == pytest.approx(4.0)


@pytest.mark.parametrize(
    ("vertices", "match"),
    [
        ([[0, 0], [1, 1]], "at least 3"),
        ([[0, 0], [1, 0], [2, 0]], "collinear"),
        ([[0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2]], "not convex"),
        ([[0, 0], [2, 2], [2, 0], [0, 2]], "degenerate|self-intersecting|convex"),
        ([[0, 0], [1, 0], [np.nan, 1]], "finite"),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], "shape"),
        ([[1, 1], [1, 1], [1, 1]], "same point"),
        ("abc", "numeric|shape"),
    ],
)
def test_invalid_regions_raise(vertices: object, match: str) -> None:
    with pytest.raises(GeometryError, match=match):
        ConvexRegion(vertices)  # type: ignore[arg-type]


def test_pentagon_centroid_matches_triangle_decomposition() -> None:
    pts = np.array([[0.0, 0.0], [4.0, 0.0], [5.5, 3.0], [2.5, 5.5], [-1.0, 3.0]])
    q = ConvexRegion(pts)
    areas, cents = [], []
    for k in range(1, 4):
        a, b, c = pts[0], pts[k], pts[k + 1]
        areas.append(0.5 * abs((b - a)[0] * (c - a)[1] - (b - a)[1] * (c - a)[0]))
        cents.append((a + b + c) / 3)
    assert q.area_m2 == pytest.approx(sum(areas))
    np.testing.assert_allclose(q.centroid_ned_m, np.average(cents, axis=0, weights=areas))
