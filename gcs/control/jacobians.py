"""Centroid Jacobians dC_i/dx_j by the boundary integrals of SPEC §2 (Cortes et al. 2004).

For Voronoi neighbours i, j sharing edge l_ij (d_ij = |x_j - x_i|):

    dM_i/dx_j = int_{l_ij} phi (x_j - q)^T / d_ij,   dL_i/dx_j = int_{l_ij} phi q (x_j - q)^T / d_ij
    dM_i/dx_i = sum_j int_{l_ij} phi (q - x_i)^T / d_ij,  dL_i/dx_i likewise with q (q - x_i)^T
    dC_i/dx_j = (dL_i/dx_j - C_i dM_i/dx_j) / M_i

Edges of Q and split edges between coincident generators contribute nothing. Line integrals are
Gauss-Legendre on each shared edge: 2 points (exact) for the uniform density, otherwise 8 points
on each of ``ceil(length / length_scale)`` pieces of the edge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs.control.density import Density, UniformDensity, gauss_legendre_01
from gcs.control.partition import Partition

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

_LINE_POINTS = 8
_MAX_PIECES = 64


@dataclass(frozen=True)
class CentroidJacobians:
    """dC_i/dx_j blocks.

    diagonal : (N, 2, 2), ``diagonal[i] = dC_i/dx_i`` (row = component of C_i, column = of x_i).
    off_diagonal : (P, 2, 2), ``off_diagonal[p] = dC_{pair_i[p]} / dx_{pair_j[p]}``.
    pair_i, pair_j : (P,) int, the directed neighbour pairs of the partition.
    """

    diagonal: FloatArray
    off_diagonal: FloatArray
    pair_i: IntArray
    pair_j: IntArray

    def block(self, i: int, j: int) -> FloatArray:
        """(2, 2) dC_i/dx_j; zeros when i and j are not neighbours."""
        if i == j:
            return self.diagonal[i].copy()
        hit = np.nonzero((self.pair_i == i) & (self.pair_j == j))[0]
        return self.off_diagonal[hit].sum(axis=0) if len(hit) else np.zeros((2, 2))

    def dense(self) -> FloatArray:
        """(2N, 2N) full Jacobian dC/dX (C and X stacked as (c_1n, c_1e, c_2n, ...))."""
        n = self.diagonal.shape[0]
        out = np.zeros((n, 2, n, 2))
        out[np.arange(n), :, np.arange(n), :] = self.diagonal
        np.add.at(out, (self.pair_i, slice(None), self.pair_j, slice(None)), self.off_diagonal)
        return out.reshape(2 * n, 2 * n)


def _edge_rule(
    a: FloatArray, b: FloatArray, density: Density
) -> tuple[FloatArray, FloatArray]:
    """Quadrature points (P, G, 2) and weights (P, G) (length included) on segments a->b (P, 2)."""
    length = np.linalg.norm(b - a, axis=1)
    if isinstance(density, UniformDensity):
        t, w = gauss_legendre_01(2)
    else:
        scale = density.length_scale_m
        longest = float(length.max()) if len(length) else 0.0
        pieces = 1 if not math.isfinite(scale) else min(_MAX_PIECES, max(1, math.ceil(longest / scale)))
        t0, w0 = gauss_legendre_01(_LINE_POINTS)
        t = ((np.arange(pieces)[:, None] + t0[None, :]) / pieces).ravel()
        w = np.tile(w0, pieces) / pieces
    pts = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]
    return pts, w[None, :] * length[:, None]


def centroid_jacobians(part: Partition, density: Density | None = None) -> CentroidJacobians:
    """dC_i/dx_j for every generator and every directed neighbour pair of ``part``."""
    dens: Density = UniformDensity() if density is None else density
    n = part.n
    x = part.positions_ned_m
    pi, pj = part.pair_i, part.pair_j
    diag = np.zeros((n, 2, 2))
    if len(pi) == 0:
        return CentroidJacobians(diag, np.zeros((0, 2, 2)), pi, pj)
    pts, w = _edge_rule(part.edge_a_ned_m, part.edge_b_ned_m, dens)
    fw = dens.evaluate(pts) * w  # (P, G)
    xi = x[pi]
    xj = x[pj]
    inv_d = 1.0 / np.linalg.norm(xj - xi, axis=1)
    # int phi dq, int phi q dq, int phi q q^T dq over each edge
    m0 = fw.sum(axis=1)
    m1 = np.einsum("pg,pgk->pk", fw, pts)
    m2 = np.einsum("pg,pgk,pgl->pkl", fw, pts, pts)
    # off-diagonal: dM_i/dx_j = (m0 x_j - m1)/d ; dL_i/dx_j = (m1 x_j^T - m2)/d
    dm_off = (m0[:, None] * xj - m1) * inv_d[:, None]
    dl_off = (m1[:, :, None] * xj[:, None, :] - m2) * inv_d[:, None, None]
    # diagonal contributions: dM_i/dx_i += (m1 - m0 x_i)/d ; dL_i/dx_i += (m2 - m1 x_i^T)/d
    dm_diag_p = (m1 - m0[:, None] * xi) * inv_d[:, None]
    dl_diag_p = (m2 - m1[:, :, None] * xi[:, None, :]) * inv_d[:, None, None]
    dm_diag = np.zeros((n, 2))
    dl_diag = np.zeros((n, 2, 2))
    np.add.at(dm_diag, pi, dm_diag_p)
    np.add.at(dl_diag, pi, dl_diag_p)
    mass = part.masses
    safe = np.where(mass > 0.0, mass, 1.0)
    c = part.centroids_ned_m
    diag = (dl_diag - c[:, :, None] * dm_diag[:, None, :]) / safe[:, None, None]
    diag[mass <= 0.0] = 0.0
    off = (dl_off - c[pi][:, :, None] * dm_off[:, None, :]) / safe[pi][:, None, None]
    off[mass[pi] <= 0.0] = 0.0
    return CentroidJacobians(diag, off, pi, pj)
