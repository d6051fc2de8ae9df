"""Shared fixtures-as-functions for the control-core tests (imported by the test modules)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from gcs.control import (
    ControlInputs,
    ControlParams,
    ControlStep,
    ConvexRegion,
    GaussianMixtureDensity,
    compute_partition,
    compute_step,
)
from gcs.control.density import Density

FloatArray = NDArray[np.float64]

# the SPEC's default 3:2 rectangle (north 3.236 m, east 4.854 m)
RECT = ConvexRegion([[0.0, 0.0], [0.0, 4.854], [3.236, 4.854], [3.236, 0.0]])
PENTAGON = ConvexRegion([[0.0, 0.0], [4.0, 0.0], [5.5, 3.0], [2.5, 5.5], [-1.0, 3.0]])
RECT_GAUSS = GaussianMixtureDensity(
    [[1.0, 1.2], [2.4, 3.6]], [0.6, 0.9], [1.0, 0.7], floor=0.05
)
PENT_GAUSS = GaussianMixtureDensity(
    [[1.5, 1.5], [3.5, 3.0]], [0.8, 1.2], [1.0, 0.6], floor=0.05
)


def random_inside(
    region: ConvexRegion, n: int, rng: np.random.Generator, margin_m: float = 0.05
) -> FloatArray:
    """n points (n, 2) uniformly in Q at least ``margin_m`` from its boundary (rejection)."""
    lo = region.vertices_ned_m.min(axis=0)
    hi = region.vertices_ned_m.max(axis=0)
    out: list[FloatArray] = []
    while len(out) < n:
        p = rng.uniform(lo, hi)
        if region.signed_distance_m(p)[0] <= -margin_m:
            out.append(p)
    return np.array(out)


def fd_centroid_jacobian(
    x: FloatArray, region: ConvexRegion, density: Density, h_m: float
) -> FloatArray:
    """(2N, 2N) central finite differences of the stacked centroids with respect to positions."""
    n = len(x)
    out = np.zeros((2 * n, 2 * n))
    for k in range(2 * n):
        xp = x.ravel().copy()
        xm = x.ravel().copy()
        xp[k] += h_m
        xm[k] -= h_m
        cp = compute_partition(xp.reshape(n, 2), region, density).centroids_ned_m.ravel()
        cm = compute_partition(xm.reshape(n, 2), region, density).centroids_ned_m.ravel()
        out[:, k] = (cp - cm) / (2.0 * h_m)
    return out


def boundary_access_points(region: ConvexRegion, n: int) -> FloatArray:
    """n access points (n, 2) spread along Q's boundary (fractions of the perimeter)."""
    edges = region.edges
    lengths = np.linalg.norm(edges[:, 1] - edges[:, 0], axis=1)
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    pts = []
    for s in (np.arange(n) + 0.5) / n * cum[-1]:
        k = int(np.searchsorted(cum, s, side="right") - 1)
        t = (s - cum[k]) / lengths[k]
        pts.append(edges[k, 0] + t * (edges[k, 1] - edges[k, 0]))
    return np.array(pts)


@dataclass
class Team:
    """A simulated single-integrator team; ``run`` integrates the control law with RK4."""

    positions_ned_m: FloatArray
    voltages_v: FloatArray
    voltage_slopes_v_s: FloatArray
    access_points_ned_m: FloatArray
    v_crit_v: FloatArray
    speed_limit_m_s: FloatArray
    region: ConvexRegion
    density: Density
    covering: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool))
    docking: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool))

    def __post_init__(self) -> None:
        n = len(self.positions_ned_m)
        if len(self.covering) == 0:
            self.covering = np.ones(n, dtype=bool)
        if len(self.docking) == 0:
            self.docking = np.zeros(n, dtype=bool)

    def step_at(self, x: FloatArray, v: FloatArray, params: ControlParams) -> ControlStep:
        """The control step for positions x (N, 2) and voltages v (N,)."""
        return compute_step(
            ControlInputs(
                positions_ned_m=x,
                voltages_v=v,
                voltage_slopes_v_s=self.voltage_slopes_v_s,
                access_points_ned_m=self.access_points_ned_m,
                covering=self.covering,
                docking=self.docking,
                v_crit_v=self.v_crit_v,
                speed_limit_m_s=self.speed_limit_m_s,
                region=self.region,
                density=self.density,
            ),
            params,
        )

    def latch(self, step: ControlStep) -> None:
        """Apply eq 20's one-way switch as the caller must."""
        self.docking = self.docking | step.switched_to_docking
        self.covering = self.covering & ~step.switched_to_docking


@dataclass
class Trace:
    """Samples along a trajectory (one row per time)."""

    t_s: list[float] = field(default_factory=list)
    e_c: list[float] = field(default_factory=list)
    e_d: list[float] = field(default_factory=list)
    rate: list[float] = field(default_factory=list)
    ratio: list[float] = field(default_factory=list)
    max_unbounded_m_s: list[float] = field(default_factory=list)
    max_speed_m_s: list[float] = field(default_factory=list)
    max_cover_unbounded_m_s: list[float] = field(default_factory=list)
    positions: list[FloatArray] = field(default_factory=list)


def run(
    team: Team,
    params: ControlParams,
    dt_s: float,
    duration_s: float,
    stop_unbounded_m_s: float = np.inf,
    stop: Callable[[FloatArray], bool] | None = None,
) -> Trace:
    """Integrate x' = u (RK4), v' = slope (exact) for ``duration_s``; sample every step.

    Stops early once any unbounded speed exceeds ``stop_unbounded_m_s`` or ``stop(x)`` is true.
    """
    x = team.positions_ned_m.astype(np.float64).copy()
    v = team.voltages_v.astype(np.float64).copy()
    vd = team.voltage_slopes_v_s
    tr = Trace()
    t = 0.0
    steps = int(round(duration_s / dt_s))
    for _ in range(steps + 1):
        s1 = team.step_at(x, v, params)
        team.latch(s1)
        if np.any(s1.switched_to_docking):
            s1 = team.step_at(x, v, params)
        tr.t_s.append(t)
        tr.e_c.append(s1.e_c)
        tr.e_d.append(s1.e_d)
        tr.rate.append(s1.de_c_dt_predicted)
        tr.positions.append(x.copy())
        if s1.terms is not None:
            e = np.linalg.norm(s1.terms.errors_ned_m, axis=1)
            d = np.linalg.norm(s1.terms.d_ned_m, axis=1)
            tr.ratio.append(float(np.min(d / np.maximum(e, 1e-300))))
        else:
            tr.ratio.append(np.inf)
        tr.max_unbounded_m_s.append(float(s1.unbounded_speeds_m_s.max()))
        tr.max_speed_m_s.append(float(np.linalg.norm(s1.velocities_ned_m_s, axis=1).max()))
        gen = s1.generator_indices
        tr.max_cover_unbounded_m_s.append(
            float(s1.unbounded_speeds_m_s[gen].max()) if len(gen) else 0.0
        )
        if tr.max_unbounded_m_s[-1] > stop_unbounded_m_s or len(tr.t_s) > steps:
            break
        if stop is not None and stop(x):
            break
        k1 = s1.velocities_ned_m_s
        k2 = team.step_at(x + 0.5 * dt_s * k1, v + 0.5 * dt_s * vd, params).velocities_ned_m_s
        k3 = team.step_at(x + 0.5 * dt_s * k2, v + 0.5 * dt_s * vd, params).velocities_ned_m_s
        k4 = team.step_at(x + dt_s * k3, v + dt_s * vd, params).velocities_ned_m_s
        x = x + dt_s / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        v = v + dt_s * vd
        t += dt_s
    return tr


def check_rate_against_fd(tr: Trace, rel_tol: float, upto: int | None = None) -> float:
    """Assert predicted dE_C/dt (eq 13-16) matches central differences of E_C; return worst error."""
    e = np.array(tr.e_c[:upto])
    r = np.array(tr.rate[:upto])
    t = np.array(tr.t_s[:upto])
    assert len(e) >= 3
    fd = (e[2:] - e[:-2]) / (t[2:] - t[:-2])
    scale = np.maximum(np.abs(r[1:-1]), 1e-3 * np.abs(e[1:-1]) + 1e-12)
    err = np.abs(fd - r[1:-1]) / scale
    worst = float(err.max())
    assert worst <= rel_tol, f"dE_C/dt eq 13-16 vs finite difference: worst relative error {worst:.2e}"
    return worst
