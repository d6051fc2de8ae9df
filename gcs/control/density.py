"""Density functions phi(q) > 0 over the mission region, and the quadrature used to integrate them.

Every density has ``evaluate(points_ned_m (M, 2)) -> (M,)``, ``evaluate_xy(north, east)`` and a
``length_scale_m``: the length over which it varies (infinite for the uniform density; the
smallest sigma for a Gaussian mixture; the cell size for a grid). Cell and edge moments of the
uniform density and of Gaussian mixtures are closed forms (``gcs.control.moments``); any other
density (the grid) uses ``triangle_rule``: fan triangles of each cell, each split ``4**level``
times until its sub-triangles are at most 4 length scales across, with an n x n Gauss-Legendre
rule on the collapsed square of each sub-triangle (n = 3..8 by sub-triangle size; see
``partition._rule_choice``). For the grid density this is high-order quadrature of the bilinear
field, not exact integration: its kinks at cell-centre lines limit the accuracy (tests:
Jacobians vs differences to ~3e-4).

Grid files are read by ``gcs.config.files.read_density_grid``; ``GridDensity`` takes the arrays.
"""

from __future__ import annotations

import math
from functools import cache
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.common.errors import GeometryError

FloatArray = NDArray[np.float64]


class Density(Protocol):
    """What the partition needs of a density."""

    @property
    def length_scale_m(self) -> float:
        """Length over which phi varies; ``math.inf`` for a constant density."""
        ...

    def evaluate(self, points_ned_m: FloatArray) -> FloatArray:
        """phi at points (M, 2) -> (M,)."""
        ...

    def evaluate_xy(self, north_m: FloatArray, east_m: FloatArray) -> FloatArray:
        """phi at points given as two same-shape coordinate arrays -> that shape."""
        ...


class UniformDensity:
    """phi(q) = 1 on Q. Cell moments are exact polygon moments."""

    length_scale_m: float = math.inf

    def evaluate(self, points_ned_m: ArrayLike) -> FloatArray:
        """(M,) ones for points (M, 2)."""
        p = np.asarray(points_ned_m, dtype=np.float64)
        return np.ones(p.shape[:-1])

    def evaluate_xy(self, north_m: FloatArray, east_m: FloatArray) -> FloatArray:
        """Ones shaped like the coordinate arrays."""
        return np.ones(np.shape(north_m))

    def __repr__(self) -> str:
        return "UniformDensity()"


class GaussianMixtureDensity:
    """phi(q) = floor + sum_k w_k exp(-|q - c_k|^2 / (2 sigma_k^2)) (unnormalised bumps).

    Parameters
    ----------
    centres_ned_m : (K, 2) float
    sigmas_m : (K,) float, > 0
    weights : (K,) float, >= 0 (peak heights above the floor)
    floor : float >= 0; phi must be positive on Q, so floor > 0 unless the bumps cover Q.
    """

    def __init__(
        self,
        centres_ned_m: ArrayLike,
        sigmas_m: ArrayLike,
        weights: ArrayLike,
        floor: float = 0.0,
    ) -> None:
        c = np.array(centres_ned_m, dtype=np.float64)
        s = np.array(sigmas_m, dtype=np.float64).reshape(-1)
        w = np.array(weights, dtype=np.float64).reshape(-1)
        if c.ndim != 2 or c.shape[1] != 2 or c.shape[0] == 0:
            raise GeometryError(f"Gaussian centres must have shape (K, 2), K >= 1, got {c.shape}")
        k = c.shape[0]
        if s.shape != (k,) or w.shape != (k,):
            raise GeometryError(
                f"Gaussian sigmas and weights must have shape ({k},), got {s.shape} and {w.shape}"
            )
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(s)) and np.all(np.isfinite(w))):
            raise GeometryError("Gaussian parameters must be finite")
        if np.any(s <= 0.0):
            raise GeometryError("Gaussian sigmas must be > 0")
        if np.any(w < 0.0):
            raise GeometryError("Gaussian weights must be >= 0")
        if not math.isfinite(floor) or floor < 0.0:
            raise GeometryError(f"density floor must be finite and >= 0, got {floor}")
        if floor == 0.0 and not np.any(w > 0.0):
            raise GeometryError("density is identically zero (all weights 0 and floor 0)")
        for arr in (c, s, w):
            arr.setflags(write=False)
        self.centres_ned_m = c
        self.sigmas_m = s
        self.weights = w
        self.floor = float(floor)
        self._neg_inv2s2: list[float] = (-1.0 / (2.0 * s * s)).tolist()
        # constants of the closed-form moments (gcs.control.moments)
        k = len(s)
        self.centres_complex = c[:, 0] + 1j * c[:, 1]
        self.inv_sigmas = 1.0 / s
        self.sum_with_centres = np.concatenate([np.ones((k, 1)), c], axis=1)  # (K, 3)
        self.sum_pairs = np.kron(np.eye(2), np.ones((k, 1)))  # (2K, 2): sums each K-block
        self.weight_sigmas = w * s
        self.mass_scales = 2.0 * math.pi * s * s * w  # integral of each bump over the plane
        self.total_bump_mass = float(self.mass_scales.sum())
        self.ones = np.ones(k)
        frozen: tuple[NDArray[np.generic], ...] = (
            self.ones,
            self.centres_complex, self.inv_sigmas, self.sum_with_centres, self.sum_pairs,
            self.weight_sigmas, self.mass_scales,
        )
        for frozen_arr in frozen:
            frozen_arr.setflags(write=False)

    @property
    def length_scale_m(self) -> float:
        """Smallest sigma (m)."""
        return float(self.sigmas_m.min())

    def evaluate(self, points_ned_m: ArrayLike) -> FloatArray:
        """phi at points (..., 2) -> (...)."""
        p = np.asarray(points_ned_m, dtype=np.float64)
        return self.evaluate_xy(np.ascontiguousarray(p[..., 0]), np.ascontiguousarray(p[..., 1]))

    def evaluate_xy(self, north_m: FloatArray, east_m: FloatArray) -> FloatArray:
        """phi at points given as two same-shape coordinate arrays -> that shape."""
        out = np.full(np.shape(north_m), self.floor)
        for (cn, ce), a, w in zip(self.centres_ned_m.tolist(), self._neg_inv2s2, self.weights.tolist()):
            dn = north_m - cn
            de = east_m - ce
            dn *= dn
            de *= de
            dn += de
            dn *= a
            np.exp(dn, out=dn)
            dn *= w
            out += dn
        return out

    def __repr__(self) -> str:
        return (
            f"GaussianMixtureDensity({self.centres_ned_m.tolist()}, {self.sigmas_m.tolist()}, "
            f"{self.weights.tolist()}, floor={self.floor})"
        )


class GridDensity:
    """A density sampled on a regular grid, bilinearly interpolated (continuous, piecewise bilinear).

    ``values[r, c]`` is phi at the cell centre ``origin_ned_m + ((r + 0.5) cell_m, (c + 0.5) cell_m)``.
    Between centres phi is bilinear; beyond the outermost centres it is held at the edge value.
    Moments over cells are by high-order quadrature on sub-triangles no larger than ``cell_m``
    (not exact: the bilinear kinks at grid lines limit the accuracy to a small fraction of a cell).
    """

    def __init__(self, origin_ned_m: ArrayLike, cell_m: float, values: ArrayLike) -> None:
        o = np.array(origin_ned_m, dtype=np.float64).reshape(-1)
        v = np.array(values, dtype=np.float64)
        if o.shape != (2,) or not np.all(np.isfinite(o)):
            raise GeometryError(f"grid origin must be 2 finite numbers, got {o.tolist()}")
        if not math.isfinite(cell_m) or cell_m <= 0.0:
            raise GeometryError(f"grid cell size must be > 0, got {cell_m}")
        if v.ndim != 2 or v.shape[0] < 1 or v.shape[1] < 1:
            raise GeometryError(f"grid values must have shape (H, W), got {v.shape}")
        if not np.all(np.isfinite(v)) or np.any(v <= 0.0):
            raise GeometryError("grid values must be finite and > 0")
        o.setflags(write=False)
        v.setflags(write=False)
        self.origin_ned_m = o
        self.cell_m = float(cell_m)
        self.values = v

    @property
    def length_scale_m(self) -> float:
        """The grid cell size (m)."""
        return self.cell_m

    def evaluate(self, points_ned_m: ArrayLike) -> FloatArray:
        """Bilinear phi at points (..., 2) -> (...)."""
        p = np.asarray(points_ned_m, dtype=np.float64)
        return self.evaluate_xy(p[..., 0], p[..., 1])

    def evaluate_xy(self, north_m: FloatArray, east_m: FloatArray) -> FloatArray:
        """Bilinear phi at points given as two same-shape coordinate arrays -> that shape."""
        h, w = self.values.shape
        fr = np.clip((north_m - self.origin_ned_m[0]) / self.cell_m - 0.5, 0.0, h - 1.0)
        fc = np.clip((east_m - self.origin_ned_m[1]) / self.cell_m - 0.5, 0.0, w - 1.0)
        r0 = np.minimum(np.floor(fr).astype(np.intp), max(h - 2, 0))
        c0 = np.minimum(np.floor(fc).astype(np.intp), max(w - 2, 0))
        r1 = np.minimum(r0 + 1, h - 1)
        c1 = np.minimum(c0 + 1, w - 1)
        tr = fr - r0
        tc = fc - c0
        v = self.values
        top = v[r0, c0] * (1.0 - tc) + v[r0, c1] * tc
        bot = v[r1, c0] * (1.0 - tc) + v[r1, c1] * tc
        return np.asarray(top * (1.0 - tr) + bot * tr, dtype=np.float64)

    def __repr__(self) -> str:
        return f"GridDensity({self.origin_ned_m.tolist()}, {self.cell_m}, values{self.values.shape})"


# --------------------------------------------------------------------------- quadrature rules
@cache
def gauss_legendre_01(n: int) -> tuple[FloatArray, FloatArray]:
    """n-point Gauss-Legendre nodes (n,) and weights (n,) on [0, 1] (weights sum to 1)."""
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (x + 1.0), 0.5 * w


@cache
def triangle_rule(n: int, level: int) -> tuple[FloatArray, FloatArray]:
    """Composite rule on the reference triangle: barycentric coefficients (P, 3), weights (P,).

    A point is ``coef @ [A, B, C]``; weights sum to 1 (multiply by the triangle area).
    ``n`` x ``n`` collapsed-square Gauss-Legendre on each of ``4**level`` sub-triangles.
    """
    t, wt = gauss_legendre_01(n)
    uu, vv = np.meshgrid(t, t, indexing="ij")
    u = uu.ravel()
    v = vv.ravel()
    base_w = (np.outer(wt, wt).ravel() * u) * 2.0
    base = np.stack([1.0 - u, u * (1.0 - v), u * v], axis=1)
    tris = [np.eye(3)]
    for _ in range(level):
        nxt = []
        for tri in tris:
            a, b, c = tri
            ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
            nxt += [np.array(x) for x in ([a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca])]
        tris = nxt
    coef = np.concatenate([base @ tri for tri in tris], axis=0)
    w = np.tile(base_w, len(tris)) / len(tris)
    coef.setflags(write=False)
    w.setflags(write=False)
    return coef, w


@cache
def triangle_rule_t(n: int, level: int) -> tuple[FloatArray, FloatArray]:
    """``triangle_rule`` with the coefficients transposed and contiguous: (3, P), weights (P,)."""
    coef, w = triangle_rule(n, level)
    coef_t = np.ascontiguousarray(coef.T)
    coef_t.setflags(write=False)
    return coef_t, w
