"""Energy-aware weighting and the terms of the coverage energy E_C (SPEC §3, paper eq 6-16).

    alpha(v) = 1 / (1 + exp(-gamma_alpha (v - v_s)))       (eq 7, minus sign restored)
    g_i = alpha(v_i), h_i = 1 - g_i,  T_i = g_i C_i + h_i x_Ei,  e_i = T_i - x_i
    E_C = gamma sum_i |e_i|^2
    S_i = sum_{j in {i} u N_i} g_j (dC_j/dx_i)^T e_j,  d_i = e_i - S_i,  dE_C/dx_i = -2 gamma d_i
    H_i = e_i^T (C_i - x_Ei),  G_i = 2 gamma alpha'(v_i) v_i' H_i
    dE_C/dt = sum_i (-2 gamma d_i . u_i + G_i)                 (eq 13)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import expit

from gcs.control.jacobians import CentroidJacobians
from gcs.control.moments import RowSum

FloatArray = NDArray[np.float64]


def alpha(voltage_v: ArrayLike, gamma_alpha: float, v_s_v: float) -> FloatArray:
    """Sigmoid weight (N,) in (0, 1), increasing in voltage: 1 covers, 0 docks (eq 7)."""
    out: FloatArray = expit(gamma_alpha * (np.asarray(voltage_v, dtype=np.float64) - v_s_v))
    return out


def alpha_prime(voltage_v: ArrayLike, gamma_alpha: float, v_s_v: float) -> FloatArray:
    """d alpha / dv (N,) in 1/V: gamma_alpha alpha (1 - alpha)."""
    a = alpha(voltage_v, gamma_alpha, v_s_v)
    return gamma_alpha * a * (1.0 - a)


@dataclass(frozen=True)
class CoverageTerms:
    """The per-generator terms of E_C, all over the G generators (rows in generator order).

    targets_ned_m (G, 2) T_i; errors_ned_m (G, 2) e_i; s_ned_m (G, 2) S_i; d_ned_m (G, 2) d_i;
    h_m2 (G,) H_i; g_terms (G,) G_i (1/s, E_C units); e_c = E_C.
    """

    targets_ned_m: FloatArray
    errors_ned_m: FloatArray
    s_ned_m: FloatArray
    d_ned_m: FloatArray
    h_m2: FloatArray
    g_terms: FloatArray
    e_c: float


def coverage_terms(
    positions_ned_m: FloatArray,
    centroids_ned_m: FloatArray,
    jacobians: CentroidJacobians,
    weights_g: FloatArray,
    weight_slopes_per_v: FloatArray,
    voltage_slopes_v_s: FloatArray,
    access_points_ned_m: FloatArray,
    gamma: float,
) -> CoverageTerms:
    """E_C and its gradient and voltage terms for generators (G, 2) with weights g = alpha(v) (G,).

    ``weight_slopes_per_v`` is alpha'(v_i) (G,), ``voltage_slopes_v_s`` the estimate of v_i' (G,).
    """
    x = positions_ned_m
    c = centroids_ned_m
    g = weights_g
    xe = access_points_ned_m
    targets = g[:, None] * c + (1.0 - g)[:, None] * xe
    e = targets - x
    flat = e.ravel()
    e_c = gamma * float(flat @ flat)
    # S_i = g_i D_i^T e_i + sum over pairs (j, i): g_j (dC_j/dx_i)^T e_j
    ge = g[:, None] * e
    s = np.matmul(ge[:, None, :], jacobians.diagonal)[:, 0, :]
    if len(jacobians.pair_i):
        contrib = np.matmul(ge[jacobians.pair_i][:, None, :], jacobians.off_diagonal)[:, 0, :]
        s += RowSum(jacobians.pair_j, len(x))(contrib)
    d = e - s
    ce = c - xe
    h = e[:, 0] * ce[:, 0] + e[:, 1] * ce[:, 1]
    g_terms = 2.0 * gamma * weight_slopes_per_v * voltage_slopes_v_s * h
    return CoverageTerms(targets, e, s, d, h, g_terms, e_c)


def predicted_e_c_rate(terms: CoverageTerms, velocities_ned_m_s: FloatArray, gamma: float) -> float:
    """dE_C/dt (1/s) from eq 13-16 for generator velocities (G, 2)."""
    return -2.0 * gamma * float(terms.d_ned_m.ravel() @ velocities_ned_m_s.ravel()) + float(terms.g_terms.sum())
