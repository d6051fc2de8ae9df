"""Battery model on the ground side (SPEC §4-5): F(t), its inverse, slope, runtime left.

Pure numpy/scipy: no I/O, no clocks (YAML lives in ``gcs.battery.files``).

- ``VoltageModel``: F(t) = sum_k c_k s^k with s = (2 t - t0 - t1) / (t1 - t0) on the fit window
  [t0, t1] (a power series in the scaled variable; raw-t Vandermonde is ill-conditioned).
- ``fit_voltage_model``: degree-9 least squares, with a ``FitReport`` (RMSE, max error, monotone).
- One float in, one float out: ``voltage_v``, ``time_at_voltage_s`` (clipped) and ``slope_v_s`` of
  a Python float take a plain-float path with the array path's bits (``scalar_path``: whether
  this model has it: a monotone model while ``gcs.common.fastpaths.ENABLED``).

Travel times and the critical voltage are in ``gcs.battery.budget``.

Errors: every invalid argument or unusable model raises ``gcs.common.errors.BatteryModelError``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.polynomial import Polynomial
from numpy.polynomial import polynomial as P
from numpy.typing import ArrayLike, NDArray

from gcs.common import fastpaths
from gcs.common.errors import BatteryModelError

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
        scalar = _ScalarModel(self) if monotone and fastpaths.ENABLED else None
        object.__setattr__(self, "_scalar", scalar)

    @property
    def scalar_path(self) -> bool:
        """True if one Python float in takes the plain-float path (same bits as the array path,
        a few microseconds instead of tens): a model monotone on its table, with fast paths on."""
        return self._scalar is not None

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


