"""A filtered dv/dt estimate from voltage samples, for when no battery model is used (pure)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from gcs.common.errors import BatteryModelError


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
