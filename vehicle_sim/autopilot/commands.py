"""The autopilot's MAVLink handlers: what a command or a setpoint asks, turned into `Autopilot` requests.

Two tables, which the vehicle's dispatch tables take in:
- `COMMANDS`: MAV_CMD -> `handler(vehicle, params, frame, now_s) -> MAV_RESULT` for COMMAND_LONG
  and COMMAND_INT (params p1..p7, with COMMAND_INT's x, y as degrees; `frame` its MAV_FRAME);
  the vehicle sends the COMMAND_ACK.
- `MESSAGES`: message id -> `handler(vehicle, msg, now_s)` for SET_MODE, SET_POSITION_TARGET_LOCAL_NED
  and the parameter protocol (PARAM_REQUEST_LIST / _READ, PARAM_SET).
`now_s` is vehicle time (the autopilot's clock). A handler sees the vehicle only through
`CommandedVehicle`; the conversions (setpoint frames, reposition targets) are plain functions.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Protocol

from vehicle_sim.autopilot.failsafe import Failsafes
from vehicle_sim.autopilot.machine import Autopilot, Setpoint
from vehicle_sim.autopilot.personality import (
    ACCEPTED,
    ARDUCOPTER,
    DENIED,
    PX4,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    FlightMode,
)
from vehicle_sim.geo import latlon_to_ned
from vehicle_sim.mavframe import FrameEncoder, mavlink
from vehicle_sim.params import VehicleParams
from vehicle_sim.physics.battery import BatteryState
from vehicle_sim.physics.dynamics import DynState
from vehicle_sim.protocol import (
    IGNORE_POS,
    IGNORE_VEL,
    IGNORE_YAW,
    IGNORE_YAW_RATE,
    SETPOINT_FRAMES,
)

__all__ = ["COMMANDS", "MESSAGES", "CommandedVehicle", "reposition_target", "setpoint_from_local_ned"]

M = mavlink
_isfinite = math.isfinite
Vec3 = tuple[float, float, float]


class _RejectCounter(Protocol):
    rejected_commands: int


class CommandedVehicle(Protocol):
    """What the handlers see of a vehicle (`SimVehicle`)."""

    pack_used: bool  # armed since the pack was fitted: the ground crew swaps it once it is back

    @property
    def params(self) -> VehicleParams: ...

    @property
    def autopilot(self) -> Autopilot: ...

    @property
    def failsafes(self) -> Failsafes: ...

    @property
    def state(self) -> DynState: ...

    @property
    def battery(self) -> BatteryState: ...

    @property
    def counters(self) -> _RejectCounter: ...

    @property
    def encoder(self) -> FrameEncoder: ...

    def since_boot_s(self, now_s: float) -> float:
        """Vehicle seconds since the autopilot (re)booted."""

    def ack(self, msg: Any, command: int, result: int) -> None:
        """Queue the COMMAND_ACK of `command` to the sender of `msg`."""

    def reply(self, frame: bytes) -> None:
        """Queue a frame for the next `advance()`."""


CommandHandler = Callable[[CommandedVehicle, tuple[float, ...], int, float], int]
MessageHandler = Callable[[CommandedVehicle, Any, float], None]


# ---- conversions ---------------------------------------------------------------------------
def setpoint_from_local_ned(msg: Any, dyn: DynState, now_s: float) -> Setpoint | None:
    """SET_POSITION_TARGET_LOCAL_NED -> a `Setpoint` in local NED of home, or None if it is refused
    (an unsupported frame, nothing to fly, a non-finite target). Body frames turn by the current
    yaw; offset frames add the current position."""
    mask = msg.type_mask
    frame = msg.coordinate_frame
    use_pos = (mask & IGNORE_POS) != IGNORE_POS
    use_vel = (mask & IGNORE_VEL) != IGNORE_VEL
    if frame not in SETPOINT_FRAMES or not (use_pos or use_vel):
        return None
    px, py, pz = dyn.pos_ned_m
    yaw_now = dyn.yaw_rad
    body = frame in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED)
    c, s = (math.cos(yaw_now), math.sin(yaw_now)) if body else (1.0, 0.0)
    pos = vel = None
    if use_pos:
        x = msg.x if not mask & 1 else 0.0
        y = msg.y if not mask & 2 else 0.0
        z = msg.z if not mask & 4 else 0.0
        if frame == M.MAV_FRAME_LOCAL_NED:
            pos = (x if not mask & 1 else px, y if not mask & 2 else py, z if not mask & 4 else pz)
        else:
            pos = (px + c * x - s * y, py + s * x + c * y, pz + z)
    if use_vel:
        vx = msg.vx if not mask & 8 else 0.0
        vy = msg.vy if not mask & 16 else 0.0
        vz = msg.vz if not mask & 32 else 0.0
        vel = (c * vx - s * vy, s * vx + c * vy, vz)
    yaw = None if mask & IGNORE_YAW else float(msg.yaw) + (yaw_now if body else 0.0)
    yaw_rate = None if mask & IGNORE_YAW_RATE else float(msg.yaw_rate)
    if ((pos is not None and not (_isfinite(pos[0]) and _isfinite(pos[1]) and _isfinite(pos[2])))
            or (vel is not None and not (_isfinite(vel[0]) and _isfinite(vel[1]) and _isfinite(vel[2])))):
        return None
    return Setpoint(pos, vel, yaw, yaw_rate, now_s)


def reposition_target(p: tuple[float, ...], frame: int, dyn: DynState, params: VehicleParams) -> Vec3 | None:
    """DO_REPOSITION params (p5 lat deg, p6 lon deg, p7 alt m; NaN or 0/0: keep) -> local NED (m);
    None if below home or more than 10 km away."""
    lat, lon, alt = p[4], p[5], p[6]
    here = dyn.pos_ned_m
    if math.isfinite(lat) and math.isfinite(lon) and not (lat == 0.0 and lon == 0.0):
        north, east = latlon_to_ned(params.home_lat_deg, params.home_lon_deg, lat, lon)
    else:
        north, east = here[0], here[1]
    if not math.isfinite(alt):
        down = here[2]
    elif frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
        down = -alt
    else:
        down = params.home_alt_m - alt
    if down > 0.0 or math.hypot(north - here[0], east - here[1]) > 10_000.0:
        return None
    return north, east, down


# ---- MAV_CMD handlers ----------------------------------------------------------------------
def handle_arm_disarm(v: CommandedVehicle, p: tuple[float, ...], frame: int, now_s: float) -> int:
    """p1 > 0.5 arms; p2 = 21196 forces (past the battery check; a disarm in flight)."""
    arm = p[0] > 0.5
    force = abs(p[1] - 21196.0) < 0.5
    failure = v.failsafes.prearm_failure(v.battery, v.state, v.since_boot_s(now_s)) if arm else None
    result = v.autopilot.request_arm(arm, force, now_s, v.state, failure)
    if arm and result == ACCEPTED:
        v.pack_used = True
    return result


def handle_takeoff(v: CommandedVehicle, p: tuple[float, ...], frame: int, now_s: float) -> int:
    """p7: ArduCopter altitude above home (m); PX4 AMSL (NaN: MIS_TAKEOFF_ALT, `request_takeoff`)."""
    ap = v.autopilot
    alt = p[6]
    if ap.personality is PX4 and math.isfinite(alt):
        alt = alt - v.params.home_alt_m
    return ap.request_takeoff(alt, now_s, v.state)


def handle_land(v: CommandedVehicle, p: tuple[float, ...], frame: int, now_s: float) -> int:
    """Both firmwares land where they are; p5/p6 (lat/lon) are not used (PX4 v1.14 Commander:
    "Landing at current position")."""
    ap = v.autopilot
    result = ap.request_mode(FlightMode.LAND, now_s, v.state)
    if result == ACCEPTED and ap.personality is PX4 and not ap.landed:
        ap.notify("info", "Landing at current position\t")  # PX4's tab: sent as an event too
    return result


def handle_return_to_launch(v: CommandedVehicle, p: tuple[float, ...], frame: int, now_s: float) -> int:
    return v.autopilot.request_mode(FlightMode.RTL, now_s, v.state)


def _no_such_mode(v: CommandedVehicle, custom_mode: float) -> int:
    """A mode the firmware does not have: ArduCopter says "No such mode N" and FAILED, PX4 DENIED."""
    ap = v.autopilot
    if ap.personality is ARDUCOPTER:
        ap.notify("rejected", f"No such mode {int(custom_mode)}")
    return ap.personality.unknown_mode_result


def handle_mission_start(v: CommandedVehicle, p: tuple[float, ...], frame: int, now_s: float) -> int:
    """MAV_CMD_MISSION_START. ArduCopter: AUTO and "auto armed" (a landed, armed vehicle takes
    off; p1/p2 unused). PX4 (Commander): with a mission and p1 (first item) in -1..count-1,
    AUTO.MISSION and an arm; no mission: "Mission start denied! No valid mission"."""
    ap = v.autopilot
    if ap.personality is not PX4:
        return ap.start_mission(now_s, v.state)
    total = len(ap.mission.items)
    if not total:
        ap.notify("rejected", "Mission start denied! No valid mission")
        return DENIED
    if not (math.isfinite(p[0]) and -1 <= p[0] < total):
        return DENIED
    if ap.request_mode(FlightMode.AUTO, now_s, v.state) == ACCEPTED \
            and handle_arm_disarm(v, (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), frame, now_s) == ACCEPTED:
        return ACCEPTED
    return TEMPORARILY_REJECTED


def handle_do_set_mode(v: CommandedVehicle, p: tuple[float, ...], frame: int, now_s: float) -> int:
    ap = v.autopilot
    if not int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return DENIED
    mode = ap.personality.mode_from_do_set_mode(p[0], p[1], p[2])
    return _no_such_mode(v, p[1]) if mode is None else ap.request_mode(mode, now_s, v.state)


def handle_do_reposition(v: CommandedVehicle, p: tuple[float, ...], frame: int, now_s: float) -> int:
    target = reposition_target(p, frame, v.state, v.params)
    return DENIED if target is None else v.autopilot.request_reposition(target, v.state)


def handle_do_change_speed(v: CommandedVehicle, p: tuple[float, ...], frame: int, now_s: float) -> int:
    """p2: horizontal speed (m/s), capped at the airframe's maximum."""
    if p[1] > 0.0:
        v.autopilot.set_setting("speed_xy_m_s", min(p[1], v.params.dynamics.max_speed_xy_m_s))
        return ACCEPTED
    return DENIED


COMMANDS: dict[int, CommandHandler] = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: handle_arm_disarm,
    M.MAV_CMD_NAV_TAKEOFF: handle_takeoff,
    M.MAV_CMD_NAV_LAND: handle_land,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: handle_return_to_launch,
    M.MAV_CMD_DO_SET_MODE: handle_do_set_mode,
    M.MAV_CMD_DO_REPOSITION: handle_do_reposition,
    M.MAV_CMD_DO_CHANGE_SPEED: handle_do_change_speed,
    M.MAV_CMD_MISSION_START: handle_mission_start,
}


# ---- message handlers ----------------------------------------------------------------------
def handle_set_mode(v: CommandedVehicle, msg: Any, now_s: float) -> None:
    """SET_MODE (custom mode only), acknowledged as MAV_CMD_DO_SET_MODE."""
    ap = v.autopilot
    if not msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        result = UNSUPPORTED
    else:
        mode = ap.personality.mode_from_custom(msg.custom_mode)
        result = _no_such_mode(v, msg.custom_mode) if mode is None else ap.request_mode(mode, now_s, v.state)
    v.ack(msg, M.MAV_CMD_DO_SET_MODE, result)


def handle_set_position_target_local_ned(v: CommandedVehicle, msg: Any, now_s: float) -> None:
    """A setpoint the autopilot refuses (or cannot read) counts as a rejected command."""
    sp = setpoint_from_local_ned(msg, v.state, now_s)
    if sp is None or not v.autopilot.handle_setpoint(sp):
        v.counters.rejected_commands += 1


def handle_param_request_list(v: CommandedVehicle, msg: Any, now_s: float) -> None:
    for i in range(len(v.autopilot.personality.params)):
        v.reply(_param_value(v, i))


def handle_param_request_read(v: CommandedVehicle, msg: Any, now_s: float) -> None:
    idx = _param_index(v.autopilot, msg.param_id, msg.param_index)
    if idx is not None:
        v.reply(_param_value(v, idx))


def handle_param_set(v: CommandedVehicle, msg: Any, now_s: float) -> None:
    """A known parameter takes a finite value; the reply is its PARAM_VALUE either way."""
    ap = v.autopilot
    idx = _param_index(ap, msg.param_id, -1)
    if idx is None:
        return
    spec = ap.personality.params[idx]
    value = ap.personality.decode_param(spec, msg.param_value)
    if math.isfinite(value):
        ap.set_setting(spec.key, value)
    v.reply(_param_value(v, idx))


def _param_index(ap: Autopilot, param_id: Any, index: int) -> int | None:
    specs = ap.personality.params
    if index is not None and index >= 0:
        return index if index < len(specs) else None
    name = param_id.decode("ascii", "ignore") if isinstance(param_id, bytes) else str(param_id)
    name = name.rstrip("\x00")
    for i, spec in enumerate(specs):
        if spec.name == name:
            return i
    return None


def _param_value(v: CommandedVehicle, idx: int) -> bytes:
    ap = v.autopilot
    specs = ap.personality.params
    spec = specs[idx]
    raw = ap.personality.encode_param(spec, ap.settings[spec.key])
    return v.encoder.encode(M.MAVLink_param_value_message, spec.name.encode("ascii"), raw,
                            spec.mav_type, len(specs), idx)


MESSAGES: dict[int, MessageHandler] = {
    M.MAVLINK_MSG_ID_SET_MODE: handle_set_mode,
    M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: handle_set_position_target_local_ned,
    M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: handle_param_request_list,
    M.MAVLINK_MSG_ID_PARAM_REQUEST_READ: handle_param_request_read,
    M.MAVLINK_MSG_ID_PARAM_SET: handle_param_set,
}
