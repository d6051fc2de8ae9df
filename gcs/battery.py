"""Battery model on the ground side (SPEC §4-5): F(t), its inverse, slope, runtime left, v_crit.

Pure numpy/scipy: no I/O, no clocks (YAML lives in ``gcs.battery_io``).

- ``VoltageModel``: F(t) = sum_k c_k s^k with s = (2 t - t0 - t1) / (t1 - t0) on the fit window
  [t0, t1] (a power series in the scaled variable; raw-t Vandermonde is ill-conditioned).
- ``fit_voltage_model``: degree-9 least squares, with a ``FitReport`` (RMSE, max error, monotone).
- ``travel_time_s``: the time the bounded docking law u = sat((kappa/2)(x_goal - x), v_max)
  needs to reach a tolerance ball (eq 23 plus a constant-speed leg).
- ``critical_voltage_v`` (eq 24 with v_empty for F^-1(0)) and ``vehicle_critical_voltage_v``.
- ``SlopeEstimator``: a filtered dv/dt for when no model is used.

Errors: every invalid argument or unusable model raises ``gcs.errors.BatteryModelError``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.polynomial import Polynomial
from numpy.polynomial import polynomial as P
from numpy.typing import ArrayLike, NDArray

from gcs.errors import BatteryModelError

FloatArray = NDArray[np.float64]

#: Grid size for the dense monotonicity check of a model on its window.
MONOTONE_GRID_POINTS = 4097
#: The inverse: bisection steps (bracket 2**-24 of the window), then Newton steps inside it.
_BISECTION_STEPS = 24
_NEWTON_STEPS = 3
_TABLE_S = np.linspace(-1.0, 1.0, 2049)
"""Scaled-time grid of the tabulated inverse that brackets the Newton steps."""


def _as_float_array(x: ArrayLike, name: str) -> FloatArray:
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise BatteryModelError(f"{name}: not a number or array of numbers") from exc
    return arr


_MEMO_SIZE = 256
SCALAR_FLEET_MAX = 64
"""Up to this many vehicles, the per-tick fleet functions loop over Python floats (numpy's
per-call overhead dominates on arrays that small)."""


def _scalar_or_array(arr: FloatArray) -> FloatArray | float:
    return float(arr) if arr.ndim == 0 else arr


@dataclass(frozen=True)
class VoltageModel:
    """Pack voltage against runtime, F(t), valid on its fit window ``window_s = (t0, t1)``.

    ``coefficients`` are c_0..c_d (volts) of F = sum_k c_k s^k, s = (2 t - t0 - t1) / (t1 - t0).
    The model is meant to be strictly decreasing on the window (``is_monotone()``); the fit
    refuses to return one that is not, and the YAML loader rejects one.

    Out of the window: ``voltage_v`` evaluates the polynomial as is (do not rely on it);
    ``time_at_voltage_s`` clamps to the window by default (a voltage above F(t0) maps to t0, below
    F(t1) to t1) or raises with ``clip=False``.
    """

    coefficients: tuple[float, ...]
    window_s: tuple[float, float]
    _poly: Polynomial = field(init=False, repr=False, compare=False)
    _dpoly: Polynomial = field(init=False, repr=False, compare=False)
    _c: FloatArray = field(init=False, repr=False, compare=False)
    _dc: FloatArray = field(init=False, repr=False, compare=False)
    _table_v: FloatArray | None = field(init=False, repr=False, compare=False)
    _scalar: _ScalarModel | None = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        coeffs = tuple(float(c) for c in self.coefficients)
        if len(coeffs) < 2:
            raise BatteryModelError("coefficients: need at least 2 (degree >= 1)")
        if not all(math.isfinite(c) for c in coeffs):
            raise BatteryModelError("coefficients: must all be finite")
        if len(self.window_s) != 2:
            raise BatteryModelError("window_s: must be (t0, t1)")
        t0, t1 = (float(w) for w in self.window_s)
        if not (math.isfinite(t0) and math.isfinite(t1) and t1 > t0):
            raise BatteryModelError(f"window_s: need finite t0 < t1, got ({t0}, {t1})")
        object.__setattr__(self, "coefficients", coeffs)
        object.__setattr__(self, "window_s", (t0, t1))
        poly = Polynomial(coeffs, domain=[t0, t1], window=[-1.0, 1.0])
        object.__setattr__(self, "_poly", poly)
        object.__setattr__(self, "_dpoly", poly.deriv())
        c = np.asarray(coeffs)
        object.__setattr__(self, "_c", c)
        object.__setattr__(self, "_dc", P.polyder(c))
        table_v = P.polyval(_TABLE_S[::-1], c)
        monotone = bool(np.all(np.diff(table_v) > 0.0))
        object.__setattr__(self, "_table_v", table_v if monotone else None)
        object.__setattr__(self, "_scalar", _ScalarModel(self) if monotone else None)

    @property
    def degree(self) -> int:
        return len(self.coefficients) - 1

    @property
    def v_full_v(self) -> float:
        """F(t0): the voltage at the start of the window (the highest the model knows)."""
        return float(self._poly(self.window_s[0]))

    @property
    def v_end_v(self) -> float:
        """F(t1): the voltage at the end of the window (the lowest the model knows)."""
        return float(self._poly(self.window_s[1]))

    def voltage_v(self, t_s: ArrayLike) -> FloatArray | float:
        """F(t) in volts; ``t_s`` scalar or array (same shape out)."""
        if isinstance(t_s, float) and self._scalar is not None:
            return self._scalar.voltage_v(float(t_s))
        return _scalar_or_array(np.asarray(self._poly(_as_float_array(t_s, "t_s"))))

    def dvoltage_dt_v_s(self, t_s: ArrayLike) -> FloatArray | float:
        """F'(t) in V/s (negative on the window of a valid model)."""
        return _scalar_or_array(np.asarray(self._dpoly(_as_float_array(t_s, "t_s"))))

    def time_at_voltage_s(self, voltage_v: ArrayLike, clip: bool = True) -> FloatArray | float:
        """F^-1(v) in seconds: vectorised bisection + Newton on the window (assumes F decreasing).

        ``clip=True``: voltages above F(t0) give t0, below F(t1) give t1. ``clip=False``: such a
        voltage raises ``BatteryModelError``. NaN in gives NaN out.
        """
        if clip and isinstance(voltage_v, float) and self._scalar is not None:
            return self._scalar.time_at_voltage_s(float(voltage_v))
        v = _as_float_array(voltage_v, "voltage_v")
        t0, t1 = self.window_s
        v_hi, v_lo = self.v_full_v, self.v_end_v
        finite = np.isfinite(v)
        if not clip:
            outside = finite & ((v > v_hi) | (v < v_lo))
            if np.any(outside):
                bad = float(np.atleast_1d(v[outside])[0])
                raise BatteryModelError(
                    f"voltage {bad:.4f} V is outside the model's range "
                    f"[{v_lo:.4f}, {v_hi:.4f}] V (window {t0:g}..{t1:g} s)"
                )
        target = np.clip(np.where(finite, v, v_lo), v_lo, v_hi)
        c, dc = self._c, self._dc
        table_v = self._table_v
        if table_v is not None:
            # Bracket from the tabulated inverse (F is strictly decreasing on the window).
            k = np.clip(np.searchsorted(table_v, target), 1, len(table_v) - 1)
            grid = _TABLE_S
            hi = grid[len(grid) - k]  # table_v is F on the reversed grid (ascending voltage)
            lo = grid[len(grid) - 1 - k]
            span_v = table_v[k] - table_v[k - 1]
            with np.errstate(divide="ignore", invalid="ignore"):
                frac = np.where(span_v > 0.0, (table_v[k] - target) / span_v, 0.5)
            s = lo + (hi - lo) * frac
        else:  # not monotone on the grid: plain bisection in the scaled variable
            lo = np.full(target.shape, -1.0)
            hi = np.full(target.shape, 1.0)
            for _ in range(_BISECTION_STEPS):
                mid = 0.5 * (lo + hi)
                above = P.polyval(mid, c) > target  # F decreasing: still above the target -> go right
                lo = np.where(above, mid, lo)
                hi = np.where(above, hi, mid)
            s = 0.5 * (lo + hi)
        for _ in range(_NEWTON_STEPS):
            f = P.polyval(s, c) - target
            df = P.polyval(s, dc)
            with np.errstate(divide="ignore", invalid="ignore"):
                step = np.where(df < 0.0, f / df, 0.0)
            s = np.clip(s - step, lo, hi)
        t = 0.5 * (t0 + t1) + 0.5 * (t1 - t0) * s
        t = np.where(target >= v_hi, t0, np.where(target <= v_lo, t1, t))
        return _scalar_or_array(np.where(finite, t, np.nan))

    def slope_v_s(self, voltage_v: ArrayLike) -> FloatArray | float:
        """dv/dt at voltage v: F'(F^-1(v)) in V/s (negative); clamped to the window like the inverse."""
        if isinstance(voltage_v, float) and self._scalar is not None:
            return self._scalar.slope_v_s(float(voltage_v))
        t = np.asarray(self.time_at_voltage_s(voltage_v))
        return _scalar_or_array(np.asarray(self._dpoly(t)))

    def runtime_left_s(self, voltage_v: ArrayLike, v_empty_v: float) -> FloatArray | float:
        """F^-1(v_empty) - F^-1(v): seconds of hover left until ``v_empty_v`` (<= 0 once past it).

        ``v_empty_v`` must lie in the model's range (raises otherwise); ``voltage_v`` is clamped.
        """
        t_empty = self.time_at_voltage_s(v_empty_v, clip=False)
        t_now = np.asarray(self.time_at_voltage_s(voltage_v))
        return _scalar_or_array(np.asarray(t_empty - t_now))

    def is_monotone(self) -> bool:
        """True if F is strictly decreasing on the window (dense grid and roots of F')."""
        return _is_strictly_decreasing(self)


class _ScalarModel:
    """A monotone model's F, F^-1 and F'(F^-1) for one float, in plain Python floats.

    The same IEEE operations in the same order as the array code (numpy's Horner ``polyval``,
    the domain map ``off + scl * t``, ``searchsorted`` as a bisection, ``clip`` as min/max),
    so the results are the same bits; a scalar call costs a few microseconds instead of ~40 us of
    numpy dispatch. Used by the per-tick callers (battery health, predictive hand-over).
    """

    def __init__(self, model: VoltageModel) -> None:
        assert model._table_v is not None
        self.t0, self.t1 = model.window_s
        self.c = [float(x) for x in model._c]
        self.dc = [float(x) for x in model._dc]
        self.table_v = [float(x) for x in model._table_v]
        self.grid = [float(x) for x in _TABLE_S]
        self.v_hi, self.v_lo = model.v_full_v, model.v_end_v
        off, scl = model._poly.mapparms()
        self.off, self.scl, self.coef = float(off), float(scl), [float(x) for x in model._poly.coef]
        doff, dscl = model._dpoly.mapparms()
        self.doff, self.dscl, self.dcoef = float(doff), float(dscl), [float(x) for x in model._dpoly.coef]
        self._memo: dict[float, float] = {}

    @staticmethod
    def _polyval(x: float, c: list[float]) -> float:
        c0 = c[-1] + x * 0
        for i in range(2, len(c) + 1):
            c0 = c[-i] + c0 * x
        return c0

    def voltage_v(self, t_s: float) -> float:
        return self._polyval(self.off + self.scl * t_s, self.coef)

    def time_at_voltage_s(self, voltage_v: float) -> float:
        # the per-tick callers ask again and again for the same few voltages (telemetry arrives
        # slower than the tick): a small memo of a pure function
        memo = self._memo
        t = memo.get(voltage_v)
        if t is None:
            if len(memo) >= _MEMO_SIZE:
                memo.clear()
            t = memo[voltage_v] = self._time_at_voltage_s(voltage_v)
        return t

    def _time_at_voltage_s(self, voltage_v: float) -> float:
        if not math.isfinite(voltage_v):
            return math.nan
        v_hi, v_lo, table_v, grid = self.v_hi, self.v_lo, self.table_v, self.grid
        target = min(max(voltage_v, v_lo), v_hi)
        lo_k, hi_k = 0, len(table_v)  # bisect_left, as searchsorted(side="left")
        while lo_k < hi_k:
            mid = (lo_k + hi_k) // 2
            if table_v[mid] < target:
                lo_k = mid + 1
            else:
                hi_k = mid
        k = min(max(lo_k, 1), len(table_v) - 1)
        hi = grid[len(grid) - k]
        lo = grid[len(grid) - 1 - k]
        span_v = table_v[k] - table_v[k - 1]
        frac = (table_v[k] - target) / span_v if span_v > 0.0 else 0.5
        s = lo + (hi - lo) * frac
        polyval, c, dc = self._polyval, self.c, self.dc
        for _ in range(_NEWTON_STEPS):
            f = polyval(s, c) - target
            df = polyval(s, dc)
            step = f / df if df < 0.0 else 0.0
            s = min(max(s - step, lo), hi)
        t0, t1 = self.t0, self.t1
        t = 0.5 * (t0 + t1) + 0.5 * (t1 - t0) * s
        return t0 if target >= v_hi else (t1 if target <= v_lo else t)

    def slope_v_s(self, voltage_v: float) -> float:
        t = self.time_at_voltage_s(voltage_v)
        return self._polyval(self.doff + self.dscl * t, self.dcoef)


def _is_strictly_decreasing(model: VoltageModel) -> bool:
    t0, t1 = model.window_s
    grid = np.linspace(t0, t1, MONOTONE_GRID_POINTS)
    if np.any(model._dpoly(grid) >= 0.0):
        return False
    roots = model._dpoly.roots()
    real = roots[np.abs(roots.imag) <= 1e-9 * max(1.0, t1 - t0)].real
    inside = real[(real > t0) & (real < t1)]
    # A root of F' inside the window is a stationary point (or a sign change the grid missed).
    return bool(inside.size == 0)


@dataclass(frozen=True)
class FitReport:
    """How well a fit matches its samples; ``window_s`` is the fit window (t0, t1)."""

    rmse_v: float
    max_abs_error_v: float
    monotone: bool
    window_s: tuple[float, float]
    n_samples: int
    degree: int


def fit_voltage_model(
    t_s: ArrayLike,
    voltage_v: ArrayLike,
    degree: int = 9,
    require_monotone: bool = True,
) -> tuple[VoltageModel, FitReport]:
    """Least-squares polynomial F(t) of ``degree`` in the scaled variable, on [t[0], t[-1]].

    t_s, voltage_v : (M,) float, time strictly increasing, voltage falling overall.
    Raises ``BatteryModelError`` on bad input, or if the fit is not strictly decreasing on its
    window and ``require_monotone`` (try fewer degrees, more samples, or trim the tail).
    """
    if isinstance(degree, bool) or not isinstance(degree, (int, np.integer)):
        raise BatteryModelError(f"degree: must be an integer, got {degree!r}")
    degree = int(degree)
    if not 1 <= degree <= 20:
        raise BatteryModelError(f"degree: must be in 1..20, got {degree}")
    t = _as_float_array(t_s, "t_s")
    v = _as_float_array(voltage_v, "voltage_v")
    if t.ndim != 1 or v.ndim != 1 or t.shape != v.shape:
        raise BatteryModelError(
            f"t_s and voltage_v must be 1-D of equal length, got shapes {t.shape} and {v.shape}"
        )
    n_min = 2 * (degree + 1)
    if t.size < n_min:
        raise BatteryModelError(
            f"too few samples: {t.size} for degree {degree} (need at least {n_min})"
        )
    if not np.all(np.isfinite(t)):
        raise BatteryModelError("t_s: contains non-finite values")
    if not np.all(np.isfinite(v)):
        raise BatteryModelError("voltage_v: contains non-finite values")
    if np.any(np.diff(t) <= 0.0):
        i = int(np.argmax(np.diff(t) <= 0.0))
        raise BatteryModelError(
            f"t_s: must be strictly increasing (sample {i + 1}: {t[i + 1]:g} s after {t[i]:g} s)"
        )
    trend_v_s = float(np.polyfit(t - t[0], v, 1)[0])
    if not (trend_v_s < 0.0 and v[-1] < v[0]):
        raise BatteryModelError(
            f"voltage_v: does not fall over the record (trend {trend_v_s:+.3g} V/s, "
            f"{v[0]:.3f} V -> {v[-1]:.3f} V); is this a discharge?"
        )
    window = (float(t[0]), float(t[-1]))
    poly = Polynomial.fit(t, v, degree, domain=list(window), window=[-1.0, 1.0])
    model = VoltageModel(coefficients=tuple(float(c) for c in poly.coef), window_s=window)
    residual = np.asarray(model.voltage_v(t)) - v
    report = FitReport(
        rmse_v=float(np.sqrt(np.mean(residual**2))),
        max_abs_error_v=float(np.max(np.abs(residual))),
        monotone=model.is_monotone(),
        window_s=window,
        n_samples=int(t.size),
        degree=degree,
    )
    if require_monotone and not report.monotone:
        raise BatteryModelError(
            f"degree-{degree} fit is not strictly decreasing on {window[0]:g}..{window[1]:g} s "
            f"(RMSE {report.rmse_v * 1e3:.2f} mV); lower the degree or trim the record"
        )
    return model, report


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


@dataclass(frozen=True)
class SlopeState:
    """Exponentially weighted least-squares sums, with time measured relative to ``t_last_s``.

    s_w = sum w, s_t = sum w tau, s_tt = sum w tau^2, s_v = sum w dv, s_tv = sum w tau dv, with
    tau = t_i - t_last_s <= 0, dv = v_i - v_ref_v, w = exp(tau / time_constant).
    """

    t_last_s: float = math.nan
    v_last_v: float = math.nan
    v_ref_v: float = 0.0
    t_first_s: float = math.nan
    s_w: float = 0.0
    s_t: float = 0.0
    s_tt: float = 0.0
    s_v: float = 0.0
    s_tv: float = 0.0

    @property
    def empty(self) -> bool:
        return not math.isfinite(self.t_last_s)


def update_slope_state(
    state: SlopeState,
    t_s: float,
    voltage_v: float,
    time_constant_s: float,
    reset_on_rise_v: float | None = 0.5,
) -> SlopeState:
    """Fold one sample into the sums (pure). Non-finite samples are ignored.

    A sample with time before the last one (vehicle reboot) or a voltage rise above
    ``reset_on_rise_v`` (battery swap) restarts the estimate from this sample.
    """
    t, v = float(t_s), float(voltage_v)
    if not (math.isfinite(t) and math.isfinite(v)):
        return state
    restart = state.empty or t < state.t_last_s
    if reset_on_rise_v is not None and not state.empty and v - state.v_last_v > reset_on_rise_v:
        restart = True
    if restart:
        return SlopeState(t_last_s=t, v_last_v=v, v_ref_v=v, t_first_s=t, s_w=1.0)
    dt = t - state.t_last_s
    a = math.exp(-dt / time_constant_s)
    dv = v - state.v_ref_v
    return replace(
        state,
        t_last_s=t,
        v_last_v=v,
        s_w=a * state.s_w + 1.0,
        s_t=a * (state.s_t - dt * state.s_w),
        s_tt=a * (state.s_tt - 2.0 * dt * state.s_t + dt * dt * state.s_w),
        s_v=a * state.s_v + dv,
        s_tv=a * (state.s_tv - dt * state.s_v),
    )


def slope_from_state(state: SlopeState, min_span_s: float) -> float:
    """The weighted least-squares slope in V/s; NaN until ``min_span_s`` of samples are in."""
    if state.empty or state.t_last_s - state.t_first_s < min_span_s:
        return math.nan
    denom = state.s_w * state.s_tt - state.s_t * state.s_t
    if denom <= 0.0:
        return math.nan
    return (state.s_w * state.s_tv - state.s_t * state.s_v) / denom


class SlopeEstimator:
    """Filtered dv/dt from (vehicle time, voltage) samples, for when no battery model is used.

    An exponentially forgetting least-squares line through the samples (time constant
    ``time_constant_s``): unbiased on a ramp, averages out 1 mV quantisation and noise, copes with
    irregular sampling. Times are the vehicle's (time_boot), never the ground clock.
    ``update`` returns NaN until ``min_span_s`` of data has been seen.
    """

    def __init__(
        self,
        time_constant_s: float = 20.0,
        min_span_s: float = 5.0,
        reset_on_rise_v: float | None = 0.5,
    ) -> None:
        if not (math.isfinite(time_constant_s) and time_constant_s > 0.0):
            raise BatteryModelError(f"time_constant_s: must be > 0, got {time_constant_s}")
        if not (math.isfinite(min_span_s) and min_span_s >= 0.0):
            raise BatteryModelError(f"min_span_s: must be >= 0, got {min_span_s}")
        self.time_constant_s = float(time_constant_s)
        self.min_span_s = float(min_span_s)
        self.reset_on_rise_v = reset_on_rise_v
        self.state = SlopeState()

    def update(self, t_s: float, voltage_v: float) -> float:
        """Add a sample; return the current slope estimate in V/s (NaN until ready)."""
        self.state = update_slope_state(
            self.state, t_s, voltage_v, self.time_constant_s, self.reset_on_rise_v
        )
        return self.slope_v_s

    @property
    def slope_v_s(self) -> float:
        return slope_from_state(self.state, self.min_span_s)

    @property
    def ready(self) -> bool:
        return math.isfinite(self.slope_v_s)

    def reset(self) -> None:
        self.state = SlopeState()
