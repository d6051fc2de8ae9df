"""Voronoi partition of generators clipped to the convex region Q, with cell moments.

The cells come from ``gcs.control.cells`` (vectorised over all cells; exact); moments are exact
polygon moments for the uniform density and adaptive triangle quadrature otherwise. Each cell edge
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

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.control.cells import BOUNDARY, SPLIT, clip_cells, enumerate_cells
from gcs.control.density import Density, UniformDensity, triangle_rule_t
from gcs.control.region import ConvexRegion
from gcs.errors import GeometryError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

_EDGE_REL = 1e-12


@dataclass(frozen=True)
class Partition:
    """Clipped Voronoi cells of N generators and their moments.

    Attributes
    ----------
    positions_ned_m : (N, 2) generators.
    vertices_ned_m : (N, W, 2) cell corners, CCW, padded; row i valid up to ``counts[i]``.
    counts : (N,) int, number of corners of each cell (0 for an empty cell).
    labels : (N, W) int, label of the edge from corner k to corner k+1 (see module docstring).
    masses : (N,) M_i = int phi over the cell.
    moments_ned_m : (N, 2) L_i = int q phi over the cell.
    centroids_ned_m : (N, 2) C_i = L_i / M_i.
    pair_i, pair_j : (P,) int, directed shared edges: cell pair_i[p] has an edge on the bisector
        with pair_j[p] of positive length (each unordered pair appears in both directions).
    edge_a_ned_m, edge_b_ned_m : (P, 2) endpoints of that edge (as computed in cell pair_i).
    """

    positions_ned_m: FloatArray
    vertices_ned_m: FloatArray
    counts: IntArray
    labels: IntArray
    masses: FloatArray
    moments_ned_m: FloatArray
    centroids_ned_m: FloatArray
    pair_i: IntArray
    pair_j: IntArray
    edge_a_ned_m: FloatArray
    edge_b_ned_m: FloatArray

    @property
    def n(self) -> int:
        """Number of generators."""
        return int(self.positions_ned_m.shape[0])

    def cell(self, i: int) -> FloatArray:
        """(K_i, 2) corners of cell i, CCW (K_i = 0 for an empty cell)."""
        return self.vertices_ned_m[i, : self.counts[i]].copy()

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
    """Mass (N,) and first moment (N, 2) of padded CCW polygons (N, W, 2) under ``density``."""
    n, w = poly.shape[:2]
    k = np.arange(w)
    if isinstance(density, UniformDensity):
        valid = k[None, :] < cnt[:, None]
        nxt = np.where(k[None, :] + 1 < cnt[:, None], k[None, :] + 1, 0)
        pn = poly[np.arange(n)[:, None], nxt]
        cross = np.where(valid, poly[..., 0] * pn[..., 1] - pn[..., 0] * poly[..., 1], 0.0)
        mass = 0.5 * cross.sum(axis=1)
        moment = ((poly + pn) * cross[..., None]).sum(axis=1) / 6.0
        return mass, moment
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
    size = np.sqrt(np.maximum.reduce([(e1**2).sum(1), (e2**2).sum(1), ((p2 - p1) ** 2).sum(1)]))
    level, order = _rule_choice(size / density.length_scale_m)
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
    4 below 1.5 and 6 above (measured centroid error <= ~3e-7 of the region diameter for the
    benchmark mixture; the tests check 1e-4 against a much finer rule).
    """
    level = np.clip(np.ceil(np.log2(np.maximum(ratio / 4.0, 1e-300))), 0, 8).astype(np.intp)
    rho = ratio / 2.0**level
    order = np.where(rho <= 0.5, 3, np.where(rho <= 1.0, 4, np.where(rho <= 2.0, 6, 8))).astype(np.intp)
    return level, order


def _shared_edges(
    poly: FloatArray, cnt: IntArray, lab: IntArray, tol: float
) -> tuple[IntArray, IntArray, FloatArray, FloatArray]:
    """Directed shared edges (pair_i, pair_j, a (P, 2), b (P, 2)) of positive length."""
    n, w = poly.shape[:2]
    k = np.arange(w)
    nxt = np.where(k[None, :] + 1 < cnt[:, None], k[None, :] + 1, 0)
    pn = poly[np.arange(n)[:, None], nxt]
    length2 = ((pn - poly) ** 2).sum(axis=2)
    sel = (k[None, :] < cnt[:, None]) & (lab >= 0) & (length2 > tol * tol)
    ri, ci = np.nonzero(sel)
    return ri.astype(np.intp), lab[ri, ci], poly[ri, ci], pn[ri, ci]


def compute_partition(
    positions_ned_m: ArrayLike, region: ConvexRegion, density: Density | None = None
) -> Partition:
    """Clipped Voronoi partition of generators (N, 2), N >= 1, with masses and centroids."""
    x = np.array(positions_ned_m, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 2 or x.shape[0] < 1:
        raise GeometryError(f"generator positions must have shape (N, 2), N >= 1, got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise GeometryError("generator positions must be finite")
    dens: Density = UniformDensity() if density is None else density
    poly, cnt, lab = clip_cells(x, region)
    mass, moment = polygon_moments(poly, cnt, dens)
    ok = (cnt >= 3) & (mass > 0.0)
    safe = np.where(ok, mass, 1.0)
    centroid = np.where(ok[:, None], moment / safe[:, None], x)
    mass = np.where(ok, mass, 0.0)
    pi, pj, ea, eb = _shared_edges(poly, cnt, lab, _EDGE_REL * region.diameter_m)
    for arr in (x, poly, cnt, lab, mass, moment, centroid):
        arr.setflags(write=False)
    return Partition(x, poly, cnt, lab, mass, moment, centroid, pi, pj, ea, eb)


__all__ = [
    "BOUNDARY",
    "SPLIT",
    "Partition",
    "clip_cells",
    "compute_partition",
    "enumerate_cells",
    "polygon_moments",
]
