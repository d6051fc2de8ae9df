"""Battery model disagreement and what the ground can do about it (pure, fleet-wide).

The ground's battery model F(t) is a hover discharge of a nominal pack; v_crit (eq 24) spends
*model seconds*: v_crit = F(F^-1(v_empty) - t_E - t_B - margin). A worn pack (less capacity), a
heavier load or a pack of another kind runs through the model's time axis faster than real time.
That rate is measurable: with the filtered voltage v(t),

    d F^-1(v(t)) / dt = v'(t) / F'(F^-1(v))  =  measured slope / model slope at the same voltage,

so ``model_rate`` is (F^-1(v_now) - F^-1(v_then)) / (t_now - t_then) over the last ``window_s``
of vehicle time in the air (the windowed ratio of the two slopes; 1 for a pack that matches the
model at hover, about 1/capacity_scale for a worn one, a little more while moving).

- **Disagreement**: once the rate exceeds ``disagreement_ratio`` an event
  ``battery_model_disagreement`` (with ``ratio``) is raised (again only after it fell back below
  ``disagreement_ratio - hysteresis``); the status rows show the rate.
- **v_crit made safe**: the travel-time budget t_E + t_B is spent at ``model_rate`` model seconds
  per second, so once a rate above 1 is measured it is scaled by it, and the descent and disarm
  at x_B (``landing_s``, which eq 24 leaves to the margin) join the budget:
  v_crit' = F(F^-1(v_empty) - rate (t_E + t_B + t_land) - margin); ``critical_voltages_v`` is
  the tick's one v_crit computation, eq 24 where no rate above 1 is measured. ``margin_s`` stays on the
  model's time axis, as SPEC eq 24 reads it (scaling it too would put v_crit above v_s for the
  deliberately small packs of the demo missions: every sortie would end in the fail-safe).
  The last measured rate is kept across sorties (the next pack is likely alike), samples are not.
- **Positive sensor bias**: a constant offset b does not change the measured slope in the flat
  part of the curve; it shows as a disagreement only near the knee, where the model slope at the
  biased reading is shallower than the real one, i.e. late. What the ground can know earlier: a
  LiPo at rest never exceeds ``max_cell_v`` (4.2 V) per cell, so a landed, disarmed pack reading
  more than n_cells * max_cell_v is over-read by at least the excess. That lower bound of the
  bias is subtracted from every later reading of that vehicle (conservative: it can only make
  the fail-safe fire earlier) and reported (``voltage_sensor_bias``). A bias smaller than the
  charge deficit of the pack at rest, or a negative one, is not detectable this way (a negative
  one errs on the safe side). Packs reporting no cell count give no bound.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.battery.budget import TravelBudget
from gcs.battery.model import SCALAR_FLEET_MAX, VoltageModel
from gcs.common.errors import BatteryModelError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class BatteryHealthParams:
    """Tuning: windows in seconds of vehicle time, voltages in volts."""

    window_s: float = 30.0
    min_span_s: float = 15.0
    disagreement_ratio: float = 1.15
    hysteresis: float = 0.05
    max_ratio: float = 20.0
    max_cell_v: float = 4.2
    bias_tolerance_v: float = 0.03


class BatteryHealth:
    """Model-rate ratios, disagreement events, the scaled v_crit and the bias bound of a fleet.

    ``models``: each vehicle's voltage model, in the station's vehicle order (N,).
    """

    def __init__(self, system_ids: Sequence[int], models: Sequence[VoltageModel], v_empty_v: float,
                 budget: TravelBudget, params: BatteryHealthParams | None = None) -> None:
        """``budget``: how long each vehicle needs from where it is to its base (its N rows in the
        order of ``models``)."""
        self.params = params or BatteryHealthParams()
        self.budget = budget
        self.system_ids = [int(s) for s in system_ids]
        self.models = list(models)
        n = len(self.models)
        self._t_empty = np.array([float(m.time_at_voltage_s(v_empty_v, clip=False)) for m in self.models])
        self._samples: list[deque[tuple[float, float]]] = [deque() for _ in range(n)]
        self._last_v = np.full(n, np.nan)
        self.model_rate = np.full(n, np.nan)
        """(N,) latest measured model seconds per vehicle second (NaN: not measured yet)."""
        self.disagreeing = np.zeros(n, dtype=bool)
        self.bias_v = np.zeros(n)
        """(N,) lower bound of each vehicle's positive voltage-sensor bias, subtracted from readings."""
        self._events: list[dict[str, Any]] = []
        by_model: dict[int, list[int]] = {}
        for i, m in enumerate(self.models):
            by_model.setdefault(id(m), []).append(i)
        self._groups = [(self.models[ix[0]], np.array(ix)) for ix in by_model.values()]
        if len(budget.access_ned_m) != n:
            raise BatteryModelError(f"budget: {len(budget.access_ned_m)} vehicles for {n} models")
        # few vehicles whose models have their plain-float path: the per-tick v_crit on Python floats
        # (numpy's per-call overhead dominates arrays this small), the same bits as on arrays
        self._scalar_ok = n <= SCALAR_FLEET_MAX and all(m.scalar_path for m in self.models)
        self._rows = list(zip(self._t_empty.tolist(), budget.leg_s.tolist(), budget.fixed_s.tolist(),
                              [m.window_s[0] for m in self.models]))

    # ----------------------------------------------------------------- per tick
    def correct(self, voltages_v: FloatArray) -> FloatArray:
        """Readings minus the bias bound (N,) (a copy; NaN stays NaN)."""
        if not self.bias_v.any():
            return voltages_v
        return voltages_v - self.bias_v

    def observe_rest(self, i: int, voltage_v: float, n_cells: int, now_s: float) -> None:
        """A landed, disarmed reading of vehicle ``i`` (raw, uncorrected) with ``n_cells`` measured."""
        if n_cells <= 0 or not math.isfinite(voltage_v):
            return
        excess = voltage_v - n_cells * self.params.max_cell_v - self.params.bias_tolerance_v
        if excess > self.bias_v[i] + 0.01:
            self.bias_v[i] = excess
            self._events.append({"t_s": now_s, "event": "voltage_sensor_bias", "system_id": self.system_ids[i],
                                 "bias_v": round(excess, 4), "voltage_v": voltage_v, "cells": n_cells})

    def update(self, vehicle_time_s: FloatArray, voltages_v: FloatArray, flying: NDArray[np.bool_],
               now_s: float) -> None:
        """Fold the (corrected, filtered) voltages of this tick in; only new samples of flying vehicles count."""
        p = self.params
        new = flying & np.isfinite(voltages_v) & np.isfinite(vehicle_time_s) & (voltages_v != self._last_v)
        for i in np.flatnonzero(~flying):
            if self._samples[i]:
                self._samples[i].clear()
        self._last_v = np.where(flying, voltages_v, np.nan)
        for i in np.flatnonzero(new):
            model = self.models[i]
            v, t = float(voltages_v[i]), float(vehicle_time_s[i])
            samples = self._samples[i]
            if samples and t < samples[-1][0]:
                samples.clear()  # vehicle time went backwards: a reboot
            if v >= model.v_full_v:
                continue  # above what the model knows: F^-1 is clamped there
            samples.append((t, float(model.time_at_voltage_s(v))))
            while len(samples) > 2 and samples[0][0] < t - p.window_s:
                samples.popleft()
            span = samples[-1][0] - samples[0][0]
            if span < p.min_span_s:
                continue
            rate = min(max((samples[-1][1] - samples[0][1]) / span, 0.0), p.max_ratio)
            self.model_rate[i] = rate
            if not self.disagreeing[i] and rate > p.disagreement_ratio:
                self.disagreeing[i] = True
                self._events.append({"t_s": now_s, "event": "battery_model_disagreement",
                                     "system_id": self.system_ids[i], "ratio": round(rate, 3), "voltage_v": v})
            elif self.disagreeing[i] and rate < p.disagreement_ratio - p.hysteresis:
                self.disagreeing[i] = False
                self._events.append({"t_s": now_s, "event": "battery_model_agreement",
                                     "system_id": self.system_ids[i], "ratio": round(rate, 3), "voltage_v": v})

    def critical_voltages_v(self, pos_ned_m: FloatArray, margin_s: float) -> FloatArray:
        """v_crit (N,) of every vehicle at ``pos_ned_m`` (N, 2): F(max(t_arg, t0)) with

            t_arg = F^-1(v_empty) - t_E - t_B - margin                   (eq 24: model rate <= 1
                                                                          or not measured yet)
            t_arg = F^-1(v_empty) - rate (t_E + t_B + t_land) - margin   (a measured rate > 1)

        i.e. eq 24 is the rate-1 case of the scaled budget, with the landing left to the margin
        as SPEC reads it (``critical_voltage_v``'s numbers, bit for bit). A position with a NaN
        gives NaN, an infinite one raises ``BatteryModelError`` (``vehicle_critical_voltage_v``)."""
        if margin_s < 0.0:
            raise BatteryModelError("margin_s: must be >= 0")
        if self._scalar_ok:
            out = self._critical_voltages_scalar(pos_ned_m, margin_s)
            if out is not None:
                return out
        return self._critical_voltages_array(pos_ned_m, margin_s)

    def _critical_voltages_array(self, pos_ned_m: FloatArray, margin_s: float) -> FloatArray:
        budget, rate = self.budget, self.model_rate
        t_e = budget.to_access_s(pos_ned_m)
        scaled = np.isfinite(rate) & (rate > 1.0)
        t_arg = np.where(scaled, self._t_empty - rate * (t_e + budget.fixed_s) - margin_s,
                         self._t_empty - t_e - budget.leg_s - margin_s)
        out = np.empty(len(t_arg))
        for model, idx in self._groups:
            t0 = model.window_s[0]
            t_model = t_arg[idx]
            unknown = np.isnan(t_model)
            out[idx] = np.where(unknown, np.nan, model.voltage_v(np.where(unknown, t0, np.maximum(t_model, t0))))
        return out

    def _critical_voltages_scalar(self, pos_ned_m: FloatArray, margin_s: float) -> FloatArray | None:
        """``critical_voltages_v`` on Python floats (the same operations); None unless every
        position is finite and there is one per vehicle (the array path then decides)."""
        if not (isinstance(pos_ned_m, np.ndarray) and pos_ned_m.shape == (len(self._rows), 2)):
            return None
        to_access, models, isfinite = self.budget.to_access_one, self.models, math.isfinite
        out = []
        for i, ((north_m, east_m), (t_empty, leg, fixed, t0), rate) in enumerate(zip(
                pos_ned_m.tolist(), self._rows, self.model_rate.tolist())):
            if not (isfinite(north_m) and isfinite(east_m)):
                return None
            t_e = to_access(i, north_m, east_m)
            if isfinite(rate) and rate > 1.0:
                t_arg = t_empty - rate * (t_e + fixed) - margin_s
            else:
                t_arg = t_empty - t_e - leg - margin_s
            out.append(models[i].voltage_v(max(t_arg, t0)))
        return np.array(out)

    def take_events(self) -> list[dict[str, Any]]:
        out, self._events = self._events, []
        return out

    def status(self, i: int) -> dict[str, Any]:
        """Status-row fields of vehicle ``i``."""
        rate = float(self.model_rate[i])
        return {"model_rate": rate if math.isfinite(rate) else None,
                "battery_model_disagreement": bool(self.disagreeing[i]),
                "voltage_bias_v": float(self.bias_v[i]) or None}
