"""Moments of polygons and segments under a density: exact for the uniform density and Gaussian
mixtures, quadrature for any other.

Polygons come as flat CCW edges: edge e of polygon ``owner[e]`` runs from ``a[e]`` to ``b[e]``.
Points are handled as complex numbers ``north + 1j * east`` inside this module (one complex
product gives both the along-edge and the across-edge coordinate). For one bump
rho(q) = w exp(-|q - c|^2 / (2 s^2)), in normalised coordinates A = (a - c) / s, tau the unit edge
direction, t_a = A . tau, t_b = t_a + |b - a| / s and h = A x tau (signed distance of the edge's
line from c):

* mass: each edge adds the standard-normal measure of the triangle (c, a, b),
  dphi / (2 pi) - [T(h, t_b / h) - T(h, t_a / h)] with Owen's T function, times 2 pi s^2 w.
  The angle terms of a closed polygon sum to its winding number about c, which is snapped to the
  integer so that a cell far from the bump keeps full relative accuracy;
* first moment: int (q - c) rho dA = -s^2 int_boundary rho n ds (divergence theorem, since
  grad rho = -(q - c) rho / s^2), and rho along a line is a 1-D Gaussian (erf / erfc);
* segment moments int rho, int rho q, int rho q q^T: the t^0, t^1, t^2 Gaussian integrals.

The uniform parts are shoelace polygon moments and the closed forms of polynomials on a segment.
Accuracy: rounding level, except that Owen's T is accurate to ~1e-16 absolute, so a cell holding
a tiny fraction f of the bumps' total (possible only with no floor) would have a mass good to only
~1e-16 / f relative; ``gcs.control.partition`` computes such cells (f < 1e-8) by quadrature.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.special import erfc, owens_t

from gcs.control.density import (
    Density,
    GaussianMixtureDensity,
    UniformDensity,
    gauss_legendre_01,
)

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]
IntArray = NDArray[np.intp]

_SQRT_HALF = math.sqrt(0.5)
_SQRT_HALF_PI = math.sqrt(0.5 * math.pi)
_TWO_PI = 2.0 * math.pi
_WINDING_SNAP = 1e-9  # rounding of the angle sum is ~1e-12 (twin edges' corners differ by ~1e-12 m)
_DENSE_MAX = 20_000
_LINE_POINTS = 6
_MAX_PIECES = 64


class RowSum:
    """Signed sums of rows into n groups: ``RowSum(targets, n)(cols) -> (n, m)`` for cols (R, m).

    Entry e adds ``signs[e] * cols[sources[e]]`` to group ``targets[e]`` (sources default to
    ``arange(len(targets))``, signs to 1; no (target, source) pair may repeat). Small problems
    use one matmul with a dense incidence matrix; above ``_DENSE_MAX`` entries one ``bincount``
    over every column at once.
    """

    def __init__(
        self,
        targets: IntArray,
        n: int,
        sources: IntArray | None = None,
        signs: FloatArray | None = None,
        rows: int | None = None,
    ) -> None:
        self.n = n
        self.targets = targets
        self.sources = np.arange(len(targets)) if sources is None else sources
        self.signs = signs
        self.rows = len(targets) if rows is None else rows
        self._dense: FloatArray | None = None
        if n * self.rows <= _DENSE_MAX:
            self._dense = np.zeros((n, self.rows))
            self._dense[targets, self.sources] = 1.0 if signs is None else signs

    def __call__(self, cols: FloatArray) -> FloatArray:
        if self._dense is not None:
            out: FloatArray = self._dense @ cols
            return out
        m = cols.shape[1]
        picked = cols[self.sources]
        if self.signs is not None:
            picked = picked * self.signs[:, None]
        index = (self.targets[:, None] * m + np.arange(m)[None, :]).ravel()
        sums: FloatArray = np.bincount(index, weights=picked.ravel(), minlength=self.n * m).astype(np.float64)
        return sums.reshape(self.n, m)


@dataclass(frozen=True)
class EdgeMoments:
    """Moments of phi along P segments in each segment's own frame: q = start + u tau, u in [0, L].

    start_ned_m (P, 2); tau (P, 2) unit direction (0 for a zero-length segment);
    n0, n1, n2 (P,): int phi du, int phi u du, int phi u^2 du.
    """

    start_ned_m: FloatArray
    tau: FloatArray
    n0: FloatArray
    n1: FloatArray
    n2: FloatArray

    def take(self, rows: IntArray) -> EdgeMoments:
        """The moments of a subset (or a re-indexing) of the segments."""
        return EdgeMoments(
            self.start_ned_m[rows], self.tau[rows], self.n0[rows], self.n1[rows], self.n2[rows]
        )

    def global_moments(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """int phi (P,), int phi q (P, 2), int phi q q^T (P, 2, 2) in the mission frame."""
        a, t = self.start_ned_m, self.tau
        m1 = self.n0[:, None] * a + self.n1[:, None] * t
        m2 = (
            self.n0[:, None, None] * a[:, :, None] * a[:, None, :]
            + self.n1[:, None, None] * (a[:, :, None] * t[:, None, :] + t[:, :, None] * a[:, None, :])
            + self.n2[:, None, None] * t[:, :, None] * t[:, None, :]
        )
        return self.n0.copy(), m1, m2


def _directions(a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Unit directions (P, 2) (0 for zero length) and lengths (P,) of segments a -> b."""
    d = b - a
    length = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
    return d / np.maximum(length, 1e-300)[:, None], length


# --------------------------------------------------------------------------- uniform
def uniform_polygon_moments(
    owner: IntArray, a: FloatArray, b: FloatArray, n: int, by_owner: RowSum | None = None
) -> tuple[FloatArray, FloatArray]:
    """Area (n,) and first moment (n, 2) of polygons given by flat CCW edges (E,), (E, 2), (E, 2).

    ``by_owner`` is ``RowSum(owner, n)`` when the caller already has it.
    """
    cols = np.empty((len(owner), 3))
    _shoelace_columns(a, b, cols)
    sums = (RowSum(owner, n) if by_owner is None else by_owner)(cols)
    return 0.5 * sums[:, 0], sums[:, 1:] / 6.0


def _shoelace_columns(a: FloatArray, b: FloatArray, out: FloatArray) -> None:
    """Per edge a -> b into out (E, 3): a x b, (a + b) (a x b); a polygon's sums of these are
    twice its area and six times its first moment."""
    cross = np.multiply(a[:, 0], b[:, 1], out=out[:, 0])
    cross -= b[:, 0] * a[:, 1]
    np.multiply(a + b, cross[:, None], out=out[:, 1:])


def uniform_segment_moments(a: FloatArray, b: FloatArray) -> EdgeMoments:
    """Local moments of phi = 1 on segments a -> b (P, 2): L, L^2 / 2, L^3 / 3."""
    tau, length = _directions(a, b)
    return EdgeMoments(a, tau, length, 0.5 * length * length, length * length * length / 3.0)


# --------------------------------------------------------------------------- Gaussian bumps
def _as_complex(p: FloatArray) -> ComplexArray:
    """(E, 2) points as (E,) complex north + 1j east (a view when p is C-contiguous)."""
    if p.flags.c_contiguous:
        out: ComplexArray = p.view(np.complex128)[:, 0]
        return out
    return p[:, 0] + 1j * p[:, 1]


def _bump_terms(
    a: FloatArray, b: FloatArray, density: GaussianMixtureDensity
) -> tuple[ComplexArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Per segment a -> b (E, 2) and bump (E, K): tau (E,) complex, length (E,), t_a, t_b, h,
    i0 = int_{t_a}^{t_b} exp(-t^2 / 2) dt, and g = w s exp(-h^2 / 2) (so int rho_k ds = g i0)."""
    za = _as_complex(a)
    d = _as_complex(b) - za
    length = np.abs(d)
    # a zero-length edge gets tau = 0, so t_a = t_b = h = 0: it adds nothing anywhere below
    tau = d / np.maximum(length, 1e-300)
    inv_s = density.inv_sigmas
    rel = (za[:, None] - density.centres_complex[None, :]) * (np.conj(tau)[:, None] * inv_s[None, :])
    ta = rel.real.copy()
    h = -rel.imag
    tb = ta + length[:, None] * inv_s[None, :]
    # erf(tb / sqrt 2) - erf(ta / sqrt 2) through erfc on the side away from 0 (no cancellation)
    sgn = np.copysign(_SQRT_HALF, ta + tb)
    i0 = (_SQRT_HALF_PI / _SQRT_HALF) * sgn * (erfc(sgn * ta) - erfc(sgn * tb))
    g = np.exp(-0.5 * h * h) * density.weight_sigmas[None, :]
    return tau, length, ta, tb, h, i0, g


def _segment_sums(
    a: FloatArray,
    tau: ComplexArray,
    length: FloatArray,
    ta: FloatArray,
    tb: FloatArray,
    i0: FloatArray,
    g: FloatArray,
    density: GaussianMixtureDensity,
) -> EdgeMoments:
    """Local moments of phi (floor included) on segments from their bump terms."""
    s = density.sigmas_m
    ea = np.exp(-0.5 * ta * ta)
    eb = np.exp(-0.5 * tb * tb)
    # with u = s (t - t_a) metres from a along tau: int rho u^p ds for p = 0, 1, 2 (P, K) each
    w0 = g * i0
    st = ta * s[None, :]
    w1 = (ea - eb) * g * s[None, :]  # int rho s t ds
    w2 = (ta * ea - tb * eb + i0) * g * (s * s)[None, :]  # int rho (s t)^2 ds
    per_bump = np.empty((3,) + ta.shape)
    per_bump[0] = w0
    np.subtract(w1, st * w0, out=per_bump[1])
    np.subtract(w2, st * (2.0 * w1 - st * w0), out=per_bump[2])
    n0, n1, n2 = (per_bump.reshape(-1, ta.shape[1]) @ density.ones).reshape(3, -1)
    if density.floor > 0.0:
        # int_0^L u^p du = L^(p+1) / (p+1)
        fl = density.floor * length
        n0 += fl
        n1 += (0.5 * length) * fl
        n2 += (length * length / 3.0) * fl
    return EdgeMoments(a, tau.view(np.float64).reshape(-1, 2), n0, n1, n2)


def gaussian_segment_moments(
    a: FloatArray, b: FloatArray, density: GaussianMixtureDensity
) -> EdgeMoments:
    """Local moments of a Gaussian mixture (floor included) on segments a -> b (P, 2)."""
    tau, length, ta, tb, _, i0, g = _bump_terms(a, b, density)
    return _segment_sums(a, tau, length, ta, tb, i0, g, density)


def gaussian_polygon_moments(
    a: FloatArray,
    b: FloatArray,
    by_owner: RowSum,
    density: GaussianMixtureDensity,
    with_segments: bool = False,
) -> tuple[FloatArray, FloatArray, EdgeMoments | None]:
    """Mass (n,) and first moment (n, 2) of ``density`` (floor included) over polygons whose CCW
    edges a -> b (E, 2) are summed into polygons by ``by_owner``; with ``with_segments``, also
    every edge's ``gaussian_segment_moments`` from the same terms (else None)."""
    tau, length, ta, tb, h, i0, g = _bump_terms(a, b, density)
    e, k = ta.shape
    cols = np.empty((e, 4 * k + 3))
    # angle subtended at c (0 for a zero-length edge)
    dphi = cols[:, :k]
    np.arctan2(h * (tb - ta), ta * tb + h * h, out=dphi)
    # Owen's T part; an edge on a line through c (h = 0) bounds no area: its part is dphi / 2 pi
    # (|h| below 1e-300 counts as 0, so that t / h cannot overflow)
    zero_h = np.abs(h) < 1e-300
    h_safe = np.where(zero_h, 1.0, h)
    both = owens_t(h_safe, np.stack([tb, ta]) / h_safe)
    t_part = cols[:, k : 2 * k]
    np.subtract(both[0], both[1], out=t_part)
    t_part[zero_h] = dphi[zero_h] * (1.0 / _TWO_PI)
    # flux of rho_k through each edge times s_k^2, along the outward normal (tau_e, -tau_n)
    flux = g * i0 * (density.sigmas_m**2)[None, :]
    np.multiply(flux, tau.imag[:, None], out=cols[:, 2 * k : 3 * k])
    np.multiply(flux, -tau.real[:, None], out=cols[:, 3 * k : 4 * k])
    _shoelace_columns(a, b, cols[:, 4 * k :])  # the floor
    sums = by_owner(cols)  # (n, 4K + 3)
    turns = sums[:, :k] * (1.0 / _TWO_PI)
    snapped = np.rint(turns)
    winding = np.where(np.abs(turns - snapped) <= _WINDING_SNAP, snapped, turns)
    mass_k = (winding - sums[:, k : 2 * k]) * density.mass_scales[None, :]
    # (n, 3): [sum_k M_k, sum_k M_k c_k - flux_k] plus the floor
    out = mass_k @ density.sum_with_centres
    out[:, 1:] -= sums[:, 2 * k : 4 * k] @ density.sum_pairs
    fl = density.floor
    out[:, 0] += (0.5 * fl) * sums[:, 4 * k]
    out[:, 1:] += (fl / 6.0) * sums[:, 4 * k + 1 :]
    seg = _segment_sums(a, tau, length, ta, tb, i0, g, density) if with_segments else None
    return out[:, 0], out[:, 1:], seg


# --------------------------------------------------------------------------- dispatch
def segment_moments(a: FloatArray, b: FloatArray, density: Density) -> EdgeMoments:
    """Local moments of phi on segments a -> b (P, 2) (see ``EdgeMoments``).

    Exact for the uniform density and Gaussian mixtures; otherwise Gauss-Legendre with 6 points
    on each of ``2**ceil(log2(length / length_scale))`` pieces of each segment.
    """
    if isinstance(density, UniformDensity):
        return uniform_segment_moments(a, b)
    if isinstance(density, GaussianMixtureDensity):
        return gaussian_segment_moments(a, b, density)
    return quadrature_segment_moments(a, b, density)


def quadrature_segment_moments(a: FloatArray, b: FloatArray, density: Density) -> EdgeMoments:
    """``segment_moments`` by composite Gauss-Legendre (any density)."""
    p = len(a)
    tau, length = _directions(a, b)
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
    u = (piece + t0[node]) * inv_m * length[edge]
    f = density.evaluate_xy(a[edge, 0] + tau[edge, 0] * u, a[edge, 1] + tau[edge, 1] * u)
    f *= w0[node] * inv_m * length[edge]
    fu = f * u
    n0: FloatArray = np.bincount(edge, weights=f, minlength=p).astype(np.float64)
    n1: FloatArray = np.bincount(edge, weights=fu, minlength=p).astype(np.float64)
    n2: FloatArray = np.bincount(edge, weights=fu * u, minlength=p).astype(np.float64)
    return EdgeMoments(a, tau, n0, n1, n2)
