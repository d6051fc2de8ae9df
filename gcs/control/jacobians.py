"""Centroid Jacobians dC_i/dx_j by the boundary integrals of SPEC §2 (Cortes et al. 2004).

For Voronoi neighbours i, j sharing edge l_ij (d_ij = |x_j - x_i|):

    dM_i/dx_j = int_{l_ij} phi (x_j - q)^T / d_ij,   dL_i/dx_j = int_{l_ij} phi q (x_j - q)^T / d_ij
    dM_i/dx_i = sum_j int_{l_ij} phi (q - x_i)^T / d_ij,  dL_i/dx_i likewise with q (q - x_i)^T
    dC_i/dx_j = (dL_i/dx_j - C_i dM_i/dx_j) / M_i

Edges of Q and split edges between coincident generators contribute nothing. Line integrals are
closed form (exact) for the uniform density, otherwise Gauss-Legendre with 6 points on each of
``2**ceil(log2(length / length_scale))`` pieces of each shared edge.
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

_LINE_POINTS = 6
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
        for p in range(len(self.pair_i)):
            out[self.pair_i[p], :, self.pair_j[p], :] += self.off_diagonal[p]
        return out.reshape(2 * n, 2 * n)


def _edge_moments(
    a: FloatArray, b: FloatArray, density: Density
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """int phi, int phi q, int phi q q^T over segments a -> b (P, 2): (P,), (P, 2), (P, 2, 2)."""
    p = len(a)
    d = b - a
    length = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
    if isinstance(density, UniformDensity):
        # exact: the integrands are polynomials of degree <= 2 along the segment
        mid = 0.5 * (a + b)
        m1 = length[:, None] * mid
        m2 = (length / 6.0)[:, None, None] * (
            2.0 * a[:, :, None] * a[:, None, :]
            + 2.0 * b[:, :, None] * b[:, None, :]
            + a[:, :, None] * b[:, None, :]
            + b[:, :, None] * a[:, None, :]
        )
        return length, m1, m2
    else:
        scale = density.length_scale_m
        if math.isfinite(scale):
            # powers of two: few distinct buckets, each vectorised
            raw = np.maximum(length / scale, 1.0)
            pieces = np.minimum(2 ** np.ceil(np.log2(raw)), _MAX_PIECES).astype(np.intp)
        else:
            pieces = np.ones(p, dtype=np.intp)
        npts = _LINE_POINTS
    t0, w0 = gauss_legendre_01(npts)
    # all edges' points in one flat pass: edge e has pieces[e] * npts nodes
    per_edge = pieces * npts
    edge = np.repeat(np.arange(p), per_edge)
    start = np.cumsum(per_edge) - per_edge
    local = np.arange(len(edge)) - start[edge]
    piece, node = np.divmod(local, npts)
    inv_m = 1.0 / pieces[edge]
    t = (piece + t0[node]) * inv_m
    xs = a[edge, 0] + d[edge, 0] * t
    ys = a[edge, 1] + d[edge, 1] * t
    f = density.evaluate_xy(xs, ys)
    f *= w0[node] * inv_m * length[edge]
    fx = f * xs
    fy = f * ys
    m0: FloatArray = np.asarray(np.bincount(edge, weights=f, minlength=p), dtype=np.float64)
    m1 = np.stack(
        [np.bincount(edge, weights=fx, minlength=p), np.bincount(edge, weights=fy, minlength=p)],
        axis=1,
    )
    mxx = np.bincount(edge, weights=fx * xs, minlength=p)
    mxy = np.bincount(edge, weights=fx * ys, minlength=p)
    myy = np.bincount(edge, weights=fy * ys, minlength=p)
    m2 = np.stack([np.stack([mxx, mxy], axis=1), np.stack([mxy, myy], axis=1)], axis=1)
    return m0, m1, m2


def centroid_jacobians(part: Partition, density: Density | None = None) -> CentroidJacobians:
    """dC_i/dx_j for every generator and every directed neighbour pair of ``part``."""
    dens: Density = UniformDensity() if density is None else density
    n = part.n
    x = part.positions_ned_m
    pi, pj = part.pair_i, part.pair_j
    diag = np.zeros((n, 2, 2))
    if len(pi) == 0:
        return CentroidJacobians(diag, np.zeros((0, 2, 2)), pi, pj)
    # int phi dq, int phi q dq, int phi q q^T dq over each shared edge
    m0, m1, m2 = _edge_moments(part.edge_a_ned_m, part.edge_b_ned_m, dens)
    xi = x[pi]
    xj = x[pj]
    dx = xj - xi
    inv_d = 1.0 / np.sqrt(dx[:, 0] * dx[:, 0] + dx[:, 1] * dx[:, 1])
    # off-diagonal: dM_i/dx_j = (m0 x_j - m1)/d ; dL_i/dx_j = (m1 x_j^T - m2)/d
    dm_off = (m0[:, None] * xj - m1) * inv_d[:, None]
    dl_off = (m1[:, :, None] * xj[:, None, :] - m2) * inv_d[:, None, None]
    # diagonal contributions: dM_i/dx_i += (m1 - m0 x_i)/d ; dL_i/dx_i += (m2 - m1 x_i^T)/d
    dm_diag_p = (m1 - m0[:, None] * xi) * inv_d[:, None]
    dl_diag_p = (m2 - m1[:, :, None] * xi[:, None, :]) * inv_d[:, None, None]
    dm_diag = np.stack([np.bincount(pi, weights=dm_diag_p[:, k], minlength=n) for k in range(2)], axis=1)
    dl_diag = np.bincount(
        np.repeat(pi * 4, 4) + np.tile(np.arange(4), len(pi)), weights=dl_diag_p.ravel(), minlength=4 * n
    ).reshape(n, 2, 2)
    mass = part.masses
    safe = np.where(mass > 0.0, mass, 1.0)
    c = part.centroids_ned_m
    diag = (dl_diag - c[:, :, None] * dm_diag[:, None, :]) / safe[:, None, None]
    diag[mass <= 0.0] = 0.0
    off = (dl_off - c[pi][:, :, None] * dm_off[:, None, :]) / safe[pi][:, None, None]
    off[mass[pi] <= 0.0] = 0.0
    return CentroidJacobians(diag, off, pi, pj)
