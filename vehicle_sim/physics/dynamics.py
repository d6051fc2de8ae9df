"""PURE: translational multirotor dynamics in the local NED frame of home (z down, ground at z = 0).

The autopilot hands `step` a `Command`: a velocity target, a position target (with optional
velocity feed-forward), or motors off. The velocity tracks the (limited) target with a first-order
lag, integrated exactly over the step (x(t) = v_c t + (v0 - v_c) tau (1 - e^{-t/tau})), with the
change per step capped by the acceleration limit. Position targets become velocity targets through
a proportional position loop. Ground contact: the vehicle cannot go below z = 0, stops there and is
`on_ground`; it lifts off only when commanded to climb with motors on. Motors off in the air: it
falls (gravity with a linear drag). Optional gusts (an Ornstein-Uhlenbeck velocity disturbance) and
a position random walk come from the `rng` handed in, so a seed fixes the trajectory. Vectors are
3-tuples of floats (this runs ~10^6 times per simulated fleet-hour; numpy would dominate the cost).
Inputs are never mutated.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from enum import IntEnum

from vehicle_sim.params import DynamicsParams

__all__ = ["CommandKind", "Command", "DynState", "step", "GRAVITY_M_S2"]

GRAVITY_M_S2 = 9.80665
Vec3 = tuple[float, float, float]
_ZERO: Vec3 = (0.0, 0.0, 0.0)


class CommandKind(IntEnum):
    MOTORS_OFF = 0
    VELOCITY = 1
    POSITION = 2


_MOTORS_OFF, _POSITION = CommandKind.MOTORS_OFF, CommandKind.POSITION  # Enum attribute access is slow


@dataclass(frozen=True, slots=True)
class Command:
    """What the autopilot asks of the airframe.

    VELOCITY: track vel_ned_m_s. POSITION: fly to pos_ned_m, adding vel_ned_m_s as feed-forward.
    yaw_rad: heading target (None keeps the heading); yaw_rate_rad_s used when yaw_rad is None.
    speed_xy_m_s / speed_up_m_s / speed_down_m_s: limits for this command (None: the params').
    """

    kind: CommandKind = CommandKind.MOTORS_OFF
    vel_ned_m_s: Vec3 = _ZERO
    pos_ned_m: Vec3 | None = None
    yaw_rad: float | None = None
    yaw_rate_rad_s: float = 0.0
    speed_xy_m_s: float | None = None
    speed_up_m_s: float | None = None
    speed_down_m_s: float | None = None


@dataclass(frozen=True, slots=True)
class DynState:
    """pos_ned_m, vel_ned_m_s (ground velocity, gusts included), accel_ned_m_s2 (mean over the
    last step), yaw_rad, yaw_rate_rad_s, on_ground, gust_ned_m_s (disturbance state)."""

    pos_ned_m: Vec3 = _ZERO
    vel_ned_m_s: Vec3 = _ZERO
    accel_ned_m_s2: Vec3 = _ZERO
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    on_ground: bool = True
    gust_ned_m_s: Vec3 = _ZERO


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _target_velocity(state: DynState, cmd: Command, p: DynamicsParams) -> Vec3:
    vn, ve, vd = cmd.vel_ned_m_s
    if cmd.kind == _POSITION and cmd.pos_ned_m is not None:
        k = p.position_gain_1_s
        px, py, pz = state.pos_ned_m
        tx, ty, tz = cmd.pos_ned_m
        vn += k * (tx - px)
        ve += k * (ty - py)
        vd += k * (tz - pz)
    vmax = p.max_speed_xy_m_s if cmd.speed_xy_m_s is None else min(cmd.speed_xy_m_s, p.max_speed_xy_m_s)
    h = math.hypot(vn, ve)
    if h > vmax:
        s = vmax / h
        vn *= s
        ve *= s
    up = p.max_speed_up_m_s if cmd.speed_up_m_s is None else min(cmd.speed_up_m_s, p.max_speed_up_m_s)
    dn = p.max_speed_down_m_s if cmd.speed_down_m_s is None else min(cmd.speed_down_m_s, p.max_speed_down_m_s)
    if vd < -up:
        vd = -up
    elif vd > dn:
        vd = dn
    return vn, ve, vd


def _step_yaw(state: DynState, cmd: Command, dt_s: float, p: DynamicsParams) -> tuple[float, float]:
    rmax = p.max_yaw_rate_rad_s
    if cmd.yaw_rad is not None:
        err = _wrap_pi(cmd.yaw_rad - state.yaw_rad)
        if abs(err) <= rmax * dt_s:
            return _wrap_pi(cmd.yaw_rad), err / dt_s
        rate = math.copysign(rmax, err)
    else:
        rate = max(-rmax, min(rmax, cmd.yaw_rate_rad_s))
    return _wrap_pi(state.yaw_rad + rate * dt_s), rate


def step(state: DynState, command: Command, dt_s: float, params: DynamicsParams,
         rng: random.Random | None = None) -> DynState:
    """Advance the airframe by dt_s under command; returns the new state (inputs untouched)."""
    if dt_s <= 0.0:
        return state
    p = params
    px, py, pz = state.pos_ned_m
    vx, vy, vz = state.vel_ned_m_s
    gx, gy, gz = state.gust_ned_m_s

    if command.kind == _MOTORS_OFF:
        if state.on_ground:
            return DynState(state.pos_ned_m, _ZERO, _ZERO, state.yaw_rad, 0.0, True, _ZERO)
        e = math.exp(-p.fall_drag_1_s * dt_s)
        nvx, nvy = vx * e, vy * e
        nvz = vz + GRAVITY_M_S2 * dt_s - p.fall_drag_1_s * vz * dt_s
        npx = px + 0.5 * (vx + nvx) * dt_s
        npy = py + 0.5 * (vy + nvy) * dt_s
        npz = pz + 0.5 * (vz + nvz) * dt_s
        if npz >= 0.0:
            return DynState((npx, npy, 0.0), _ZERO, _ZERO, state.yaw_rad, 0.0, True, _ZERO)
        acc = ((nvx - vx) / dt_s, (nvy - vy) / dt_s, (nvz - vz) / dt_s)
        return DynState((npx, npy, npz), (nvx, nvy, nvz), acc, state.yaw_rad, 0.0, False, _ZERO)

    cx, cy, cz = _target_velocity(state, command, p)
    yaw, yaw_rate = _step_yaw(state, command, dt_s, p)
    if state.on_ground and cz >= -1e-3:
        # Motors spinning on the ground without a climb demand: stays put.
        return DynState(state.pos_ned_m, _ZERO, _ZERO, yaw, yaw_rate, True, _ZERO)

    # Tracked (controller) velocity = ground velocity minus the gust disturbance.
    ux, uy, uz = vx - gx, vy - gy, vz - gz
    tau = p.time_constant_s
    e = math.exp(-dt_s / tau)
    nux = cx + (ux - cx) * e
    nuy = cy + (uy - cy) * e
    nuz = cz + (uz - cz) * e
    dux, duy, duz = nux - ux, nuy - uy, nuz - uz
    dv = math.sqrt(dux * dux + duy * duy + duz * duz)
    dv_max = p.max_accel_m_s2 * dt_s
    if dv > dv_max:
        s = dv_max / dv
        nux, nuy, nuz = ux + dux * s, uy + duy * s, uz + duz * s
        # Saturated: constant acceleration over the step.
        dx = 0.5 * (ux + nux) * dt_s
        dy = 0.5 * (uy + nuy) * dt_s
        dz = 0.5 * (uz + nuz) * dt_s
    else:
        f = tau * (1.0 - e)
        dx = cx * dt_s + (ux - cx) * f
        dy = cy * dt_s + (uy - cy) * f
        dz = cz * dt_s + (uz - cz) * f

    if p.gust_std_m_s > 0.0 and rng is not None:
        eg = math.exp(-dt_s / p.gust_time_constant_s)
        sg = p.gust_std_m_s * math.sqrt(1.0 - eg * eg)
        ngx = gx * eg + sg * rng.gauss(0.0, 1.0)
        ngy = gy * eg + sg * rng.gauss(0.0, 1.0)
        ngz = gz * eg + 0.3 * sg * rng.gauss(0.0, 1.0)
    else:
        ngx, ngy, ngz = gx, gy, gz
    dx += 0.5 * (gx + ngx) * dt_s
    dy += 0.5 * (gy + ngy) * dt_s
    dz += 0.5 * (gz + ngz) * dt_s
    if p.position_noise_m_sqrt_s > 0.0 and rng is not None:
        sn = p.position_noise_m_sqrt_s * math.sqrt(dt_s)
        dx += sn * rng.gauss(0.0, 1.0)
        dy += sn * rng.gauss(0.0, 1.0)

    nvx, nvy, nvz = nux + ngx, nuy + ngy, nuz + ngz
    npz = pz + dz
    if npz >= 0.0:
        # Touchdown (or still pressed on the ground): no sinking, no sliding.
        return DynState((px + dx, py + dy, 0.0), _ZERO, _ZERO, yaw, yaw_rate, True, _ZERO)
    acc = ((nvx - vx) / dt_s, (nvy - vy) / dt_s, (nvz - vz) / dt_s)
    return DynState((px + dx, py + dy, npz), (nvx, nvy, nvz), acc, yaw, yaw_rate, False, (ngx, ngy, ngz))
