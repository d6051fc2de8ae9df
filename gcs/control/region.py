"""The mission region Q: a validated convex polygon in the 2-D NED mission frame.

Points are ``(north_m, east_m)``. Vertices are stored counter-clockwise in those coordinates
(north as the first axis, east as the second: the signed shoelace area is positive), so the
outward normal of edge ``(a, b)`` is ``(d_east, -d_north) / |d|``.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.common.errors import GeometryError

FloatArray = NDArray[np.float64]

_REL_TOL = 1e-12


def polygon_area_centroid(vertices_ned_m: FloatArray) -> tuple[float, FloatArray]:
    """Signed shoelace area (m^2) and centroid (2,) of a simple polygon given as (K, 2)."""
    p = vertices_ned_m
    q = np.roll(p, -1, axis=0)
    cross = p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]
    area = 0.5 * float(cross.sum())
    if area == 0.0:
        return 0.0, p.mean(axis=0)
    centroid = ((p + q) * cross[:, None]).sum(axis=0) / (6.0 * area)
    return area, centroid


class ConvexRegion:
    """A closed, non-degenerate convex polygon Q.

    Parameters
    ----------
    vertices_ned_m : (K, 2) float, K >= 3
        Polygon corners in either orientation. Repeated and collinear corners are dropped;
        anything non-convex, non-finite or of zero area raises ``GeometryError``.
    """

    def __init__(self, vertices_ned_m: ArrayLike) -> None:
        try:
            v = np.array(vertices_ned_m, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise GeometryError(f"region vertices are not numeric: {exc}") from exc
        if v.ndim != 2 or v.shape[1] != 2:
            raise GeometryError(f"region vertices must have shape (K, 2), got {v.shape}")
        if v.shape[0] < 3:
            raise GeometryError(f"region needs at least 3 vertices, got {v.shape[0]}")
        if not np.all(np.isfinite(v)):
            raise GeometryError("region vertices must be finite")
        scale = float(np.max(np.ptp(v, axis=0)))
        if scale <= 0.0:
            raise GeometryError("region vertices are all the same point")
        v = _drop_redundant(v, scale)
        if v.shape[0] < 3:
            raise GeometryError("region is degenerate: its vertices are collinear")
        area, _ = polygon_area_centroid(v)
        if abs(area) <= _REL_TOL * scale * scale:
            raise GeometryError("region is degenerate: zero area")
        if area < 0.0:
            v = v[::-1].copy()
        d = np.roll(v, -1, axis=0) - v
        turn = d[:, 0] * np.roll(d, -1, axis=0)[:, 1] - d[:, 1] * np.roll(d, -1, axis=0)[:, 0]
        if np.any(turn <= 0.0):
            bad = int(np.argmin(turn))
            raise GeometryError(
                f"region is not convex (or self-intersecting) at vertex {(bad + 1) % len(v)}: "
                f"{v[(bad + 1) % len(v)].tolist()}"
            )
        # a convex polygon turns exactly once around: the edge directions must not wind twice
        ang = np.arctan2(d[:, 1], d[:, 0])
        total_turn = float(np.sum(np.mod(np.diff(np.append(ang, ang[0])), 2.0 * np.pi)))
        if total_turn > 2.0 * np.pi + 1e-9:
            raise GeometryError("region is self-intersecting (its boundary winds more than once)")
        v.setflags(write=False)
        self._vertices = v

    # ----------------------------------------------------------------- basic geometry
    @property
    def vertices_ned_m(self) -> FloatArray:
        """(K, 2) float: corners, counter-clockwise in (north, east), read-only."""
        return self._vertices

    @cached_property
    def edges(self) -> FloatArray:
        """(K, 2, 2) float: edge i runs from ``edges[i, 0]`` to ``edges[i, 1]`` (CCW)."""
        e = np.stack([self._vertices, np.roll(self._vertices, -1, axis=0)], axis=1)
        e.setflags(write=False)
        return e

    @cached_property
    def normals(self) -> FloatArray:
        """(K, 2) float: unit outward normals of the edges."""
        d = self.edges[:, 1] - self.edges[:, 0]
        n = np.stack([d[:, 1], -d[:, 0]], axis=1) / np.linalg.norm(d, axis=1)[:, None]
        n.setflags(write=False)
        return np.asarray(n, dtype=np.float64)

    @cached_property
    def offsets_m(self) -> FloatArray:
        """(K,) float: Q = {p : normals @ p <= offsets_m}."""
        o = np.einsum("ij,ij->i", self.normals, self._vertices)
        o.setflags(write=False)
        return np.asarray(o, dtype=np.float64)

    def outward_normal(self, edge_index: int) -> FloatArray:
        """(2,) float: unit outward normal of edge ``edge_index``."""
        k = len(self._vertices)
        if not -k <= int(edge_index) < k:
            raise GeometryError(f"edge index {edge_index} out of range for {k} edges")
        return np.array(self.normals[int(edge_index)], dtype=np.float64)

    @cached_property
    def _area_centroid(self) -> tuple[float, FloatArray]:
        return polygon_area_centroid(self._vertices)

    @property
    def area_m2(self) -> float:
        """Area of Q (m^2)."""
        return self._area_centroid[0]

    @property
    def centroid_ned_m(self) -> FloatArray:
        """(2,) float: area centroid of Q."""
        return np.array(self._area_centroid[1], dtype=np.float64)

    @cached_property
    def diameter_m(self) -> float:
        """Largest distance between two points of Q (m)."""
        diff = self._vertices[:, None, :] - self._vertices[None, :, :]
        return float(np.sqrt((diff**2).sum(axis=2).max()))

    # ----------------------------------------------------------------- queries
    def signed_distance_m(self, points_ned_m: ArrayLike) -> FloatArray:
        """(M,) float: max over edges of the signed distance to the edge line (<= 0 inside).

        Exact Euclidean distance inside Q; outside it is a lower bound of the true distance.
        """
        p = np.atleast_2d(np.asarray(points_ned_m, dtype=np.float64))
        return np.asarray((p @ self.normals.T - self.offsets_m).max(axis=1), dtype=np.float64)

    def contains(self, p_ned_m: ArrayLike, tol_m: float = 1e-9) -> bool | NDArray[np.bool_]:
        """Whether a point (2,) or points (M, 2) lie in Q grown by ``tol_m`` (boundary included)."""
        p = np.asarray(p_ned_m, dtype=np.float64)
        inside = self.signed_distance_m(p) <= tol_m
        return bool(inside[0]) if p.ndim == 1 else inside

    def edge_containing(self, p_ned_m: ArrayLike, tol_m: float = 1e-6) -> int | None:
        """Index of the edge within ``tol_m`` of the point (2,) (nearest if several), else None."""
        p = np.asarray(p_ned_m, dtype=np.float64).reshape(2)
        dist = _segment_distances(p, self.edges)
        i = int(np.argmin(dist))
        return i if dist[i] <= tol_m else None

    def distance_to_boundary_m(self, p_ned_m: ArrayLike) -> float:
        """Euclidean distance (m) from a point (2,) to the boundary of Q."""
        p = np.asarray(p_ned_m, dtype=np.float64).reshape(2)
        return float(_segment_distances(p, self.edges).min())

    def __repr__(self) -> str:
        return f"ConvexRegion({self._vertices.tolist()})"


def _segment_distances(p: FloatArray, edges: FloatArray) -> FloatArray:
    """(K,) float: distance from point p (2,) to each segment of edges (K, 2, 2)."""
    a = edges[:, 0]
    d = edges[:, 1] - a
    t = np.clip(np.einsum("ij,ij->i", p - a, d) / np.einsum("ij,ij->i", d, d), 0.0, 1.0)
    return np.asarray(np.linalg.norm(a + t[:, None] * d - p, axis=1), dtype=np.float64)


def _drop_redundant(v: FloatArray, scale: float) -> FloatArray:
    """Remove repeated vertices and vertices lying on the segment between their neighbours."""
    tol = _REL_TOL * scale
    keep = [pt for i, pt in enumerate(v) if np.linalg.norm(pt - v[i - 1]) > tol]
    w = np.array(keep) if keep else v[:1]
    changed = True
    while changed and len(w) >= 3:
        changed = False
        prev = np.roll(w, 1, axis=0)
        nxt = np.roll(w, -1, axis=0)
        a = w - prev
        b = nxt - w
        cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        dot = np.einsum("ij,ij->i", a, b)
        flat = (np.abs(cross) <= tol * (np.linalg.norm(a, axis=1) + np.linalg.norm(b, axis=1))) & (
            dot > 0.0
        )
        if np.any(flat):
            w = np.delete(w, int(np.argmax(flat)), axis=0)
            changed = True
    return w
