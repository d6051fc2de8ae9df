"""Pack-voltage telemetry filter (pure): spikes and dropouts neither fake nor mask a low battery.

Telemetry voltages can be wrong one sample at a time: a spike, a 0 V or NaN reading, a cell that
drops out of BATTERY_STATUS (the pack sum loses a third). The fail-safe switch (eq 20) and the
energy weight alpha must see the pack, not the sensor's hiccups, so every sample goes through:

1. **Validity**: non-finite, non-positive or absurd (> ``max_plausible_v``) samples are dropped.
2. **Plausibility gate**: a sample further from the filtered value than the battery can move in
   the elapsed vehicle time (``max_rate_v_s * dt + jump_tolerance_v``) is held as a *candidate*,
   not used. Candidates that persist for ``persist_s`` of vehicle time and agree with each other
   (within ``jump_tolerance_v`` of their own median) are a real step: a battery swap (+) or a real
   sag (a failed cell) is accepted then, and the filter restarts from them. A lone outlier, or a
   burst shorter than ``persist_s``, is rejected and counted.
3. **Median** of the accepted samples over the last ``window_s`` of vehicle time.

Times are the vehicle's (time_boot carried forward), never the ground clock, so link delay and
bursts do not change what counts as "persistent". Time going backwards (a reboot) keeps the
filtered value and restarts the time base. The filter delays a real ramp by about half the window
(``window_s / 2`` times the discharge rate: ~40 mV at the 0.05 V/s of a small pack near its knee).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from statistics import median

from gcs.common.errors import BatteryModelError


@dataclass(frozen=True)
class VoltageFilterParams:
    """Tuning of :class:`VoltageFilter` (volts, seconds of vehicle time).

    ``max_rate_v_s``: the fastest a pack's voltage moves on its own (a small pack near its knee
    falls ~0.05 V/s); ``jump_tolerance_v``: load steps (sag under a climb), noise and quantisation.
    """

    window_s: float = 1.5
    max_rate_v_s: float = 0.2
    jump_tolerance_v: float = 0.6
    persist_s: float = 2.0
    max_plausible_v: float = 100.0

    def __post_init__(self) -> None:
        for name in ("window_s", "max_rate_v_s", "jump_tolerance_v", "persist_s", "max_plausible_v"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise BatteryModelError(f"{name}: must be a finite number > 0, got {value!r}")


DEFAULT_FILTER_PARAMS = VoltageFilterParams()


class VoltageFilter:
    """One pack's filtered voltage from (vehicle time, raw voltage) samples; see the module doc.

    ``update(t_s, voltage_v)`` returns the filtered voltage (NaN until a valid sample arrived).
    Counters: ``accepted``, ``invalid`` (NaN/0 V/absurd), ``rejected`` (gated outliers that did
    not persist), ``steps`` (persistent jumps accepted).
    """

    def __init__(self, params: VoltageFilterParams = DEFAULT_FILTER_PARAMS) -> None:
        self.params = params
        self._window: deque[tuple[float, float]] = deque()
        self._candidates: list[tuple[float, float]] = []
        self.value_v = math.nan
        self._t_last_s = math.nan
        self.accepted = self.invalid = self.rejected = self.steps = 0

    def reset(self) -> None:
        """Forget everything (a new sensor source)."""
        self._window.clear()
        self._candidates.clear()
        self.value_v = self._t_last_s = math.nan

    def update(self, t_s: float, voltage_v: float | None) -> float:
        """Fold one sample taken at vehicle time ``t_s``; returns the filtered voltage."""
        p = self.params
        v = math.nan if voltage_v is None else float(voltage_v)
        if not (math.isfinite(v) and 0.0 < v <= p.max_plausible_v) or not math.isfinite(t_s):
            self.invalid += 1
            return self.value_v
        if math.isfinite(self._t_last_s) and t_s < self._t_last_s:
            # vehicle time went backwards (reboot): keep the value, restart the time base
            self._window.clear()
            self._candidates.clear()
            if math.isfinite(self.value_v):
                self._window.append((t_s, self.value_v))
        if not math.isfinite(self.value_v):
            self._accept(t_s, v)
            return self.value_v
        dt_s = max(0.0, t_s - self._window[-1][0]) if self._window else 0.0
        allowed_v = p.max_rate_v_s * dt_s + p.jump_tolerance_v
        if abs(v - self.value_v) <= allowed_v:
            if self._candidates:  # an excursion that ended: it was noise
                self.rejected += len(self._candidates)
                self._candidates.clear()
            self._accept(t_s, v)
            return self.value_v
        self._candidates.append((t_s, v))
        self._t_last_s = t_s
        first_s = self._candidates[0][0]
        if t_s - first_s >= p.persist_s:
            values = [c[1] for c in self._candidates]
            centre = median(values)
            if all(abs(x - centre) <= p.jump_tolerance_v for x in values):
                self.steps += 1
                kept = [c for c in self._candidates if c[0] >= t_s - p.window_s]
                self._candidates.clear()
                self._window.clear()
                for tc, vc in kept:
                    self._window.append((tc, vc))
                self.accepted += len(kept)
                self.value_v = median(c[1] for c in kept)
            else:  # scattered garbage: drop the oldest and keep watching
                self.rejected += 1
                self._candidates.pop(0)
        return self.value_v

    def _accept(self, t_s: float, v: float) -> None:
        window = self._window
        window.append((t_s, v))
        horizon = t_s - self.params.window_s
        while len(window) > 1 and window[0][0] < horizon:
            window.popleft()
        self.accepted += 1
        self._t_last_s = t_s
        n = len(window)
        if n == 1:
            self.value_v = v
        elif n == 2:
            self.value_v = 0.5 * (window[0][1] + window[1][1])
        else:
            self.value_v = median(s[1] for s in window)
