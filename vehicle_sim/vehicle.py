"""One simulated quadrotor, sans-I/O: MAVLink datagrams and the time in, MAVLink datagrams out.

    v = SimVehicle(VehicleParams(system_id=1, personality="px4"), seed=7)
    v.receive(datagram, now_s)          # parsed at once (garbage counted), handled in time order
    frames = v.advance(now_s)           # steps physics/battery to now_s; one MAVLink 2 frame each

`now_s` is the caller's clock (real, scaled or virtual); the vehicle boots at `boot_s` and stamps
time_boot_ms in that clock minus the boot time. Nothing here reads a clock, sleeps or touches a
socket; the same seed and the same inputs give the same bytes.

Public surface: `receive`, `advance`, `reboot(now_s)`, `set_stream_rate(msg_id, hz)`,
`stream_rates_hz()`; read-only views `system_id`, `time_s`, `mode_name`, `armed`, `landed`,
`voltage_v` (true pack voltage), `state` (`dynamics.DynState`), `battery` (`battery.BatteryState`),
`autopilot` (`autopilot.Autopilot`: settings, mode), `counters` (`SimCounters`), `events`
(`SimEvent` list), `last_gcs_heartbeat_s` and `signer` (`signing.VehicleSigner`, None unsigned).
Sent from component 1: HEARTBEAT at 1 Hz; SYS_STATUS, GPS_RAW_INT, ATTITUDE, LOCAL_POSITION_NED,
GLOBAL_POSITION_INT, VFR_HUD, BATTERY_STATUS, HOME_POSITION, EXTENDED_SYS_STATE at requested rates
(SET_MESSAGE_INTERVAL; REQUEST_DATA_STREAM on ArduCopter; REQUEST_MESSAGE once); AUTOPILOT_VERSION
on request; COMMAND_ACK, PARAM_VALUE, TIMESYNC replies; STATUSTEXT for events.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field
from typing import Any

from vehicle_sim import battery as bat
from vehicle_sim import dynamics as dyn
from vehicle_sim import fastpaths
from vehicle_sim.autopilot import (
    ACCEPTED,
    ARDUCOPTER,
    DENIED,
    PX4,
    UNSUPPORTED,
    Autopilot,
    FlightMode,
    Setpoint,
)
from vehicle_sim.geo import latlon_to_ned, ned_to_latlon
from vehicle_sim.mavdecode import decode_single
from vehicle_sim.mavframe import FrameEncoder, mavlink, new_parser
from vehicle_sim.params import VehicleParams
from vehicle_sim.protocol import (
    CAPABILITIES,
    DATA_STREAMS,
    IGNORE_POS,
    IGNORE_VEL,
    IGNORE_YAW,
    IGNORE_YAW_RATE,
    NO_EXT_CELLS,
    ON_REQUEST_ONLY,
    SENSORS,
    SETPOINT_FRAMES,
    SEVERITY,
    STREAMABLE_MESSAGES,
    UINT16_MAX,
    UNUSED_CELLS,
    addressed_elsewhere,
)
from vehicle_sim.signing import VehicleSigner

__all__ = ["SimVehicle", "SimCounters", "SimEvent", "STREAMABLE_MESSAGES"]

M = mavlink
_US = 1_000_000
_MOTORS_OFF = dyn.CommandKind.MOTORS_OFF  # Enum attribute access is slow on the physics path
_isfinite = math.isfinite


@dataclass
class SimCounters:
    """Counters for tests and benchmarks (monotonic over the vehicle's life)."""

    received_messages: int = 0
    garbage_bytes: int = 0
    ignored_messages: int = 0          # addressed to another system/component
    rejected_commands: int = 0         # COMMAND_ACK result not ACCEPTED, or setpoints refused
    sent_frames: int = 0
    swaps: int = 0
    depletions: int = 0
    depletions_in_air: int = 0
    low_battery_warnings: int = 0
    failsafes: int = 0
    reboots: int = 0
    signing_rejected: int = 0          # dropped by signing (per reason: signer.counters)

    def as_dict(self) -> dict[str, int]:
        return dict(vars(self))


@dataclass(frozen=True, slots=True)
class SimEvent:
    """t_s: caller's clock; kind: 'swap' | 'depleted' | 'low_battery' | 'critical_battery' |
    'failsafe' | 'rejected' | 'landed' | 'disarmed' | 'crash' | 'reboot' | 'signing_rejected'
    (not sent; text: the reason); text as in STATUSTEXT."""

    t_s: float
    kind: str
    text: str


@dataclass(slots=True)
class _Incoming:
    t_us: int
    msg: Any = field(repr=False)


class SimVehicle:
    """A MAVLink quadrotor (ArduCopter or PX4 personality) with a Tremblay-Dessaint LiPo pack."""

    def __init__(self, params: VehicleParams, seed: int = 0, boot_s: float = 0.0) -> None:
        self.params = params
        self.seed = seed
        self._start_s = boot_s
        self._boot_us = 0
        self._t_us = 0
        self._step_us = round(params.physics_step_s * _US)
        self._rng_dyn = random.Random(f"{seed}:dynamics")
        self._rng_bat = random.Random(f"{seed}:battery")
        self.counters = SimCounters()
        self.events: list[SimEvent] = []
        self._out: list[bytes] = []
        self._inbox: list[_Incoming] = []
        self._parser = new_parser()
        self._system_id = params.system_id
        self._enc = FrameEncoder(params.system_id, params.component_id)
        self.autopilot = Autopilot(params, self._on_autopilot_event)
        self.state = dyn.DynState()
        self._bparams = params.battery
        self.battery = bat.fresh_state(self._bparams, bat.power_demand_w(0.0, 0.0, False, False, self._bparams))
        self._cells_t_us = -1
        self._latlon_t_us = -1
        self._latlon = (0, 0)
        self._cells: tuple[int, ...] = ()
        self._pack_used = False
        self._swap_since_s: float | None = None
        self._low_since_s: float | None = None
        self._low_warned = False
        self._crit_warned = False
        self._failsafe_done = False
        self._crashed = False
        self._cos_lat = math.cos(math.radians(params.home_lat_deg))
        self._streams: dict[int, int] = {}
        self._next_due: dict[int, int] = {}
        self._stream_plan: tuple[tuple[int, int, Any], ...] = ()  # (msg_id, interval_us, builder) by id
        self._next_any_us = 0
        self._reset_streams()
        self.last_gcs_heartbeat_s: float | None = None
        self.signer = VehicleSigner(params.signing) if params.signing is not None else None

    # ---- public API ----------------------------------------------------------------------
    @property
    def system_id(self) -> int:
        return self._system_id

    @property
    def time_s(self) -> float:
        """Caller-clock time the vehicle has been advanced to."""
        return self._start_s + self._t_us / _US

    @property
    def mode_name(self) -> str:
        return self.autopilot.mode_name()

    @property
    def armed(self) -> bool:
        return self.autopilot.armed

    @property
    def landed(self) -> bool:
        return self.autopilot.landed

    @property
    def voltage_v(self) -> float:
        """True (noise-free, unbiased) pack voltage."""
        return self.battery.voltage_v

    def receive(self, datagram: bytes, now_s: float) -> None:
        """Parse a datagram (MAVLink 1 or 2 frames; garbage is skipped and counted, a partial frame
        at its end too); the messages are handled at now_s by advance(). Never raises."""
        t_us = self._to_us(now_s)
        mav = self._parser
        before = mav.buf_len()
        if addressed_elsewhere(datagram, self._system_id):
            # Shared port: every vehicle sees every datagram; skip the full parse of other's traffic.
            self.counters.received_messages += 1
            self.counters.ignored_messages += 1
            return
        fast = decode_single(datagram) if before == 0 and fastpaths.ENABLED else None
        if fast is not None:  # one whole frame of a common uplink message: as pymavlink would parse it
            self.counters.received_messages += 1
            if self.signer is None or not self._signing_rejected(fast, now_s):
                self._inbox.append(_Incoming(t_us, fast))
            return
        try:
            msgs = mav.parse_buffer(bytes(datagram)) or []
        except Exception:  # a malformed frame must never stop the vehicle
            msgs = []
            self.counters.garbage_bytes += len(datagram)
            return
        framed = 0
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                continue
            framed += len(msg.get_msgbuf())
            self.counters.received_messages += 1
            if self.signer is not None and self._signing_rejected(msg, now_s):
                continue
            self._inbox.append(_Incoming(t_us, msg))
        # A UDP datagram carries whole frames: a partial frame left at its end is garbage, and is
        # dropped so that it cannot swallow the next datagram's first frame.
        garbage = before + len(datagram) - framed
        if mav.buf_len() > 0:
            self._parser = new_parser()
        if garbage > 0:
            self.counters.garbage_bytes += garbage

    def advance(self, now_s: float) -> list[bytes]:
        """Step physics and battery to now_s, handle received messages in time order; frames out.

        Physics runs on a fixed grid of `physics_step_s` (plus stream due times), so the vehicle's
        own time is the last grid point <= now_s; a message received after it is handled at once
        (at most one step early), its reply goes out in this call.
        """
        self._run_to(round((now_s - self._start_s) * _US))
        out = self._out
        self._out = []
        self.counters.sent_frames += len(out)
        if self.signer is not None:
            out = self.signer.sign_all(out, now_s)
        return out

    def _signing_rejected(self, msg: Any, now_s: float) -> bool:
        reason = self.signer.check(bytes(msg.get_msgbuf()), now_s)  # type: ignore[union-attr]
        if reason is not None:
            self.counters.signing_rejected += 1
            self.events.append(SimEvent(now_s, "signing_rejected", reason))
        return reason is not None

    def reboot(self, now_s: float) -> None:
        """Autopilot reboot at now_s: time_boot_ms restarts, stream rates return to defaults, the
        parser and sequence reset, SYSID/MAV_SYS_ID changes take effect; the airframe (and a flying
        vehicle's motion) is unchanged. Frames due before now_s come with the next advance()."""
        self._run_to(self._to_us(now_s))
        self._boot_us = self._t_us
        self._system_id = int(self.autopilot.settings["system_id"])
        self._enc = FrameEncoder(self._system_id, self.params.component_id)
        self._parser = new_parser()
        self._inbox.clear()
        self.autopilot.reboot()
        self._reset_streams()
        self.counters.reboots += 1
        self._event("reboot", "Rebooted", send=False)

    def _run_to(self, target: int) -> None:
        step_us = self._step_us
        while True:
            t = self._t_us
            if self._inbox:
                self._handle_inbox(t)
            if self._next_any_us <= t:
                self._emit_due(t)
            t_next = (t // step_us + 1) * step_us
            if self._next_any_us < t_next:
                t_next = self._next_any_us
            if t_next > target:
                break
            self._physics(t_next - t)
            self._t_us = t_next
        if self._inbox:
            self._handle_inbox(target)

    def _handle_inbox(self, t_us: int) -> None:
        """Handle the received messages stamped <= t_us, in arrival order."""
        inbox = self._inbox
        ready = [item for item in inbox if item.t_us <= t_us]
        if not ready:
            return
        self._inbox = [] if len(ready) == len(inbox) else [item for item in inbox if item.t_us > t_us]
        for item in ready:
            self._handle(item.msg)

    def set_stream_rate(self, msg_id: int, rate_hz: float) -> bool:
        """Stream msg_id at rate_hz (<= 0 stops it). False if the message cannot be streamed."""
        if msg_id not in STREAMABLE_MESSAGES:
            return False
        if rate_hz <= 0.0:
            self._streams.pop(msg_id, None)
            self._next_due.pop(msg_id, None)
        else:
            interval = max(1, round(_US / rate_hz))
            self._streams[msg_id] = interval
            # Aligned to multiples of the interval in vehicle time: streams of one rate share ticks.
            self._next_due[msg_id] = (self._t_us // interval + 1) * interval
        self._next_any_us = min(self._next_due.values()) if self._next_due else 1 << 62
        self._plan_streams()
        return True

    def _plan_streams(self) -> None:
        """What _emit_due walks: the streams in message-id order with their interval and builder."""
        self._stream_plan = tuple((m, iv, _BUILDERS[m]) for m, iv in sorted(self._streams.items()))

    def stream_rates_hz(self) -> dict[int, float]:
        return {m: _US / iv for m, iv in self._streams.items()}

    # ---- time and streams ------------------------------------------------------------------
    def _to_us(self, now_s: float) -> int:
        return round((now_s - self._start_s) * _US)

    def _reset_streams(self) -> None:
        self._streams.clear()
        self._next_due.clear()
        self._plan_streams()
        rates = self.params.stream_rates_hz
        if rates is None:
            rates = self.autopilot.personality.default_streams_hz
        self.set_stream_rate(M.MAVLINK_MSG_ID_HEARTBEAT, 1.0)
        for msg_id, hz in rates.items():
            self.set_stream_rate(int(msg_id), float(hz))
        # The first HEARTBEAT goes out at boot.
        self._next_due[M.MAVLINK_MSG_ID_HEARTBEAT] = self._t_us
        self._next_any_us = self._t_us

    def _emit_due(self, t: int) -> None:
        due = self._next_due
        out = self._out
        next_any = 1 << 62
        for msg_id, iv, build in self._stream_plan:
            d = due[msg_id]
            if d <= t:
                out.append(build(self))
                d += iv
                if d <= t:
                    d = (t // iv + 1) * iv
                due[msg_id] = d
            if d < next_any:
                next_any = d
        self._next_any_us = next_any

    # ---- physics -------------------------------------------------------------------------
    def _physics(self, dt_us: int) -> None:
        dt_s = dt_us / _US
        t_s = self._t_us / _US
        ap = self.autopilot
        old = self.state
        cmd = ap.update(t_s, old)
        dp = self.params.dynamics
        new = dyn.step(old, cmd, dt_s, dp, self._rng_dyn)
        if not old.on_ground and new.on_ground and cmd.kind == _MOTORS_OFF:
            self._crashed = True
            self._event("crash", "Crashed: hit the ground without power")
        self.state = new
        bp = self._bparams
        if not new.on_ground and ap.armed:
            v = new.vel_ned_m_s
            w = dp.wind_ned_m_s
            power = bat.power_demand_w(math.hypot(v[0] - w[0], v[1] - w[1]), -v[2], True, True, bp)
        else:
            power = bat.power_demand_w(0.0, 0.0, False, ap.armed, bp)
        was_depleted = self.battery.depleted
        self.battery = battery = bat.step(self.battery, power, dt_s, bp)
        t_end = t_s + dt_s
        if battery.depleted and not was_depleted:
            self._on_depleted()
        self._monitor_battery(t_end)
        self._monitor_swap(t_end)

    def _on_depleted(self) -> None:
        ap = self.autopilot
        self.counters.depletions += 1
        in_air = not self.state.on_ground
        if in_air:
            self.counters.depletions_in_air += 1
        if ap.armed or in_air:
            ap.fail_motors()
        self._event("depleted", "Battery depleted: motors stopped" + (" in flight" if in_air else ""))

    def _monitor_battery(self, t_s: float) -> None:
        if self.battery.depleted:
            return
        ap = self.autopilot
        s = ap.settings
        if ap.personality is ARDUCOPTER:
            v = self.battery.voltage_v + self._bparams.voltage_bias_v
            low = s["low_voltage_v"] > 0.0 and v < s["low_voltage_v"]
            crit = s["critical_voltage_v"] > 0.0 and v < s["critical_voltage_v"]
            if low or crit:
                if self._low_since_s is None:
                    self._low_since_s = t_s
                if t_s - self._low_since_s < s["low_battery_timer_s"]:
                    return
            else:
                self._low_since_s = None
                return
        else:
            rem = bat.remaining_frac(self.battery, s["capacity_mah"] / 1000.0)
            low = rem < s["low_remaining_frac"]
            crit = rem < s["critical_remaining_frac"]
        if low and not self._low_warned:
            self._low_warned = True
            self.counters.low_battery_warnings += 1
            if ap.personality is ARDUCOPTER:
                self._event("low_battery", f"Battery 1 is low {self.battery.voltage_v:.2f}V used "
                                           f"{self.battery.consumed_mah:.0f} mAh")
            else:
                self._event("low_battery", "Low battery level! Return advised")
        if crit and not self._crit_warned:
            self._crit_warned = True
            self._event("critical_battery", "Battery 1 is critical" if ap.personality is ARDUCOPTER
                        else "Critical battery level! Land now")
        action = ap.failsafe_action()
        if low and action != "none" and not self._failsafe_done and ap.armed and not ap.landed:
            self._failsafe_done = True
            self.counters.failsafes += 1
            ap.enter_failsafe(action, self.state)
            self._event("failsafe", f"Battery failsafe: {ap.mode_name()}")

    def _monitor_swap(self, t_s: float) -> None:
        ap = self.autopilot
        p = self.state.pos_ned_m
        at_base = (self._pack_used and not ap.armed and ap.landed
                   and math.hypot(p[0], p[1]) <= self.params.swap_radius_m)
        if not at_base:
            self._swap_since_s = None
            return
        if self._swap_since_s is None:
            self._swap_since_s = t_s
        if t_s - self._swap_since_s >= self.params.swap_s:
            self.battery = bat.fresh_state(self._bparams, bat.power_demand_w(0.0, 0.0, False, False, self._bparams))
            self._pack_used = False
            self._swap_since_s = None
            self._low_since_s = None
            self._low_warned = self._crit_warned = self._failsafe_done = False
            self._crashed = False
            ap.motors_failed = False
            self.counters.swaps += 1
            self._event("swap", "Battery swapped")

    # ---- events --------------------------------------------------------------------------
    def _on_autopilot_event(self, kind: str, text: str) -> None:
        if kind == "rejected":
            # COMMAND_ACK carries the refusal; the text is what the autopilot would say.
            self._event(kind, text)
            return
        self._event(kind, text)

    def _event(self, kind: str, text: str, send: bool = True) -> None:
        self.events.append(SimEvent(self.time_s, kind, text))
        if send:
            self._out.append(self._enc.encode(M.MAVLink_statustext_message,
                                              SEVERITY.get(kind, M.MAV_SEVERITY_INFO),
                                              text[:50].encode("ascii", "replace"), 0, 0))

    # ---- incoming ------------------------------------------------------------------------
    def _addressed_to_me(self, msg: Any) -> bool:
        ts = getattr(msg, "target_system", 0)
        if ts not in (0, self._system_id):
            return False
        tc = getattr(msg, "target_component", 0)
        return tc in (0, self.params.component_id)

    def _handle(self, msg: Any) -> None:
        if not self._addressed_to_me(msg):
            self.counters.ignored_messages += 1
            return
        mid = msg.get_msgId()
        handler = _HANDLERS.get(mid)
        if handler is not None:
            handler(self, msg)

    def _now_s(self) -> float:
        return self._t_us / _US

    def _ack(self, msg: Any, command: int, result: int) -> None:
        if result != ACCEPTED:
            self.counters.rejected_commands += 1
        self._out.append(self._enc.encode(M.MAVLink_command_ack_message, command, result, 0, 0,
                                          msg.get_srcSystem(), msg.get_srcComponent()))

    def _handle_heartbeat(self, msg: Any) -> None:
        if msg.get_srcSystem() == int(self.autopilot.settings["gcs_system_id"]) or msg.type == M.MAV_TYPE_GCS:
            self.last_gcs_heartbeat_s = self.time_s

    def _handle_timesync(self, msg: Any) -> None:
        if msg.tc1 == 0:  # a request: answer with our time (ns) and echo theirs
            self._out.append(self._enc.encode(M.MAVLink_timesync_message,
                                              max(1, (self._t_us - self._boot_us) * 1000), msg.ts1))

    def _handle_command_long(self, msg: Any) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(msg, msg.command, params, M.MAV_FRAME_GLOBAL)

    def _handle_command_int(self, msg: Any) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x / 1e7, msg.y / 1e7, msg.z)
        self._command(msg, msg.command, params, msg.frame)

    def _reposition_target(self, p: tuple[float, ...], frame: int) -> tuple[float, float, float] | None:
        """DO_REPOSITION params (p5 lat deg, p6 lon deg, p7 alt) -> local NED; None if invalid."""
        lat, lon, alt = p[4], p[5], p[6]
        here = self.state.pos_ned_m
        if math.isfinite(lat) and math.isfinite(lon) and not (lat == 0.0 and lon == 0.0):
            north, east = latlon_to_ned(self.params.home_lat_deg, self.params.home_lon_deg, lat, lon)
        else:
            north, east = here[0], here[1]
        if not math.isfinite(alt):
            down = here[2]
        elif frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            down = -alt
        else:
            down = self.params.home_alt_m - alt
        if down > 0.0 or math.hypot(north - here[0], east - here[1]) > 10_000.0:
            return None
        return north, east, down

    def _command(self, msg: Any, command: int, p: tuple[float, ...], frame: int) -> None:
        ap = self.autopilot
        now = self._now_s()
        after: list[int] = []
        if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            arm = p[0] > 0.5
            force = abs(p[1] - 21196.0) < 0.5
            ok = not self.battery.depleted and self._arm_voltage_ok()
            result = ap.request_arm(arm, force, now, self.state, ok)
            if arm and result == ACCEPTED:
                self._pack_used = True
        elif command == M.MAV_CMD_NAV_TAKEOFF:
            alt = p[6]
            if ap.personality is PX4:
                alt = ap.settings["takeoff_alt_m"] if not math.isfinite(alt) else alt - self.params.home_alt_m
            result = ap.request_takeoff(alt, now, self.state)
        elif command == M.MAV_CMD_NAV_LAND:
            result = ap.request_mode(FlightMode.LAND, now, self.state)
        elif command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            result = ap.request_mode(FlightMode.RTL, now, self.state)
        elif command == M.MAV_CMD_DO_SET_MODE:
            mode = ap.personality.mode_from_do_set_mode(p[0], p[1], p[2])
            result = DENIED if mode is None else ap.request_mode(mode, now, self.state)
        elif command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_message_interval(int(p[0]), p[1])
        elif command == M.MAV_CMD_REQUEST_MESSAGE:
            mid = int(p[0])
            if mid in STREAMABLE_MESSAGES or mid in ON_REQUEST_ONLY:
                result = ACCEPTED
                after.append(mid)
            else:
                result = DENIED
        elif command == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result = ACCEPTED
            after.append(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        elif command == M.MAV_CMD_GET_HOME_POSITION:
            result = ACCEPTED
            after.append(M.MAVLINK_MSG_ID_HOME_POSITION)
        elif command == M.MAV_CMD_DO_REPOSITION:
            target = self._reposition_target(p, frame)
            result = DENIED if target is None else ap.request_reposition(target, self.state)
        elif command == M.MAV_CMD_DO_CHANGE_SPEED:
            if p[1] > 0.0:
                ap.set_setting("speed_xy_m_s", min(p[1], self.params.dynamics.max_speed_xy_m_s))
                result = ACCEPTED
            else:
                result = DENIED
        elif command == M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            if int(p[0]) == 1 and (ap.landed and not ap.armed):
                self._ack(msg, command, ACCEPTED)
                self.reboot(self.time_s)
                return
            result = DENIED if int(p[0]) == 1 else UNSUPPORTED
        else:
            result = UNSUPPORTED
        self._ack(msg, command, result)
        for mid in after:
            self._out.append(self._build(mid))

    def _arm_voltage_ok(self) -> bool:
        s = self.autopilot.settings
        if self.autopilot.personality is ARDUCOPTER:
            # ArduPilot refuses to arm with a battery failsafe pending: below BATT_LOW_VOLT.
            low = s["low_voltage_v"]
            return low <= 0.0 or self.battery.voltage_v + self._bparams.voltage_bias_v > low
        return bat.remaining_frac(self.battery, s["capacity_mah"] / 1000.0) > s["critical_remaining_frac"]

    def _set_message_interval(self, msg_id: int, interval_us: float) -> int:
        if msg_id not in STREAMABLE_MESSAGES:
            return DENIED
        if interval_us < 0:
            self.set_stream_rate(msg_id, 0.0)
        elif interval_us == 0:
            default = {M.MAVLINK_MSG_ID_HEARTBEAT: 1.0}
            rates = self.params.stream_rates_hz or self.autopilot.personality.default_streams_hz
            self.set_stream_rate(msg_id, float(rates.get(msg_id, default.get(msg_id, 0.0))))
        else:
            self.set_stream_rate(msg_id, _US / interval_us)
        return ACCEPTED

    def _handle_request_data_stream(self, msg: Any) -> None:
        if not self.autopilot.personality.data_streams:
            return  # PX4 ignores the legacy request
        group = DATA_STREAMS.get(msg.req_stream_id)
        if group is None:
            return
        rate = float(msg.req_message_rate) if msg.start_stop else 0.0
        for mid in group:
            self.set_stream_rate(mid, rate)

    def _handle_set_mode(self, msg: Any) -> None:
        ap = self.autopilot
        if not msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            result = UNSUPPORTED
        else:
            mode = ap.personality.mode_from_custom(msg.custom_mode)
            result = DENIED if mode is None else ap.request_mode(mode, self._now_s(), self.state)
        self._ack(msg, M.MAV_CMD_DO_SET_MODE, result)

    def _handle_set_position_target_local_ned(self, msg: Any) -> None:
        mask = msg.type_mask
        frame = msg.coordinate_frame
        use_pos = (mask & IGNORE_POS) != IGNORE_POS
        use_vel = (mask & IGNORE_VEL) != IGNORE_VEL
        if frame not in SETPOINT_FRAMES or not (use_pos or use_vel):
            self.counters.rejected_commands += 1
            return
        px, py, pz = self.state.pos_ned_m
        yaw_now = self.state.yaw_rad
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
            self.counters.rejected_commands += 1
            return
        sp = Setpoint(pos, vel, yaw, yaw_rate, self._now_s())
        if not self.autopilot.handle_setpoint(sp):
            self.counters.rejected_commands += 1

    def _handle_param_request_list(self, msg: Any) -> None:
        specs = self.autopilot.personality.params
        for i in range(len(specs)):
            self._out.append(self._param_value(i))

    def _handle_param_request_read(self, msg: Any) -> None:
        idx = self._param_index(msg.param_id, msg.param_index)
        if idx is not None:
            self._out.append(self._param_value(idx))

    def _handle_param_set(self, msg: Any) -> None:
        idx = self._param_index(msg.param_id, -1)
        if idx is None:
            return
        ap = self.autopilot
        spec = ap.personality.params[idx]
        value = ap.personality.decode_param(spec, msg.param_value)
        if math.isfinite(value):
            ap.set_setting(spec.key, value)
        self._out.append(self._param_value(idx))

    def _param_index(self, param_id: Any, index: int) -> int | None:
        specs = self.autopilot.personality.params
        if index is not None and index >= 0:
            return index if index < len(specs) else None
        name = param_id.decode("ascii", "ignore") if isinstance(param_id, bytes) else str(param_id)
        name = name.rstrip("\x00")
        for i, spec in enumerate(specs):
            if spec.name == name:
                return i
        return None

    def _param_value(self, idx: int) -> bytes:
        ap = self.autopilot
        specs = ap.personality.params
        spec = specs[idx]
        raw = ap.personality.encode_param(spec, ap.settings[spec.key])
        return self._enc.encode(M.MAVLink_param_value_message, spec.name.encode("ascii"), raw,
                                spec.mav_type, len(specs), idx)

    # ---- outgoing builders ---------------------------------------------------------------
    def _time_boot_ms(self) -> int:
        return ((self._t_us - self._boot_us) // 1000) & 0xFFFFFFFF

    def _latlon_e7(self) -> tuple[int, int]:
        """Position as lat/lon degE7 (equirectangular from home), computed once per time instant."""
        if self._latlon_t_us != self._t_us:
            p = self.params
            lat, lon = ned_to_latlon(p.home_lat_deg, p.home_lon_deg, self.state.pos_ned_m[0],
                                     self.state.pos_ned_m[1], self._cos_lat)
            self._latlon_t_us = self._t_us
            self._latlon = (round(lat * 1e7), round(lon * 1e7))
        return self._latlon

    def _system_status(self) -> int:
        if self.battery.depleted or self._crashed:
            return int(M.MAV_STATE_EMERGENCY)
        if self._crit_warned or self._failsafe_done:
            return int(M.MAV_STATE_CRITICAL)
        return int(M.MAV_STATE_ACTIVE if self.autopilot.armed else M.MAV_STATE_STANDBY)

    def _remaining_pct(self) -> int:
        frac = bat.remaining_frac(self.battery, self.autopilot.settings["capacity_mah"] / 1000.0)
        return round(100.0 * frac)

    def _build(self, msg_id: int) -> bytes:
        return _BUILDERS[msg_id](self)

    def _build_heartbeat(self) -> bytes:
        ap = self.autopilot
        return self._enc.encode(M.MAVLink_heartbeat_message, M.MAV_TYPE_QUADROTOR,
                                ap.personality.autopilot_id, ap.base_mode(), ap.custom_mode(),
                                self._system_status(), 3)

    def _cells_mv(self) -> tuple[int, ...]:
        """Measured cell voltages, sampled once per vehicle time instant."""
        if self._cells_t_us != self._t_us:
            self._cells_t_us = self._t_us
            self._cells = bat.measure_cells_mv(self.battery, self._bparams, self._rng_bat)
        return self._cells

    def _build_sys_status(self) -> bytes:
        cells = self._cells_mv()
        health = SENSORS if not self.battery.depleted else SENSORS & ~M.MAV_SYS_STATUS_SENSOR_BATTERY
        return self._enc.encode(M.MAVLink_sys_status_message, SENSORS, SENSORS, health, 200,
                                min(sum(cells), UINT16_MAX - 1),
                                round(self.battery.current_a * 100.0), self._remaining_pct(),
                                0, 0, 0, 0, 0, 0, 0, 0, 0)

    def _build_battery_status(self) -> bytes:
        cells = self._cells_mv()
        n = len(cells)
        voltages = cells[:10] + UNUSED_CELLS[:10 - n] if n < 10 else cells[:10]
        ext = (cells[10:14] + (0, 0, 0, 0))[:4] if n > 10 else NO_EXT_CELLS
        b = self.battery
        if b.depleted:
            charge_state = M.MAV_BATTERY_CHARGE_STATE_FAILED
        elif self._crit_warned:
            charge_state = M.MAV_BATTERY_CHARGE_STATE_CRITICAL
        elif self._low_warned:
            charge_state = M.MAV_BATTERY_CHARGE_STATE_LOW
        else:
            charge_state = M.MAV_BATTERY_CHARGE_STATE_OK
        return self._enc.encode(M.MAVLink_battery_status_message, 0, M.MAV_BATTERY_FUNCTION_ALL,
                                M.MAV_BATTERY_TYPE_LIPO, 2500, voltages,
                                round(b.current_a * 100.0), round(b.consumed_mah),
                                int(b.energy_j / 100.0), self._remaining_pct(), 0, charge_state,
                                ext, 0, 0)

    def _build_global_position_int(self) -> bytes:
        lat, lon = self._latlon_e7()
        p, v = self.state.pos_ned_m, self.state.vel_ned_m_s
        hdg = round(math.degrees(self.state.yaw_rad) * 100.0) % 36000
        return self._enc.encode(M.MAVLink_global_position_int_message, self._time_boot_ms(), lat, lon,
                                round((self.params.home_alt_m - p[2]) * 1000.0),
                                round(-p[2] * 1000.0), round(v[0] * 100.0),
                                round(v[1] * 100.0), round(v[2] * 100.0), hdg)

    def _build_local_position_ned(self) -> bytes:
        p, v = self.state.pos_ned_m, self.state.vel_ned_m_s
        return self._enc.encode(M.MAVLink_local_position_ned_message, self._time_boot_ms(),
                                p[0], p[1], p[2], v[0], v[1], v[2])

    def _build_gps_raw_int(self) -> bytes:
        lat, lon = self._latlon_e7()
        p, v = self.state.pos_ned_m, self.state.vel_ned_m_s
        speed = math.hypot(v[0], v[1])
        cog = round(math.degrees(math.atan2(v[1], v[0])) * 100.0) % 36000 if speed > 0.1 else UINT16_MAX
        alt_mm = round((self.params.home_alt_m - p[2]) * 1000.0)
        return self._enc.encode(M.MAVLink_gps_raw_int_message, (self._t_us - self._boot_us),
                                M.GPS_FIX_TYPE_3D_FIX, lat, lon, alt_mm, 80, 120,
                                round(speed * 100.0), cog, 12, alt_mm, 800, 1200, 300, 0, 0)

    def _build_attitude(self) -> bytes:
        st = self.state
        an, ae, _ = st.accel_ned_m_s2
        c, s = math.cos(st.yaw_rad), math.sin(st.yaw_rad)
        fwd = an * c + ae * s
        right = -an * s + ae * c
        g = dyn.GRAVITY_M_S2
        return self._enc.encode(M.MAVLink_attitude_message, self._time_boot_ms(),
                                math.atan2(right, g), -math.atan2(fwd, g), st.yaw_rad,
                                0.0, 0.0, st.yaw_rate_rad_s)

    def _build_vfr_hud(self) -> bytes:
        v = self.state.vel_ned_m_s
        w = self.params.dynamics.wind_ned_m_s
        hdg = round(math.degrees(self.state.yaw_rad)) % 360
        throttle = 50 if (self.autopilot.armed and not self.state.on_ground) else 0
        return self._enc.encode(M.MAVLink_vfr_hud_message, math.hypot(v[0] - w[0], v[1] - w[1]),
                                math.hypot(v[0], v[1]), hdg, throttle,
                                self.params.home_alt_m - self.state.pos_ned_m[2], -v[2])

    def _build_home_position(self) -> bytes:
        p = self.params
        return self._enc.encode(M.MAVLink_home_position_message, round(p.home_lat_deg * 1e7),
                                round(p.home_lon_deg * 1e7), round(p.home_alt_m * 1000.0),
                                0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                self._t_us - self._boot_us)

    def _build_extended_sys_state(self) -> bytes:
        return self._enc.encode(M.MAVLink_extended_sys_state_message, M.MAV_VTOL_STATE_UNDEFINED,
                                self.autopilot.landed_state(self.state))

    def _build_autopilot_version(self) -> bytes:
        ap = self.autopilot
        uid = 0x53494D0000000000 | self._system_id
        return self._enc.encode(M.MAVLink_autopilot_version_message, CAPABILITIES,
                                ap.personality.flight_sw_version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                0x1209, 0x5741, uid, [0] * 18)


_HANDLERS = {
    M.MAVLINK_MSG_ID_HEARTBEAT: SimVehicle._handle_heartbeat,
    M.MAVLINK_MSG_ID_TIMESYNC: SimVehicle._handle_timesync,
    M.MAVLINK_MSG_ID_COMMAND_LONG: SimVehicle._handle_command_long,
    M.MAVLINK_MSG_ID_COMMAND_INT: SimVehicle._handle_command_int,
    M.MAVLINK_MSG_ID_SET_MODE: SimVehicle._handle_set_mode,
    M.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: SimVehicle._handle_request_data_stream,
    M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: SimVehicle._handle_set_position_target_local_ned,
    M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: SimVehicle._handle_param_request_list,
    M.MAVLINK_MSG_ID_PARAM_REQUEST_READ: SimVehicle._handle_param_request_read,
    M.MAVLINK_MSG_ID_PARAM_SET: SimVehicle._handle_param_set,
}

_BUILDERS = {
    M.MAVLINK_MSG_ID_HEARTBEAT: SimVehicle._build_heartbeat,
    M.MAVLINK_MSG_ID_SYS_STATUS: SimVehicle._build_sys_status,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: SimVehicle._build_gps_raw_int,
    M.MAVLINK_MSG_ID_ATTITUDE: SimVehicle._build_attitude,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: SimVehicle._build_local_position_ned,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: SimVehicle._build_global_position_int,
    M.MAVLINK_MSG_ID_VFR_HUD: SimVehicle._build_vfr_hud,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: SimVehicle._build_battery_status,
    M.MAVLINK_MSG_ID_HOME_POSITION: SimVehicle._build_home_position,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: SimVehicle._build_extended_sys_state,
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: SimVehicle._build_autopilot_version,
}
