"""The coverage and docking laws and the control step (SPEC §3-4, paper eq 17-21).

Laws (each output is saturated per vehicle: a vector longer than the vehicle's speed limit is
scaled down to it, keeping its direction):

* ``paper``: u_i = p_i (kappa gamma |e_i|^2 + G_i) / (2 gamma), p_i = d_i / (|d_i|^2 + eps)
  (eq 17-18 with SPEC's gamma; with eps = 0 and no saturation dE_C/dt = -kappa E_C);
* ``shared-gain``: u_i = c d_i, c = (kappa E_C + sum_k G_k) / (2 gamma sum_k |d_k|^2)
  (exact exp(-kappa t) decay while unsaturated; 0 if every d_k vanishes);
* ``lloyd``: u_i = (kappa / 2)(T_i - x_i) (blended move-to-target; no decay guarantee);
* docking (eq 21): u_i = (kappa / 2)(x_Ei - x_i).

The switch (eq 20): a covering vehicle with v_i <= v_crit,i is switched to the docking law in the
same step and is not a generator; ``switched_to_docking`` reports it so the caller latches it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.common import fastpaths
from gcs.common.errors import GeometryError
from gcs.control.density import Density
from gcs.control.energy import CoverageTerms, alpha, coverage_terms, predicted_e_c_rate
from gcs.control.jacobians import CentroidJacobians, centroid_jacobians
from gcs.control.partition import Partition, compute_partition
from gcs.control.region import ConvexRegion

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
LawName = Literal["paper", "shared-gain", "lloyd"]
LAWS: tuple[str, ...] = ("paper", "shared-gain", "lloyd")


def saturate(velocities_m_s: ArrayLike, speed_limit_m_s: ArrayLike) -> FloatArray:
    """Scale each row of (N, 2) velocities down to its speed limit (N,) (or scalar), keeping direction."""
    u = np.array(velocities_m_s, dtype=np.float64)
    lim = np.broadcast_to(np.asarray(speed_limit_m_s, dtype=np.float64), u.shape[:-1])
    speed = np.linalg.norm(u, axis=-1)
    over = speed > lim
    scale = np.where(over, lim / np.where(over, speed, 1.0), 1.0)
    return u * scale[..., None]


def goto_velocity(
    pos_ned_m: ArrayLike, goal_ned_m: ArrayLike, kappa: float, speed_limit_m_s: ArrayLike
) -> FloatArray:
    """Bounded docking law toward any goal: sat((kappa / 2)(goal - pos), speed_limit); (2,) or (N, 2)."""
    p = np.asarray(pos_ned_m, dtype=np.float64)
    g = np.asarray(goal_ned_m, dtype=np.float64)
    return saturate(0.5 * kappa * (g - p), speed_limit_m_s)


def goto_velocity_scalar(
    pos_ned_m: tuple[float, float], goal_ned_m: tuple[float, float], kappa: float, speed_limit_m_s: float
) -> tuple[float, float]:
    """``goto_velocity`` for one vehicle on Python floats (the same operations, so the same bits);
    a fast path: with ``gcs.common.fastpaths`` off, ``goto_velocity`` itself."""
    if not fastpaths.ENABLED:
        north, east = goto_velocity(pos_ned_m, goal_ned_m, kappa, speed_limit_m_s).tolist()
        return north, east
    north = 0.5 * kappa * (goal_ned_m[0] - pos_ned_m[0])
    east = 0.5 * kappa * (goal_ned_m[1] - pos_ned_m[1])
    speed = math.sqrt(north * north + east * east)
    if speed > speed_limit_m_s:
        return north * (speed_limit_m_s / speed), east * (speed_limit_m_s / speed)
    return north, east


@dataclass(frozen=True)
class ControlParams:
    """Gains of the laws. ``eps`` regularises the paper law's denominator (eq 18)."""

    law: LawName = "lloyd"
    gamma: float = 1.0
    kappa: float = 1.0
    gamma_alpha: float = 10.0
    v_s_v: float = 11.0
    eps: float = 1e-3

    def __post_init__(self) -> None:
        if self.law not in LAWS:
            raise GeometryError(f"unknown control law {self.law!r}; choose one of {LAWS}")
        for name in ("gamma", "kappa", "gamma_alpha"):
            val = getattr(self, name)
            if not np.isfinite(val) or val <= 0.0:
                raise GeometryError(f"control parameter {name} must be > 0, got {val}")
        if not np.isfinite(self.eps) or self.eps < 0.0:
            raise GeometryError(f"control parameter eps must be >= 0, got {self.eps}")
        if not np.isfinite(self.v_s_v):
            raise GeometryError(f"control parameter v_s_v must be finite, got {self.v_s_v}")


@dataclass(frozen=True)
class ControlInputs:
    """One snapshot of the team (N vehicles; rows in a fixed vehicle order).

    positions_ned_m (N, 2); voltages_v (N,); voltage_slopes_v_s (N,) estimated dv/dt;
    access_points_ned_m (N, 2) x_Ei; covering (N,) bool: generators on the continuous law;
    docking (N,) bool: on the fail-safe docking law (eq 21), not generators; v_crit_v (N,);
    speed_limit_m_s (N,); region Q; density phi.
    """

    positions_ned_m: ArrayLike
    voltages_v: ArrayLike
    voltage_slopes_v_s: ArrayLike
    access_points_ned_m: ArrayLike
    covering: ArrayLike
    docking: ArrayLike
    v_crit_v: ArrayLike
    speed_limit_m_s: ArrayLike
    region: ConvexRegion
    density: Density


@dataclass(frozen=True)
class ControlStep:
    """The output of one control step (N rows, vehicle order of the inputs).

    velocities_ned_m_s (N, 2): commanded horizontal velocity (zero for vehicles neither covering
    nor docking); switched_to_docking (N,): covering with v <= v_crit (eq 20 applied now);
    e_c: E_C over generators (eq 6); e_d: E_D over docking vehicles (eq 22); alpha (N,);
    centroids_ned_m (N, 2), NaN for non-generators; ``cells``: per vehicle its (K_i, 2) cell or None;
    partition: the generators' Partition (None without generators), rows = ``generator_indices``;
    targets_ned_m (N, 2) T_i (NaN for non-generators); d_ned_m (N, 2) d_i (NaN for
    non-generators); de_c_dt_predicted: dE_C/dt of eq 13-16 for the commanded velocities;
    unbounded_speeds_m_s (N,): |u_i| before saturation; v_crit_v (N,) as given;
    jacobians: the generators' dC_i/dx_j blocks; terms: e_i, S_i, d_i, H_i, G_i (generator rows).
    """

    velocities_ned_m_s: FloatArray
    switched_to_docking: BoolArray
    e_c: float
    e_d: float
    alpha: FloatArray
    centroids_ned_m: FloatArray
    partition: Partition | None
    generator_indices: NDArray[np.intp]
    targets_ned_m: FloatArray
    d_ned_m: FloatArray
    de_c_dt_predicted: float
    unbounded_speeds_m_s: FloatArray
    v_crit_v: FloatArray
    jacobians: CentroidJacobians | None = field(default=None, repr=False)
    terms: CoverageTerms | None = field(default=None, repr=False)

    @cached_property
    def cells(self) -> list[FloatArray | None]:
        """Per vehicle its (K_i, 2) cell corners (read-only views), None for non-generators."""
        out: list[FloatArray | None] = [None] * len(self.velocities_ned_m_s)
        if self.partition is not None:
            verts, counts = self.partition.vertices_ned_m, self.partition.counts.tolist()
            for k, i in enumerate(self.generator_indices.tolist()):
                out[i] = verts[k, : counts[k]]
        return out


def _array(name: str, value: ArrayLike, shape: tuple[int, ...]) -> FloatArray:
    a: FloatArray = np.asarray(value, dtype=np.float64)
    if a.shape != shape:
        want = f"({shape[0]},)" if len(shape) == 1 else f"({shape[0]}, {shape[1]})"
        raise GeometryError(f"{name} must have shape {want}, got {a.shape}")
    return a


def _mask(name: str, value: ArrayLike, n: int) -> BoolArray:
    a: BoolArray = np.asarray(value, dtype=bool)
    if a.shape != (n,):
        raise GeometryError(f"{name} must have shape ({n},), got {a.shape}")
    return a


def _require_finite(named: dict[str, FloatArray]) -> None:
    """One finiteness check over every array; on failure, name the first bad one."""
    if np.isfinite(np.concatenate([a.ravel() for a in named.values()])).all():
        return
    for name, a in named.items():
        if not np.isfinite(a).all():
            raise GeometryError(f"{name} must be finite")


def _spread(n: int, rows: NDArray[np.intp], values: FloatArray) -> FloatArray:
    """(n, 2) with ``values`` (G, 2) at ``rows`` and NaN elsewhere."""
    out = np.full((n, 2), np.nan)
    out[rows] = values
    return out


def coverage_velocities(
    terms: CoverageTerms, params: ControlParams
) -> FloatArray:
    """Unsaturated continuous-law velocities (G, 2) of the generators for ``params.law``."""
    gamma, kappa = params.gamma, params.kappa
    e, d, gt = terms.errors_ned_m, terms.d_ned_m, terms.g_terms
    if params.law == "lloyd":
        return 0.5 * kappa * e
    if params.law == "paper":
        d2 = np.einsum("nk,nk->n", d, d)
        num = kappa * gamma * np.einsum("nk,nk->n", e, e) + gt
        denom = d2 + params.eps
        safe = np.where(denom > 0.0, denom, 1.0)
        p = np.where((denom > 0.0)[:, None], d / safe[:, None], 0.0)
        return np.asarray(p * (num / (2.0 * gamma))[:, None], dtype=np.float64)
    total_d2 = float(np.sum(d * d))
    if total_d2 <= 0.0:
        return np.zeros_like(d)
    c = (kappa * terms.e_c + float(gt.sum())) / (2.0 * gamma * total_d2)
    return c * d


def compute_step(inputs: ControlInputs, params: ControlParams) -> ControlStep:
    """One control step: partition, centroids, Jacobians, energy terms, laws, switch, saturation."""
    x = np.asarray(inputs.positions_ned_m, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 2:
        raise GeometryError(f"positions_ned_m must have shape (N, 2), got {x.shape}")
    n = len(x)
    v = _array("voltages_v", inputs.voltages_v, (n,))
    vdot = _array("voltage_slopes_v_s", inputs.voltage_slopes_v_s, (n,))
    xe = _array("access_points_ned_m", inputs.access_points_ned_m, (n, 2))
    v_crit = _array("v_crit_v", inputs.v_crit_v, (n,))
    limit = _array("speed_limit_m_s", inputs.speed_limit_m_s, (n,))
    _require_finite(
        {
            "positions_ned_m": x,
            "voltages_v": v,
            "voltage_slopes_v_s": vdot,
            "access_points_ned_m": xe,
            "v_crit_v": v_crit,
            "speed_limit_m_s": limit,
        }
    )
    covering = _mask("covering", inputs.covering, n)
    docking = _mask("docking", inputs.docking, n)
    if limit.min(initial=0.0) < 0.0:
        raise GeometryError("speed_limit_m_s must be >= 0")
    both = covering & docking
    if both.any():
        raise GeometryError(f"vehicles {np.nonzero(both)[0].tolist()} are marked both covering and docking")

    a = alpha(v, params.gamma_alpha, params.v_s_v)
    switched = covering & (v <= v_crit)
    gen_mask = covering & ~switched
    dock = docking | switched
    every = n > 0 and bool(gen_mask.all())  # the usual case: no index copies needed
    gen = np.arange(n) if every else np.nonzero(gen_mask)[0]

    u = np.zeros((n, 2))
    part: Partition | None = None
    jac: CentroidJacobians | None = None
    terms: CoverageTerms | None = None
    e_c = 0.0
    rate = 0.0
    if len(gen):
        xg, ag = (x, a) if every else (x[gen], a[gen])
        part = compute_partition(xg, inputs.region, inputs.density)
        jac = centroid_jacobians(part)
        terms = coverage_terms(
            xg,
            part.centroids_ned_m,
            jac,
            ag,
            params.gamma_alpha * ag * (1.0 - ag),  # alpha'(v) = gamma_alpha alpha (1 - alpha)
            vdot if every else vdot[gen],
            xe if every else xe[gen],
            params.gamma,
        )
        e_c = terms.e_c
        if every:
            u = coverage_velocities(terms, params)
            centroids, targets, d_out = part.centroids_ned_m, terms.targets_ned_m, terms.d_ned_m
        else:
            u[gen] = coverage_velocities(terms, params)
            centroids = _spread(n, gen, part.centroids_ned_m)
            targets = _spread(n, gen, terms.targets_ned_m)
            d_out = _spread(n, gen, terms.d_ned_m)
    else:
        centroids, targets, d_out = (np.full((n, 2), np.nan) for _ in range(3))
    e_d = 0.0
    if dock.any():
        to_base = xe[dock] - x[dock]
        u[dock] = 0.5 * params.kappa * to_base
        flat = to_base.ravel()
        e_d = params.gamma * float(flat @ flat)
    unbounded = np.sqrt(u[:, 0] * u[:, 0] + u[:, 1] * u[:, 1])
    # saturate: scale 1 where within the limit (x / x == 1 exactly), lim / |u| above it
    u *= (limit / np.maximum(np.maximum(unbounded, limit), 1e-300))[:, None]
    if terms is not None:
        rate = predicted_e_c_rate(terms, u if every else u[gen], params.gamma)
    return ControlStep(
        velocities_ned_m_s=u,
        switched_to_docking=switched,
        e_c=e_c,
        e_d=e_d,
        alpha=a,
        centroids_ned_m=centroids,
        partition=part,
        generator_indices=gen,
        targets_ned_m=targets,
        d_ned_m=d_out,
        de_c_dt_predicted=rate,
        unbounded_speeds_m_s=unbounded,
        v_crit_v=v_crit,
        jacobians=jac,
        terms=terms,
    )
