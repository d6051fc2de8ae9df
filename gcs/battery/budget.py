"""Travel-time budgets and the critical voltage (eq 23-24, SPEC §4), pure numpy.

- ``travel_time_s``: time for the bounded docking law to reach a tolerance ball;
- ``critical_voltage_v`` (eq 24 with v_empty for F^-1(0)), ``vehicle_critical_voltage_v``
  per vehicle from its position, and ``FleetCriticalVoltage`` for the control tick.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from gcs.battery.model import (
    SCALAR_FLEET_MAX,
    FloatArray,
    VoltageModel,
    _as_float_array,
    _scalar_or_array,
)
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


def travel_time_scalar_s(distance_m: float, kappa: float, speed_limit_m_s: float, tolerance_m: float) -> float:
    """``travel_time_s`` for one finite distance >= 0 with valid (already checked) parameters, on
    Python floats (the same operations; ``math.log`` may differ from numpy's by one ulp)."""
    if distance_m <= tolerance_m:
        return 0.0
    d_knee = max(min(distance_m, 2.0 * speed_limit_m_s / kappa), tolerance_m)
    t_const = 0.0 if math.isinf(speed_limit_m_s) else (distance_m - d_knee) / speed_limit_m_s
    return t_const + (2.0 / kappa) * math.log(d_knee / tolerance_m)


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


class FleetCriticalVoltage:
    """``vehicle_critical_voltage_v`` for a fixed fleet sharing one model, for the control tick.

    What does not move is computed once: F^-1(v_empty), the leg times t_B = travel_time(|x_B - x_E|)
    and the law's saturation distances. ``__call__(pos_ned_m (N, 2)) -> (N,)`` then does only the
    per-tick part (t_E from the distance to x_E, then F), with the same operations in the same
    order: on Python floats for a monotone model (a few microseconds a vehicle; ``math.log``
    may differ from numpy's by one ulp), else on arrays, bit for bit those of
    ``vehicle_critical_voltage_v``. Positions that are not all finite take that function itself
    (its checks and errors).
    """

    def __init__(self, model: VoltageModel, v_empty_v: float, access_ned_m: ArrayLike, base_ned_m: ArrayLike,
                 kappa: float, speed_limit_m_s: ArrayLike, tolerance_m: float, margin_s: float) -> None:
        self.model = model
        self.v_empty_v = v_empty_v
        self.access = np.atleast_2d(_as_float_array(access_ned_m, "access_ned_m"))
        self.base = np.atleast_2d(_as_float_array(base_ned_m, "base_ned_m"))
        self.kappa, self.tolerance_m, self.margin_s = kappa, tolerance_m, margin_s
        self.speed_limit_m_s = speed_limit_m_s
        # a probe through the reference keeps the argument checks (and raises like it would)
        vehicle_critical_voltage_v(model, v_empty_v, self.access, self.access, self.base, kappa, speed_limit_m_s,
                                   tolerance_m, margin_s)
        # travel_time_s's broadcast operands for (N,) distances, and its constant parts
        k, vmax, tol = np.broadcast_arrays(_as_float_array(kappa, "kappa"), _as_float_array(speed_limit_m_s, "speed"),
                                           _as_float_array(tolerance_m, "tolerance_m"), np.empty(len(self.access)))[:3]
        self._vmax, self._tol = vmax, tol
        self._d_sat = 2.0 * vmax / k
        self._two_over_k = 2.0 / k
        self._vmax_inf = np.isinf(vmax)
        self._t_empty = np.asarray(model.time_at_voltage_s(v_empty_v, clip=False))
        self._t_b = np.asarray(travel_time_s(np.linalg.norm(self.base - self.access, axis=1), kappa,
                                             speed_limit_m_s, tolerance_m))
        self._margin = _as_float_array(margin_s, "margin_s")
        n = len(self.access)
        self._rows = list(zip(
            self.access[:, 0].tolist(), self.access[:, 1].tolist(),
            np.broadcast_to(self._t_b, (n,)).tolist(), np.broadcast_to(self._margin, (n,)).tolist(),
            vmax.tolist(), np.broadcast_to(k, (n,)).tolist(), tol.tolist(),
        ))

    def _scalar_call(self, pos: FloatArray) -> FloatArray:
        scalar = self.model._scalar
        assert scalar is not None
        t0 = self.model.window_s[0]
        t_empty = float(self._t_empty)
        out = []
        for (px, py), (ax, ay, t_b, margin, vmax, kappa, tol) in zip(pos.tolist(), self._rows):
            dx, dy = px - ax, py - ay
            t_e = travel_time_scalar_s(math.sqrt(dx * dx + dy * dy), kappa, vmax, tol)
            t_arg = t_empty - t_e - t_b - margin
            out.append(math.nan if math.isnan(t_arg) else scalar.voltage_v(max(t_arg, t0)))
        return np.array(out)

    def _travel_time_s(self, d: FloatArray) -> FloatArray:
        """travel_time_s(d, kappa, v_max, tol) for finite d >= 0 (N,)."""
        d_knee = np.maximum(np.minimum(d, self._d_sat), self._tol)
        with np.errstate(invalid="ignore"):
            t_const = np.where(self._vmax_inf, 0.0, (d - d_knee) / self._vmax)
        t = t_const + self._two_over_k * np.log(d_knee / self._tol)
        t = np.where(d <= self._tol, 0.0, t)
        return np.where(np.isnan(d), np.nan, t)

    def __call__(self, pos_ned_m: FloatArray) -> FloatArray:
        pos = np.asarray(pos_ned_m, dtype=np.float64)
        if pos.shape != self.access.shape or not np.isfinite(pos).all():
            return vehicle_critical_voltage_v(self.model, self.v_empty_v, pos, self.access, self.base, self.kappa,
                                              self.speed_limit_m_s, self.tolerance_m, self.margin_s)
        if self.model._scalar is not None and len(pos) <= SCALAR_FLEET_MAX:
            return self._scalar_call(pos)
        t_e = self._travel_time_s(np.linalg.norm(pos - self.access, axis=1))
        t_arg = self._t_empty - t_e - self._t_b - self._margin
        t0 = self.model.window_s[0]
        v = np.asarray(self.model.voltage_v(np.where(np.isnan(t_arg), t0, np.maximum(t_arg, t0))))
        return np.atleast_1d(np.where(np.isnan(t_arg), np.nan, v))
