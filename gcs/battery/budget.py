"""Travel-time budgets and the critical voltage (eq 23-24, SPEC §4), pure numpy.

- ``travel_time_s``: time for the bounded docking law to reach a tolerance ball (the one
  definition; ``_travel_time_one`` is its plain-float path, the same operations and bits, taken
  only by ``TravelBudget.to_access_one``);
- ``critical_voltage_v`` (eq 24 with v_empty for F^-1(0)) and ``vehicle_critical_voltage_v`` per
  vehicle from its position: the array references;
- ``TravelBudget``: a fixed fleet's t_E, t_B and landing time, from which
  ``gcs.battery.health.BatteryHealth.critical_voltages_v`` computes the control tick's v_crit
  (eq 24, or its budget scaled by a measured model rate).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from gcs.battery.model import FloatArray, VoltageModel, _as_float_array, _scalar_or_array
from gcs.common.errors import BatteryModelError


def travel_time_s(
    distance_m: ArrayLike,
    kappa: ArrayLike,
    speed_limit_m_s: ArrayLike,
    tolerance_m: ArrayLike,
) -> FloatArray | float:
    """Time for u = sat((kappa/2)(x_goal - x), v_max) to bring |x - x_goal| to ``tolerance_m``.

    sat keeps the direction and caps the magnitude at v_max, so the distance d obeys
    d' = -min(kappa d / 2, v_max): constant speed v_max while d > d_sat = 2 v_max / kappa, then
    exponential decay, t = (2 / kappa) ln(d / tol) (eq 23). Zero when d <= tol; an infinite speed
    limit gives pure eq 23. All arguments broadcast (arrays in, array out).
    """
    d = _as_float_array(distance_m, "distance_m")
    k = _as_float_array(kappa, "kappa")
    vmax = _as_float_array(speed_limit_m_s, "speed_limit_m_s")
    tol = _as_float_array(tolerance_m, "tolerance_m")
    if np.any(~(d >= 0.0) & ~np.isnan(d)) or np.any(np.isinf(d)):
        raise BatteryModelError("distance_m: must be finite and >= 0")
    if np.any(~(k > 0.0)) or np.any(np.isinf(k)):
        raise BatteryModelError("kappa: must be finite and > 0")
    if np.any(~(vmax > 0.0)):
        raise BatteryModelError("speed_limit_m_s: must be > 0 (inf for no limit)")
    if np.any(~(tol > 0.0)) or np.any(np.isinf(tol)):
        raise BatteryModelError("tolerance_m: must be finite and > 0")
    d, k, vmax, tol = np.broadcast_arrays(d, k, vmax, tol)
    d_sat = 2.0 * vmax / k
    d_knee = np.maximum(np.minimum(d, d_sat), tol)
    with np.errstate(invalid="ignore"):
        t_const = np.where(np.isinf(vmax), 0.0, (d - d_knee) / vmax)
    t = t_const + (2.0 / k) * np.log(d_knee / tol)
    t = np.where(d <= tol, 0.0, t)
    return _scalar_or_array(np.where(np.isnan(d), np.nan, t))


_log = np.log
"""numpy's log ufunc: on one Python float it runs the array loop, so it gives the array path's bits."""


def _travel_time_one(distance_m: float, kappa: float, speed_limit_m_s: float, tolerance_m: float) -> float:
    """``travel_time_s`` for one finite distance >= 0 with valid (already checked) parameters, on
    Python floats: the same IEEE operations in the same order, and numpy's ``log`` (``math.log``
    may differ from it by an ulp), so the same bits."""
    if distance_m <= tolerance_m:
        return 0.0
    d_knee = max(min(distance_m, 2.0 * speed_limit_m_s / kappa), tolerance_m)
    t_const = 0.0 if math.isinf(speed_limit_m_s) else (distance_m - d_knee) / speed_limit_m_s
    return t_const + (2.0 / kappa) * float(_log(d_knee / tolerance_m))


def critical_voltage_v(
    model: VoltageModel,
    v_empty_v: ArrayLike,
    t_e_s: ArrayLike,
    t_b_s: ArrayLike,
    margin_s: ArrayLike,
) -> FloatArray | float:
    """Eq 24 as SPEC §4 reads it: v_crit = F(F^-1(v_empty) - t_E - t_B - margin).

    ``v_empty_v`` must lie in the model's range (raises otherwise). If the argument falls before
    the window start t0, the budget exceeds what the model knows of a full pack: the result is
    F(t0), i.e. any voltage the model knows is critical and the vehicle must return at once.
    Budgets must be >= 0 (inf allowed); NaN budgets give NaN (the caller decides). Broadcasts.
    """
    t_e = _as_float_array(t_e_s, "t_e_s")
    t_b = _as_float_array(t_b_s, "t_b_s")
    margin = _as_float_array(margin_s, "margin_s")
    for name, arr in (("t_e_s", t_e), ("t_b_s", t_b), ("margin_s", margin)):
        if np.any(arr < 0.0):
            raise BatteryModelError(f"{name}: must be >= 0")
    t_empty = np.asarray(model.time_at_voltage_s(v_empty_v, clip=False))
    t_arg = t_empty - t_e - t_b - margin
    t0 = model.window_s[0]
    v = np.asarray(model.voltage_v(np.where(np.isnan(t_arg), t0, np.maximum(t_arg, t0))))
    return _scalar_or_array(np.where(np.isnan(t_arg), np.nan, v))


def vehicle_critical_voltage_v(
    model: VoltageModel,
    v_empty_v: ArrayLike,
    pos_ned_m: ArrayLike,
    access_ned_m: ArrayLike,
    base_ned_m: ArrayLike,
    kappa: float,
    speed_limit_m_s: ArrayLike,
    tolerance_m: ArrayLike,
    margin_s: ArrayLike,
) -> FloatArray:
    """Per-vehicle v_crit (N,) from the current distance to x_E and the leg |x_B - x_E|.

    pos_ned_m, access_ned_m, base_ned_m : (N, 2) float. speed_limit_m_s, tolerance_m, margin_s :
    scalar or (N,). t_E and t_B both come from ``travel_time_s`` with the same law and limits.
    """
    pos = np.atleast_2d(_as_float_array(pos_ned_m, "pos_ned_m"))
    access = np.atleast_2d(_as_float_array(access_ned_m, "access_ned_m"))
    base = np.atleast_2d(_as_float_array(base_ned_m, "base_ned_m"))
    if pos.shape[-1] != 2 or pos.shape != access.shape or pos.shape != base.shape or pos.ndim != 2:
        raise BatteryModelError(
            "pos_ned_m, access_ned_m, base_ned_m: must all be (N, 2), got "
            f"{pos.shape}, {access.shape}, {base.shape}"
        )
    t_e = travel_time_s(np.linalg.norm(pos - access, axis=1), kappa, speed_limit_m_s, tolerance_m)
    t_b = travel_time_s(np.linalg.norm(base - access, axis=1), kappa, speed_limit_m_s, tolerance_m)
    return np.atleast_1d(np.asarray(critical_voltage_v(model, v_empty_v, t_e, t_b, margin_s)))


@dataclass(frozen=True, eq=False)
class TravelBudget:
    """Seconds each of N vehicles needs to get home from where it is: t_E (to its access point x_E
    under the bounded docking law), t_B (the leg x_E -> x_B, the same law) and ``landing_s``
    (descent and disarm at x_B). access_ned_m, base_ned_m : (N, 2); speed_limit_m_s, landing_s :
    (N,) or scalar. Invalid law parameters raise ``BatteryModelError`` (as ``travel_time_s``).

    ``leg_s`` (N,) is t_B and ``fixed_s`` (N,) t_B + t_land; ``to_access_s`` gives t_E for (N, 2)
    positions on arrays, ``to_access_one`` for one vehicle on Python floats (the same bits).
    """

    access_ned_m: FloatArray
    base_ned_m: FloatArray
    kappa: float
    speed_limit_m_s: FloatArray
    tolerance_m: float
    landing_s: FloatArray
    leg_s: FloatArray = field(init=False, repr=False)
    fixed_s: FloatArray = field(init=False, repr=False)
    _rows: list[tuple[float, float, float]] = field(init=False, repr=False)
    _law: tuple[float, float] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        access = np.atleast_2d(_as_float_array(self.access_ned_m, "access_ned_m"))
        base = np.atleast_2d(_as_float_array(self.base_ned_m, "base_ned_m"))
        if access.ndim != 2 or access.shape[1] != 2 or base.shape != access.shape:
            raise BatteryModelError(f"access_ned_m, base_ned_m: must both be (N, 2), got {access.shape}, {base.shape}")
        n = len(access)
        leg = np.asarray(travel_time_s(np.linalg.norm(base - access, axis=1), self.kappa, self.speed_limit_m_s,
                                       self.tolerance_m))
        fixed = np.broadcast_to(leg + _as_float_array(self.landing_s, "landing_s"), (n,)).copy()
        for name, value in (("access_ned_m", access), ("base_ned_m", base), ("leg_s", np.broadcast_to(leg, (n,))),
                            ("fixed_s", fixed)):
            object.__setattr__(self, name, value)
        limits = np.broadcast_to(_as_float_array(self.speed_limit_m_s, "speed_limit_m_s"), (n,))
        object.__setattr__(self, "_rows", list(zip(access[:, 0].tolist(), access[:, 1].tolist(), limits.tolist())))
        object.__setattr__(self, "_law", (float(self.kappa), float(self.tolerance_m)))

    def to_access_s(self, pos_ned_m: ArrayLike) -> FloatArray:
        """t_E (N,) from positions (N, 2): NaN for a row with a NaN, ``BatteryModelError`` for an
        infinite one (``travel_time_s``)."""
        pos = _as_float_array(pos_ned_m, "pos_ned_m")
        if pos.shape != self.access_ned_m.shape:
            raise BatteryModelError(f"pos_ned_m: must be {self.access_ned_m.shape}, got {pos.shape}")
        d_m = np.linalg.norm(pos - self.access_ned_m, axis=1)
        return np.atleast_1d(np.asarray(travel_time_s(d_m, self.kappa, self.speed_limit_m_s, self.tolerance_m)))

    def to_access_one(self, i: int, north_m: float, east_m: float) -> float:
        """t_E of vehicle ``i`` at one finite position, on Python floats (``to_access_s``'s bits)."""
        ax, ay, vmax = self._rows[i]
        kappa, tolerance_m = self._law
        dx, dy = north_m - ax, east_m - ay
        return _travel_time_one(math.sqrt(dx * dx + dy * dy), kappa, vmax, tolerance_m)

    def seconds(self, pos_ned_m: ArrayLike) -> FloatArray:
        """t_E + t_B + t_land (N,) from positions (N, 2)."""
        return self.to_access_s(pos_ned_m) + self.fixed_s
