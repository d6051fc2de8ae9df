"""PURE: the Tremblay-Dessaint LiPo pack as the vehicle experiences it (SPEC section 5).

Per cell, with x = used charge / capacity (0 full, 1 empty) and g = soc_full / (soc_full - x):

    v_cell = e0 - k * g * (x + i / q_as) - r * i + a * exp(-b * x)

(the polarisation term uses the instantaneous current for the filtered one). The pack is `cells`
cells in series delivering a demanded power P, so i = P / V_pack and V_pack solves
V^2 - n e V + n r_eff P = 0 with e the no-load cell voltage and r_eff = r + k g / q_as.
With E0 = 4.00 V, A = 0.20 V, K = 0.09 V, B = 14.4, soc_full = 1.13, 2.1 Ah, r = 12.21 mOhm and
P = 79.354 W this reproduces `gcs/data/lipo3s-hover-discharge.csv` (its SoC column is 1 - x) to
~0.1 mV and reaches 9.9 V at 1050 s. The pack is depleted at x >= 1 or when it cannot deliver the
demanded power. Everything here works on floats; nothing is mutated.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from vehicle_sim.params import BatteryParams

__all__ = [
    "BatteryState",
    "fresh_state",
    "no_load_cell_voltage_v",
    "solve_pack",
    "power_demand_w",
    "step",
    "measure_cells_mv",
    "remaining_frac",
]


@dataclass(frozen=True, slots=True)
class BatteryState:
    """True (noise-free) state of the pack.

    used_as: charge drawn since the pack was fresh (A*s); voltage_v and current_a: pack terminal
    voltage and current at the last step; energy_j: energy delivered; depleted: latched once empty.
    """

    used_as: float = 0.0
    voltage_v: float = 0.0
    current_a: float = 0.0
    energy_j: float = 0.0
    depleted: bool = False

    @property
    def consumed_mah(self) -> float:
        return self.used_as / 3.6


def no_load_cell_voltage_v(x: float, params: BatteryParams) -> float:
    """Cell voltage at zero current for discharged fraction x (0 <= x < soc_full)."""
    return (params.e0_v - params.k_v * params.soc_full * x / (params.soc_full - x)
            + params.a_v * math.exp(-params.b * x))


def solve_pack(used_as: float, power_w: float, params: BatteryParams) -> tuple[float, float] | None:
    """Terminal pack voltage and current delivering power_w at charge used_as; None if impossible."""
    return _solve(used_as, power_w, params, params.capacity_ah * params.capacity_scale * 3600.0)


def _solve(used_as: float, power_w: float, p: BatteryParams, q_as: float) -> tuple[float, float] | None:
    x = used_as / q_as
    if x >= 1.0:
        return None
    n = p.cells
    g = p.soc_full / (p.soc_full - x)
    e = n * (p.e0_v - p.k_v * g * x + p.a_v * math.exp(-p.b * x))
    if power_w <= 0.0:
        return e, 0.0
    disc = e * e - 4.0 * n * (p.cell_resistance_ohm + p.k_v * g / q_as) * power_w
    if disc < 0.0:
        return None
    v = 0.5 * (e + math.sqrt(disc))
    return v, power_w / v


def fresh_state(params: BatteryParams, power_w: float = 0.0) -> BatteryState:
    """A full pack under power_w."""
    solved = solve_pack(0.0, power_w, params)
    if solved is None:
        raise ValueError(f"a fresh pack cannot deliver {power_w} W")
    return BatteryState(0.0, solved[0], solved[1], 0.0, False)


def power_demand_w(airspeed_xy_m_s: float, climb_m_s: float, airborne: bool, armed: bool,
                   params: BatteryParams) -> float:
    """Electrical power the airframe draws (W).

    In the air: hover power + a quadratic term in horizontal airspeed + a linear term in climb
    rate (descent saves a little, never below half the hover power). On the ground: the armed
    idle or the disarmed avionics draw.
    """
    if airborne:
        p = params.hover_power_w + params.power_speed_w_s2_m2 * airspeed_xy_m_s * airspeed_xy_m_s
        if climb_m_s >= 0.0:
            p += params.power_climb_w_s_m * climb_m_s
        else:
            p += params.power_descent_w_s_m * climb_m_s
        return max(p, 0.5 * params.hover_power_w)
    return params.armed_idle_power_w if armed else params.idle_power_w


def step(state: BatteryState, power_w: float, dt_s: float, params: BatteryParams) -> BatteryState:
    """Discharge for dt_s at constant power_w (midpoint rule); returns the new state.

    A depleted pack stays depleted and delivers nothing; its voltage relaxes to the no-load value.
    """
    if state.depleted or dt_s <= 0.0:
        return state
    q_as = params.capacity_ah * params.capacity_scale * 3600.0
    # Midpoint rule; the predictor current is the last step's scaled to this step's power.
    i0 = state.current_a * power_w / (state.current_a * state.voltage_v) if state.current_a > 0.0 else 0.0
    if i0 <= 0.0:
        first = _solve(state.used_as, power_w, params, q_as)
        if first is None:
            return _depleted(state, params)
        i0 = first[1]
    mid = _solve(state.used_as + 0.5 * i0 * dt_s, power_w, params, q_as)
    if mid is None:
        return _depleted(state, params)
    used_as = state.used_as + mid[1] * dt_s
    energy_j = state.energy_j + power_w * dt_s
    end = _solve(used_as, power_w, params, q_as)
    if end is None:
        return _depleted(BatteryState(min(used_as, q_as), state.voltage_v, 0.0, energy_j, False), params)
    return BatteryState(used_as, end[0], end[1], energy_j, False)


def _depleted(state: BatteryState, params: BatteryParams) -> BatteryState:
    x = min(state.used_as / params.capacity_as, 1.0)
    v = params.cells * no_load_cell_voltage_v(x, params)
    return BatteryState(state.used_as, v, 0.0, state.energy_j, True)


def remaining_frac(state: BatteryState, nominal_capacity_ah: float) -> float:
    """Remaining fraction as a coulomb-counting autopilot reports it (nominal capacity, clamped)."""
    return min(1.0, max(0.0, 1.0 - state.used_as / (nominal_capacity_ah * 3600.0)))


def measure_cells_mv(state: BatteryState, params: BatteryParams,
                     rng: random.Random | None) -> tuple[int, ...]:
    """Cell voltages as the sensor reports them: bias (split over the cells), noise, quantisation (mV)."""
    n = params.cells
    cell_v = (state.voltage_v + params.voltage_bias_v) / n
    q = params.quantum_v
    noisy = params.cell_noise_v > 0.0 and rng is not None
    if not noisy:
        v = round(cell_v / q) * q if q > 0.0 else cell_v
        return (max(0, min(65534, round(v * 1000.0))),) * n
    out = []
    for _ in range(n):
        v = cell_v + rng.gauss(0.0, params.cell_noise_v)  # type: ignore[union-attr]
        if q > 0.0:
            v = round(v / q) * q
        out.append(max(0, min(65534, round(v * 1000.0))))
    return tuple(out)
