"""Voronoi partition of generators clipped to the convex region Q, with cell moments.

The cells come from ``gcs.control.cells`` (exact); moments are exact for the uniform density and
Gaussian mixtures (closed forms over the cell edges, ``gcs.control.moments``) and adaptive
triangle quadrature for any other density (the grid). Each cell edge
carries a label: the neighbour ``j >= 0`` whose bisector it lies on, ``BOUNDARY`` (an edge of Q) or
``SPLIT`` (a split line between coincident generators).

Degenerate inputs:

* **Coincident generators** (closer than ``1e-10`` of Q's diameter) share one Voronoi cell; the rule
  is to split it into equal-angle wedges about the common point, the first wedge boundary pointing
  north, wedges assigned counter-clockwise in index order. Each gets a convex, non-empty cell, the
  masses still add up, and their centroids differ, so a coverage law moves them apart. Split edges
  are treated as fixed (no Jacobian terms: the bisector is undefined there).
* **A generator on the boundary of Q** needs nothing special (its cell is clipped by Q as usual).
* **1 generator**: its cell is Q. **2 generators**: one bisector.
* **Collinear generators** (Delaunay fails): neighbours are the consecutive points along the line.
* **A generator outside Q** may get an empty cell: mass 0 and centroid = its own position.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.common.errors import GeometryError
from gcs.control.cells import (
    BOUNDARY,
    SPLIT,
    CellEdges,
    cell_edges,
    clip_cells,
    enumerate_cells,
)
from gcs.control.density import (
    Density,
    GaussianMixtureDensity,
    UniformDensity,
    triangle_rule_t,
)
from gcs.control.moments import (
    EdgeMoments,
    RowSum,
    gaussian_polygon_moments,
    segment_moments,
    uniform_polygon_moments,
)
from gcs.control.region import ConvexRegion

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

_EDGE_REL = 1e-12
_TWINS_MIN_EDGES = 96
_FAINT_FRACTION = 1e-8
_FAINT_RULE = (10, 3)  # 10 x 10 Gauss-Legendre on each of 4**3 sub-triangles


@dataclass(frozen=True)
class Partition:
    """Clipped Voronoi cells of N generators and their moments.

    Attributes
    ----------
    positions_ned_m : (N, 2) generators.
    edges : every cell edge (``CellEdges``); padded views of the same cells:
    vertices_ned_m : (N, W, 2) cell corners, CCW, padded; row i valid up to ``counts[i]``.
    counts : (N,) int, number of corners of each cell (0 for an empty cell).
    labels : (N, W) int, label of the edge from corner k to corner k+1 (see module docstring).
    masses : (N,) M_i = int phi over the cell.
    moments_ned_m : (N, 2) L_i = int q phi over the cell.
    centroids_ned_m : (N, 2) C_i = L_i / M_i.
    pair_i, pair_j : (P,) int, directed shared edges: cell pair_i[p] has an edge on the bisector
        with pair_j[p] of positive length (each unordered pair appears in both directions).
    edge_a_ned_m, edge_b_ned_m : (P, 2) endpoints of that edge (as computed in cell pair_i).
    density : the density the moments are of.
    """

    positions_ned_m: FloatArray
    edges: CellEdges
    masses: FloatArray
    moments_ned_m: FloatArray
    centroids_ned_m: FloatArray
    pair_i: IntArray
    pair_j: IntArray
    edge_a_ned_m: FloatArray
    edge_b_ned_m: FloatArray
    density: Density = field(default_factory=UniformDensity, repr=False, compare=False)
    _edge_moments: EdgeMoments | None = field(default=None, repr=False, compare=False)

    @cached_property
    def _padded(self) -> tuple[FloatArray, IntArray, IntArray]:
        poly, cnt, lab = self.edges.padded()
        poly.setflags(write=False)  # cells are handed out as views
        return poly, cnt, lab

    @property
    def vertices_ned_m(self) -> FloatArray:
        """(N, W, 2) cell corners, CCW, padded; row i valid up to ``counts[i]`` (read-only)."""
        return self._padded[0]

    @property
    def counts(self) -> IntArray:
        """(N,) number of corners of each cell (0 for an empty cell)."""
        return self.edges.counts

    @property
    def labels(self) -> IntArray:
        """(N, W) label of the edge from corner k to corner k+1."""
        return self._padded[2]

    @cached_property
    def shared_edge_moments(self) -> EdgeMoments:
        """Moments of the density along each shared edge, each in its own frame (``EdgeMoments``)."""
        if self._edge_moments is not None:
            return self._edge_moments
        return segment_moments(self.edge_a_ned_m, self.edge_b_ned_m, self.density)

    @property
    def n(self) -> int:
        """Number of generators."""
        return int(self.positions_ned_m.shape[0])

    def cell(self, i: int) -> FloatArray:
        """(K_i, 2) corners of cell i, CCW (K_i = 0 for an empty cell)."""
        return np.array(self.vertices_ned_m[i, : self.counts[i]], dtype=np.float64)

    @property
    def cells(self) -> list[FloatArray]:
        """Every cell's corners as a list of (K_i, 2) arrays."""
        return [self.cell(i) for i in range(self.n)]

    def neighbours(self, i: int) -> IntArray:
        """Sorted indices of the Voronoi neighbours of generator i (shared edge of positive length)."""
        return np.unique(self.pair_j[self.pair_i == i])


# --------------------------------------------------------------------------- moments
def polygon_moments(
    poly: FloatArray, cnt: IntArray, density: Density
) -> tuple[FloatArray, FloatArray]:
    """Mass (N,) and first moment (N, 2) of padded CCW polygons (N, W, 2) under ``density``.

    Exact for the uniform density and Gaussian mixtures (closed forms over the edges,
    ``gcs.control.moments``); adaptive triangle quadrature for any other density.
    """
    edges = CellEdges.from_padded(poly, cnt, np.zeros(poly.shape[:2], dtype=np.intp))
    mass, moment, _ = _cell_moments(edges, len(poly), density, None)
    return mass, moment


def _cell_moments(
    edges: CellEdges, n: int, density: Density, shared: IntArray | None
) -> tuple[FloatArray, FloatArray, EdgeMoments | None]:
    """Mass (n,), first moment (n, 2) of the cells, and for a Gaussian mixture the moments along
    the edges ``shared`` (None: no labels to pair twins by, no edge moments wanted)."""
    owner, a, b, cnt = edges.owner, edges.start, edges.end, edges.counts
    if isinstance(density, UniformDensity):
        mass, moment = uniform_polygon_moments(owner, a, b, n)
        return mass, moment, None
    if not isinstance(density, GaussianMixtureDensity):
        mass, moment = quadrature_polygon_moments(edges.padded()[0], cnt, density)
        return mass, moment, None
    seg = None
    if shared is None:
        mass, moment, _ = gaussian_polygon_moments(a, b, RowSum(owner, n), density)
    else:
        # each shared edge once: its twin in the neighbouring cell adds the negated terms
        keep, by_owner, uid = _edge_twins(owner, edges.label, n)
        mass, moment, seg_u = gaussian_polygon_moments(a[keep], b[keep], by_owner, density, True)
        assert seg_u is not None
        seg = seg_u.take(uid[shared])
    # a cell with a tiny fraction of the bumps' total mass (no floor, far from every bump):
    # Owen's T's absolute accuracy is not enough there, quadrature is accurate relative to the
    # cell's own mass (a fine fixed rule: so far out, phi varies over sigma^2 / r, not sigma)
    faint = mass < _FAINT_FRACTION * density.total_bump_mass
    if faint.any():
        rows = np.nonzero(faint & (cnt >= 3))[0]
        if len(rows):
            mass[rows], moment[rows] = quadrature_polygon_moments(
                edges.padded()[0][rows], cnt[rows], density, _FAINT_RULE
            )
    return mass, moment, seg


def quadrature_polygon_moments(
    poly: FloatArray, cnt: IntArray, density: Density, rule: tuple[int, int] | None = None
) -> tuple[FloatArray, FloatArray]:
    """Mass (N,) and first moment (N, 2) of padded CCW polygons by adaptive triangle quadrature
    (``rule`` = (order, level): that fixed rule on every fan triangle instead)."""
    n, w = poly.shape[:2]
    k = np.arange(w)
    # fan triangles (corner 0, corner k, corner k+1), k = 1 .. cnt-2
    tri_mask = (k[None, :] >= 1) & (k[None, :] <= cnt[:, None] - 2)
    ci, kk = np.nonzero(tri_mask)
    p0 = poly[ci, 0]
    p1 = poly[ci, kk]
    p2 = poly[ci, kk + 1]
    e1 = p1 - p0
    e2 = p2 - p0
    area = 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    mass = np.zeros(n)
    moment = np.zeros((n, 2))
    if len(ci) == 0:
        return mass, moment
    if rule is None:
        size = np.sqrt(np.maximum.reduce([(e1**2).sum(1), (e2**2).sum(1), ((p2 - p1) ** 2).sum(1)]))
        level, order = _rule_choice(size / density.length_scale_m)
    else:
        order, level = np.full(len(ci), rule[0]), np.full(len(ci), rule[1])
    keys = level * 100 + order
    for key in np.unique(keys).tolist():
        lv, nq = divmod(int(key), 100)
        sel = np.nonzero(keys == key)[0]
        coef_t, wts = triangle_rule_t(nq, lv)  # (3, P), (P,)
        xs = np.stack([p0[sel, 0], p1[sel, 0], p2[sel, 0]], axis=1) @ coef_t  # (T, P)
        ys = np.stack([p0[sel, 1], p1[sel, 1], p2[sel, 1]], axis=1) @ coef_t
        f = density.evaluate_xy(xs, ys)
        f *= wts
        owner = ci[sel]
        a_sel = area[sel]
        mass += np.bincount(owner, weights=f.sum(axis=1) * a_sel, minlength=n)
        moment[:, 0] += np.bincount(owner, weights=np.einsum("tp,tp->t", f, xs) * a_sel, minlength=n)
        moment[:, 1] += np.bincount(owner, weights=np.einsum("tp,tp->t", f, ys) * a_sel, minlength=n)
    return mass, moment


def _rule_choice(ratio: FloatArray) -> tuple[IntArray, IntArray]:
    """Subdivision level and Gauss order per triangle from size / length scale (T,).

    Sub-triangles are at most 4 length scales across; the order is 3 below half a length scale,
    4 below 1, 6 below 2 and 8 above (for a Gaussian mixture, which this rule no longer serves,
    the centroids agreed with a much finer rule to ~3e-7 of the region diameter).
    """
    level = np.clip(np.ceil(np.log2(np.maximum(ratio / 4.0, 1e-300))), 0, 8).astype(np.intp)
    rho = ratio / 2.0**level
    order = np.where(rho <= 0.5, 3, np.where(rho <= 1.0, 4, np.where(rho <= 2.0, 6, 8))).astype(np.intp)
    return level, order


def _edge_twins(owner: IntArray, lab: IntArray, n: int) -> tuple[IntArray, RowSum, IntArray]:
    """Each shared edge once: (kept edge indices (U,), a signed RowSum of kept rows into cells,
    and per edge (E,) the row of its kept copy).

    The copy in the lower-numbered cell is kept; its twin (same segment, reversed) contributes the
    same terms negated, so cell sums are unchanged. Twins that do not pair up one to one (only in
    degenerate partitions) are all kept as they are, and so is everything below
    ``_TWINS_MIN_EDGES`` edges, where matching them costs more than it saves.
    """
    e = len(owner)
    if e < _TWINS_MIN_EDGES:
        every = np.arange(e)
        return every, RowSum(owner, n), every
    first = np.nonzero(owner < lab)[0]
    second = np.nonzero((lab >= 0) & (lab < owner))[0]
    if len(first) == len(second) and len(first):
        k1 = owner[first] * n + lab[first]
        k2 = lab[second] * n + owner[second]
        o1 = np.argsort(k1)
        o2 = np.argsort(k2)
        k1s = k1[o1]
        if np.array_equal(k1s, k2[o2]) and bool(np.all(k1s[1:] > k1s[:-1])):
            first, second = first[o1], second[o2]
            keep_mask = np.ones(e, dtype=bool)
            keep_mask[second] = False
            keep = np.nonzero(keep_mask)[0]
            uid = np.empty(e, dtype=np.intp)
            uid[keep] = np.arange(len(keep))
            uid[second] = uid[first]
            m = len(second)
            by_owner = RowSum(
                np.concatenate([owner[keep], owner[second]]),
                n,
                sources=np.concatenate([np.arange(len(keep)), uid[first]]),
                signs=np.concatenate([np.ones(len(keep)), np.full(m, -1.0)]),
                rows=len(keep),
            )
            return keep, by_owner, uid
    every = np.arange(e)
    return every, RowSum(owner, n), every


def compute_partition(
    positions_ned_m: ArrayLike, region: ConvexRegion, density: Density | None = None
) -> Partition:
    """Clipped Voronoi partition of generators (N, 2), N >= 1, with masses and centroids."""
    x = np.array(positions_ned_m, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 2 or x.shape[0] < 1:
        raise GeometryError(f"generator positions must have shape (N, 2), N >= 1, got {x.shape}")
    if not np.isfinite(x).all():
        raise GeometryError("generator positions must be finite")
    dens: Density = UniformDensity() if density is None else density
    edges = cell_edges(x, region)
    owner, ea_all, eb_all, elab, cnt = edges.owner, edges.start, edges.end, edges.label, edges.counts
    n = len(x)
    # directed shared edges of positive length
    d = eb_all - ea_all
    tol = _EDGE_REL * region.diameter_m
    shared = np.nonzero((elab >= 0) & (d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] > tol * tol))[0]
    mass, moment, seg = _cell_moments(edges, n, dens, shared)
    ok = (cnt >= 3) & (mass > 0.0)
    centroid = np.where(ok[:, None], moment / np.where(ok, mass, 1.0)[:, None], x)
    mass = np.where(ok, mass, 0.0)
    pi, pj, ea, eb = owner[shared], elab[shared], ea_all[shared], eb_all[shared]
    for arr in (x, mass, centroid):  # handed out through ControlStep
        arr.setflags(write=False)
    return Partition(x, edges, mass, moment, centroid, pi, pj, ea, eb, dens, seg)


__all__ = [
    "BOUNDARY",
    "SPLIT",
    "CellEdges",
    "Partition",
    "clip_cells",
    "compute_partition",
    "enumerate_cells",
    "polygon_moments",
]
