"""Coverage quality CQ (eq 25): closed forms and shapely with Richardson extrapolation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from control_helpers import PENTAGON, RECT
from shapely.geometry import Point, Polygon

from gcs.common.errors import GeometryError
from gcs.control import ConvexRegion, coverage_quality
from gcs.control.quality import union_disc_area_in_region_m2


def segment_area(r: float, h: float) -> float:
    """Area of the part of a disc of radius r beyond a chord at distance h from the centre."""
    return r * r * math.acos(h / r) - h * math.sqrt(r * r - h * h)


def shapely_union_area(c: np.ndarray, r: float, region: ConvexRegion) -> float:
    """Union area from shapely buffers, Richardson-extrapolated in the buffer resolution.

    A buffer of quad_segs k inscribes 4k segments; the area error is ~ c / k^2, so
    (4 A(2k) - A(k)) / 3 cancels it and leaves ~1e-12 here.
    """
    q = Polygon(region.vertices_ned_m)

    def area(k: int) -> float:
        return float(shapely.union_all([Point(p).buffer(r, quad_segs=k) for p in c]).intersection(q).area)

    return (4.0 * area(4096) - area(2048)) / 3.0


def test_disc_inside_and_cut_by_edges_closed_forms() -> None:
    q = ConvexRegion([[0, 0], [4, 0], [4, 6], [0, 6]])
    assert union_disc_area_in_region_m2([[2.0, 3.0]], 1.0, q) == pytest.approx(math.pi, abs=1e-12)
    # cut by one edge at distance 0.3
    got = union_disc_area_in_region_m2([[0.3, 3.0]], 1.0, q)
    assert got == pytest.approx(math.pi - segment_area(1.0, 0.3), abs=1e-12)
    # centre on the edge: half a disc; centre on a corner: a quarter
    assert union_disc_area_in_region_m2([[0.0, 3.0]], 1.0, q) == pytest.approx(math.pi / 2, abs=1e-12)
    assert union_disc_area_in_region_m2([[0.0, 0.0]], 1.0, q) == pytest.approx(math.pi / 4, abs=1e-12)
    # two equal discs overlapping (lens area subtracted), far from edges
    d = 1.2
    lens = 2 * segment_area(1.0, d / 2)
    got = union_disc_area_in_region_m2([[2.0, 2.4], [2.0, 2.4 + d]], 1.0, q)
    assert got == pytest.approx(2 * math.pi - lens, abs=1e-12)
    # a disc covering Q entirely, one outside it, identical discs
    assert coverage_quality([[2.0, 3.0]], 10.0, q) == pytest.approx(1.0, abs=1e-12)
    assert union_disc_area_in_region_m2([[-5.0, -5.0]], 1.0, q) == 0.0
    assert union_disc_area_in_region_m2([[2.0, 3.0]] * 3, 1.0, q) == pytest.approx(math.pi, abs=1e-12)
    assert coverage_quality(np.zeros((0, 2)), 1.0, q) == 0.0


@pytest.mark.parametrize("region", [RECT, PENTAGON], ids=["rect", "pentagon"])
def test_matches_shapely_union_area_to_1e9(region: ConvexRegion) -> None:
    rng = np.random.default_rng(25)
    lo = region.vertices_ned_m.min(axis=0) - 0.5
    hi = region.vertices_ned_m.max(axis=0) + 0.5
    for n in (1, 3, 7):
        c = rng.uniform(lo, hi, (n, 2))
        ours = union_disc_area_in_region_m2(c, 1.0, region)
        assert ours == pytest.approx(shapely_union_area(c, 1.0, region), abs=1e-9)
        assert coverage_quality(c, 1.0, region) == pytest.approx(ours / region.area_m2, abs=1e-15)


def test_tangent_and_nested_configurations() -> None:
    q = ConvexRegion([[0, 0], [10, 0], [10, 10], [0, 10]])
    # tangent discs: exactly 2 pi; a disc tangent to an edge from inside: pi
    got = union_disc_area_in_region_m2([[5.0, 3.0], [5.0, 5.0]], 1.0, q)
    assert got == pytest.approx(2 * math.pi, abs=1e-12)
    assert union_disc_area_in_region_m2([[1.0, 5.0]], 1.0, q) == pytest.approx(math.pi, abs=1e-12)
    # far from the origin: no loss of precision from large coordinates
    far = ConvexRegion(q.vertices_ned_m + 1e5)
    assert union_disc_area_in_region_m2([[1e5 + 0.3, 1e5 + 5.0]], 1.0, far) == pytest.approx(
        math.pi - segment_area(1.0, 0.3), abs=1e-9
    )


def test_bad_radius_raises() -> None:
    with pytest.raises(GeometryError, match="radius"):
        coverage_quality([[0.0, 0.0]], -1.0, RECT)
    with pytest.raises(GeometryError, match="finite"):
        coverage_quality([[np.nan, 0.0]], 1.0, RECT)
