"""Centroid Jacobians dC_i/dx_j by the boundary integrals of SPEC §2 (Cortes et al. 2004).

For Voronoi neighbours i, j sharing edge l_ij (d_ij = |x_j - x_i|):

    dM_i/dx_j = int_{l_ij} phi (x_j - q)^T / d_ij,   dL_i/dx_j = int_{l_ij} phi q (x_j - q)^T / d_ij
    dM_i/dx_i = sum_j int_{l_ij} phi (q - x_i)^T / d_ij,  dL_i/dx_i likewise with q (q - x_i)^T
    dC_i/dx_j = (dL_i/dx_j - C_i dM_i/dx_j) / M_i

Edges of Q and split edges between coincident generators contribute nothing. Line integrals are
closed form (exact) for the uniform density and Gaussian mixtures (``gcs.control.moments``),
otherwise Gauss-Legendre with 6 points on each of ``2**ceil(log2(length / length_scale))`` pieces
of each shared edge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs.control.density import Density
from gcs.control.moments import RowSum, segment_moments
from gcs.control.partition import Partition

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]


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
            return np.array(self.diagonal[i], dtype=np.float64)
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


def centroid_jacobians(part: Partition, density: Density | None = None) -> CentroidJacobians:
    """dC_i/dx_j for every generator and every directed neighbour pair of ``part``.

    ``density`` defaults to the partition's own (the one its centroids are of).
    """
    n = part.n
    x = part.positions_ned_m
    pi, pj = part.pair_i, part.pair_j
    diag = np.zeros((n, 2, 2))
    if len(pi) == 0:
        return CentroidJacobians(diag, np.zeros((0, 2, 2)), pi, pj)
    # the density's moments along each shared edge, q = start + u tau
    if density is None or density is part.density:
        em = part.shared_edge_moments
    else:
        em = segment_moments(part.edge_a_ned_m, part.edge_b_ned_m, density)
    # centroid-relative form: dC_i/dx_j = int phi (q - C_i)(x_j - q)^T / (d M_i) and the diagonal
    # part int phi (q - C_i)(q - x_i)^T / (d M_i); with q - C_i = r0 + u tau, x_j - q = rj - u tau,
    # q - x_i = ri + u tau and A = n0 r0 + n1 tau, B = n1 r0 + n2 tau:
    #   off = A rj^T - B tau^T,  diag part = A ri^T + B tau^T
    xi = x[pi]
    xj = x[pj]
    start, tau = em.start_ned_m, em.tau
    r0 = start - part.centroids_ned_m[pi]
    n0, n1, n2 = em.n0[:, None], em.n1[:, None], em.n2[:, None]
    big_a = n0 * r0 + n1 * tau
    big_b = n1 * r0 + n2 * tau
    dx = xj - xi
    mass = part.masses
    inv_m = np.divide(1.0, mass, out=np.zeros(n), where=mass > 0.0)
    scale = (inv_m[pi] / np.sqrt(dx[:, 0] * dx[:, 0] + dx[:, 1] * dx[:, 1]))[:, None, None]
    bt = big_b[:, :, None] * tau[:, None, :]
    off = (big_a[:, :, None] * (xj - start)[:, None, :] - bt) * scale
    per_pair = (big_a[:, :, None] * (start - xi)[:, None, :] + bt) * scale
    diag = RowSum(pi, n)(per_pair.reshape(-1, 4)).reshape(n, 2, 2)
    return CentroidJacobians(diag, off, pi, pj)
