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
  v_crit' = F(F^-1(v_empty) - rate (t_E + t_B + t_land) - margin). ``margin_s`` stays on the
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

from gcs.battery.budget import travel_time_s, travel_time_scalar_s
from gcs.battery.model import SCALAR_FLEET_MAX, VoltageModel

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class TravelBudget:
    """Seconds each vehicle needs to get home from where it is: t_E (to x_E under the bounded
    docking law) + t_B (x_E -> x_B) + ``landing_s`` (descent and disarm). Arrays are (N,) / (N, 2)."""

    access_ned_m: FloatArray
    base_ned_m: FloatArray
    kappa: float
    speed_limit_m_s: FloatArray
    tolerance_m: float
    landing_s: FloatArray

    def __post_init__(self) -> None:
        leg_m = np.linalg.norm(self.base_ned_m - self.access_ned_m, axis=1)
        t_b = travel_time_s(leg_m, self.kappa, self.speed_limit_m_s, self.tolerance_m)
        fixed = np.asarray(t_b) + self.landing_s
        object.__setattr__(self, "_fixed_s", fixed)
        n = len(self.access_ned_m)
        object.__setattr__(self, "_rows", list(zip(
            self.access_ned_m[:, 0].tolist(), self.access_ned_m[:, 1].tolist(),
            np.broadcast_to(self.speed_limit_m_s, (n,)).tolist(), np.broadcast_to(fixed, (n,)).tolist())))

    def seconds_one(self, i: int, north_m: float, east_m: float) -> float:
        """``seconds`` for vehicle ``i`` at one finite position, on Python floats."""
        ax, ay, vmax, fixed = self._rows[i]  # type: ignore[attr-defined]
        dx, dy = north_m - ax, east_m - ay
        return travel_time_scalar_s(math.sqrt(dx * dx + dy * dy), self.kappa, vmax, self.tolerance_m) + fixed

    def seconds(self, pos_ned_m: FloatArray) -> FloatArray:
        """t_E + t_B + t_land (N,) from positions (N, 2) (finite rows only are meaningful)."""
        d_m = np.linalg.norm(np.nan_to_num(pos_ned_m - self.access_ned_m), axis=1)
        t_e = np.asarray(travel_time_s(d_m, self.kappa, self.speed_limit_m_s, self.tolerance_m))
        return t_e + self._fixed_s  # type: ignore[attr-defined, no-any-return]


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
                 budget: TravelBudget | None = None, params: BatteryHealthParams | None = None) -> None:
        """``budget``: how long each vehicle needs from where it is to its base (None: no scaling)."""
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
        self._t_empty_list = self._t_empty.tolist()
        # few vehicles with monotone models: per-tick work on Python floats (numpy's per-call
        # overhead dominates arrays this small; math.log may differ from numpy's by one ulp)
        self._scalar_ok = n <= SCALAR_FLEET_MAX and all(m._scalar is not None for m in self.models)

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

    def scale_v_crit(self, v_crit_v: FloatArray, pos_ned_m: FloatArray, margin_s: float) -> FloatArray:
        """v_crit (N,) with the budget t_E + t_B + t_land spent at the measured model rate where
        that rate exceeds 1 (elsewhere ``v_crit_v`` as given). ``pos_ned_m`` : (N, 2)."""
        rate = self.model_rate
        if self.budget is None:
            return v_crit_v
        if self._scalar_ok:
            return self._scale_v_crit_scalar(v_crit_v, pos_ned_m, margin_s)
        sel = np.isfinite(rate) & (rate > 1.0) & np.isfinite(v_crit_v) & np.isfinite(pos_ned_m).all(axis=1)
        if not sel.any():
            return v_crit_v
        out = np.array(v_crit_v, dtype=float)
        travel_s = self.budget.seconds(pos_ned_m)
        t_arg = self._t_empty - np.where(sel, rate, 1.0) * travel_s - margin_s
        for model, idx in self._groups:
            chosen = idx[sel[idx]]
            if chosen.size:
                t0 = model.window_s[0]
                out[chosen] = np.asarray(model.voltage_v(np.maximum(t_arg[chosen], t0)))
        return out

    def _scale_v_crit_scalar(self, v_crit_v: FloatArray, pos_ned_m: FloatArray, margin_s: float) -> FloatArray:
        """``scale_v_crit`` on Python floats (few vehicles, monotone models: their scalar path)."""
        budget = self.budget
        assert budget is not None
        out: FloatArray | None = None
        isfinite = math.isfinite
        for i, rate in enumerate(self.model_rate.tolist()):
            if not (isfinite(rate) and rate > 1.0):
                continue
            north, east = pos_ned_m[i].tolist()
            if not (isfinite(float(v_crit_v[i])) and isfinite(north) and isfinite(east)):
                continue
            model = self.models[i]
            t_arg = self._t_empty_list[i] - rate * budget.seconds_one(i, north, east) - margin_s
            if out is None:
                out = np.array(v_crit_v, dtype=float)
            out[i] = model.voltage_v(max(t_arg, model.window_s[0]))
        return v_crit_v if out is None else out

    def take_events(self) -> list[dict[str, Any]]:
        out, self._events = self._events, []
        return out

    def status(self, i: int) -> dict[str, Any]:
        """Status-row fields of vehicle ``i``."""
        rate = float(self.model_rate[i])
        return {"model_rate": rate if math.isfinite(rate) else None,
                "battery_model_disagreement": bool(self.disagreeing[i]),
                "voltage_bias_v": float(self.bias_v[i]) or None}
