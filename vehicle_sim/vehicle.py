"""One simulated quadrotor, sans-I/O: MAVLink datagrams and the time in, MAVLink datagrams out.

    v = SimVehicle(VehicleParams(system_id=1, personality="px4"), seed=7)
    v.receive(datagram, now_s)          # parsed at once (garbage counted), handled in time order
    frames = v.advance(now_s)           # steps physics/battery to now_s; one MAVLink 2 frame each

`now_s` is the caller's clock (real, scaled or virtual); the vehicle boots at `boot_s` and stamps
time_boot_ms in that clock minus the boot time. Nothing here reads a clock, sleeps or touches a
socket; the same seed and the same inputs give the same bytes.

`SimVehicle` is the join of the parts, each in its own module: the airframe and the pack
(`physics.dynamics`, `physics.battery`), the autopilot personality (`autopilot.machine.Autopilot`,
`autopilot.failsafe.Failsafes`, the handlers of `autopilot.commands`, the mission protocol of
`autopilot.mission_protocol`, the connect-time services of `gcs_services`) and what it streams
(`telemetry.Telemetry`). It owns the time grid, the inbox, the parser, the encoder and signing;
received messages go through dispatch tables (message id -> handler; COMMAND_LONG/INT by MAV_CMD
-> handler -> COMMAND_ACK -> what follows the ack). Physics runs per `physics_step_s`; after each
step the failsafes run (handed the GCS heartbeats as they arrive), a mission upload in progress asks
again or times out, and the ground crew swaps the pack of a vehicle resting at home.

Public surface: `receive`, `advance`, `take_link_frames` (per-peer streams: ArduPilot keeps rates
per channel), `reboot(now_s)`, `set_stream_rate(msg_id, hz)`,
`stream_rates_hz()`; read-only views `system_id`, `time_s`, `mode_name`, `armed`, `landed`,
`crashed`, `voltage_v` (true pack voltage), `state` (`physics.dynamics.DynState`), `battery`
(`physics.battery.BatteryState`), `autopilot` (settings, mode), `failsafes`, `missions` (the stored
mission, fence and rally plans), `telemetry`,
`counters` (`SimCounters`), `events` (`SimEvent` list), `last_gcs_heartbeat_s` and `signer`
(`signing.VehicleSigner`, None unsigned). For the handlers: `encoder`, `ack`, `reply`, `pack_used`.
Sent from component 1: HEARTBEAT at 1 Hz and the streams of `telemetry`; COMMAND_ACK, PARAM_VALUE,
TIMESYNC and mission-protocol replies; STATUSTEXT for events.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from mavwire import foreign
from vehicle_sim import fastpaths, gcs_services, telemetry
from vehicle_sim.autopilot import commands, mission_protocol
from vehicle_sim.autopilot.failsafe import Failsafes
from vehicle_sim.autopilot.machine import Autopilot
from vehicle_sim.autopilot.mission_protocol import MissionProtocol
from vehicle_sim.autopilot.personality import ACCEPTED, PX4, UNSUPPORTED
from vehicle_sim.mavdecode import decode_single
from vehicle_sim.mavframe import FrameEncoder, mavlink, new_parser
from vehicle_sim.params import VehicleParams
from vehicle_sim.physics import battery as bat
from vehicle_sim.physics import dynamics as dyn
from vehicle_sim.protocol import EVENT_LOG_ERROR, SEVERITY, STREAMABLE_MESSAGES, addressed_elsewhere, event_id_of
from vehicle_sim.signing import VehicleSigner
from vehicle_sim.telemetry import Telemetry

__all__ = ["STREAMABLE_MESSAGES", "SimCounters", "SimEvent", "SimVehicle"]

M = mavlink
_US = 1_000_000
_MOTORS_OFF = dyn.CommandKind.MOTORS_OFF  # Enum attribute access is slow on the physics path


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
        return asdict(self)  # not vars(): a compiled (mypyc) class has no __dict__


@dataclass(frozen=True, slots=True)
class SimEvent:
    """t_s: caller's clock; kind: 'swap' | 'depleted' | 'low_battery' | 'critical_battery' |
    'failsafe' (ArduCopter's battery / GCS failsafes) | 'failsafe_px4' ("Failsafe activated") |
    'link' (PX4 datalink lost / regained) | 'fence' | 'fence_px4' (breaches) | 'mission' |
    'mission_timeout' (mission protocol warnings) | 'rejected' | 'landed' | 'disarmed' | 'crash' |
    'reboot' | 'signing_rejected' (not sent; text: the reason); text as in STATUSTEXT."""

    t_s: float
    kind: str
    text: str


@dataclass(slots=True)
class _Incoming:
    t_us: int
    msg: Any = field(repr=False)
    link: int = 0


class SimVehicle:
    """A MAVLink quadrotor (ArduCopter or PX4 personality) with a Tremblay-Dessaint LiPo pack."""

    def __init__(self, params: VehicleParams, seed: int = 0, boot_s: float = 0.0) -> None:
        self.params = params
        self.seed = seed
        self._start_s = boot_s
        self._t_us = 0
        self._step_us = round(params.physics_step_s * _US)
        self._rng_dyn = random.Random(f"{seed}:dynamics")
        self.counters = SimCounters()
        self.events: list[SimEvent] = []
        self._out: list[bytes] = []
        self._inbox: list[_Incoming] = []
        self._parser = new_parser()
        self._system_id = params.system_id
        self.encoder = FrameEncoder(params.system_id, params.component_id)
        self.autopilot = Autopilot(params, self._event)
        self.failsafes = Failsafes(self.autopilot, params.battery, self.counters, self._event)
        self.missions = MissionProtocol(self.autopilot.personality, params.home_lat_deg, params.home_lon_deg,
                                        params.home_alt_m)
        if self.autopilot.px4 is not None:  # PX4 moves its home by itself (where it arms)
            self.autopilot.px4.rehome = lambda pos_ned_m: gcs_services.set_home_at(self, pos_ned_m)
        self.state = dyn.DynState()
        self._bparams = params.battery
        self.battery = bat.fresh_state(self._bparams, bat.power_demand_w(0.0, 0.0, False, False, self._bparams))
        self.pack_used = False            # armed since the pack was fitted
        self._swap_since_s: float | None = None
        self._crashed = False
        self.telemetry = Telemetry(params, self.autopilot, self.failsafes, seed)
        self._px4_battery = self.autopilot.personality is PX4  # its reported voltage is filtered
        self.telemetry.restart(self._t_us)
        self._links: dict[int, Telemetry] = {}  # link id >= 1 -> that peer's own stream schedule
        self._link_out: dict[int, list[bytes]] = {}
        self._rx_link = 0  # link of the message being handled
        self.last_gcs_heartbeat_s: float | None = None
        self.signer = VehicleSigner(params.signing) if params.signing is not None else None
        self._event_seq = 0

    # ---- public API ----------------------------------------------------------------------
    @property
    def system_id(self) -> int:
        return self._system_id

    @property
    def time_s(self) -> float:
        """Caller-clock time the vehicle has been advanced to."""
        return self._start_s + self._t_us / _US

    def since_boot_s(self, now_s: float) -> float:
        """Vehicle seconds at caller time ``now_s`` since the autopilot (re)booted."""
        return (self._to_us(now_s) - self.telemetry.boot_us) / _US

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
    def crashed(self) -> bool:
        """Hit the ground without power since the pack was fitted."""
        return self._crashed

    @property
    def voltage_v(self) -> float:
        """True (noise-free, unbiased) pack voltage."""
        return self.battery.voltage_v

    def receive(self, datagram: bytes | bytearray | memoryview, now_s: float, link: int = 0) -> None:
        """Parse a datagram (MAVLink 1 or 2 frames; garbage is skipped and counted, a partial frame
        at its end too); the messages are handled at now_s by advance(). Never raises. `link`: the
        peer it came from (0: the station's); a link >= 1 gets its own streams (`take_link_frames`)."""
        if not isinstance(datagram, bytes):
            datagram = bytes(datagram)
        t_us = self._to_us(now_s)
        if link and link not in self._links:
            self._open_link(link)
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
                self._inbox.append(_Incoming(t_us, fast, link))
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
            self._inbox.append(_Incoming(t_us, msg, link))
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

    def take_link_frames(self, now_s: float) -> dict[int, list[bytes]]:
        """After `advance(now_s)`: per link >= 1, its own streams and a copy of every reply."""
        if not self._link_out:
            return {}
        taken = {link: frames for link, frames in self._link_out.items() if frames}
        for link in taken:
            self._link_out[link] = []
        for link, frames in taken.items():
            self.counters.sent_frames += len(frames)
            if self.signer is not None:
                taken[link] = self.signer.sign_all(frames, now_s)
        return taken

    def _open_link(self, link: int) -> None:  # a new peer: its own streams from the defaults
        tel = Telemetry(self.params, self.autopilot, self.failsafes, self.seed * 1009 + link)
        tel.restart(self._t_us)
        tel.boot_us = self.telemetry.boot_us
        self._links[link] = tel
        self._link_out[link] = []

    def _send_all(self, frame: bytes) -> None:
        """Queue a frame for every peer (link 0 and the links with their own streams)."""
        self._out.append(frame)
        if self._link_out:
            for frames in self._link_out.values():
                frames.append(frame)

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
        self._system_id = int(self.autopilot.settings["system_id"])
        self.encoder = FrameEncoder(self._system_id, self.params.component_id)
        self._parser = new_parser()
        self._inbox.clear()
        self.autopilot.reboot()
        self.failsafes.reboot()
        self.missions.reboot()
        self.telemetry.restart(self._t_us)
        for tel in self._links.values():
            tel.restart(self._t_us)
        self.counters.reboots += 1
        self._event("reboot", "Rebooted", send=False)

    def set_stream_rate(self, msg_id: int, rate_hz: float) -> bool:
        """Stream msg_id at rate_hz (<= 0 stops it) on the link of the message being handled (else 0)."""
        link = self._rx_link
        tel = self._links[link] if link else self.telemetry
        return tel.set_rate(msg_id, rate_hz, self._t_us)

    def stream_rates_hz(self, link: int | None = None) -> dict[int, float]:
        """Message id -> rate (Hz) streamed on a link (0: the station's; None: that of the message
        being handled, else 0)."""
        link = self._rx_link if link is None else link
        return (self._links[link] if link else self.telemetry).rates_hz()

    # ---- for the handlers ----------------------------------------------------------------
    def ack(self, msg: Any, command: int, result: int) -> None:
        """Queue the COMMAND_ACK of `command` to the sender of `msg` (a refusal is counted)."""
        if result != ACCEPTED:
            self.counters.rejected_commands += 1
        self._send_all(self.encoder.encode(M.MAVLink_command_ack_message, command, result, 0, 0,
                                           msg.get_srcSystem(), msg.get_srcComponent()))

    def reply(self, frame: bytes) -> None:
        """Queue a frame for the next `advance()` (to every peer)."""
        self._send_all(frame)

    # ---- time ----------------------------------------------------------------------------
    def _to_us(self, now_s: float) -> int:
        return round((now_s - self._start_s) * _US)

    def _run_to(self, target: int) -> None:
        step_us = self._step_us
        tel = self.telemetry
        while True:
            t = self._t_us
            if self._inbox:
                self._handle_inbox(t)
            if tel.next_due_us <= t:
                tel.emit_due(t, self, self._out)
            t_next = (t // step_us + 1) * step_us
            if tel.next_due_us < t_next:  # noqa: PLR1730 - min() costs a call per physics step
                t_next = tel.next_due_us
            if self._links:
                t_next = self._emit_links(t, t_next)
            if t_next > target:
                break
            self._physics(t_next - t)
            self._t_us = t_next
        if self._inbox:
            self._handle_inbox(target)

    def _emit_links(self, t_us: int, t_next: int) -> int:
        """Emit the other links' streams due at t_us; the earlier of t_next and their next due time."""
        for link, tel in self._links.items():
            if tel.next_due_us <= t_us:
                tel.emit_due(t_us, self, self._link_out[link])
            t_next = min(t_next, tel.next_due_us)
        return t_next

    def _handle_inbox(self, t_us: int) -> None:
        """Handle the received messages stamped <= t_us, in arrival order."""
        inbox = self._inbox
        ready = [item for item in inbox if item.t_us <= t_us]
        if not ready:
            return
        self._inbox = [] if len(ready) == len(inbox) else [item for item in inbox if item.t_us > t_us]
        for item in ready:
            self._rx_link = item.link
            self._handle(item.msg)
        self._rx_link = 0

    # ---- physics, the failsafes and the ground crew ----------------------------------------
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
            self.autopilot.crash()
        self.state = new
        bp = self._bparams
        if not new.on_ground and ap.armed and not ap.motors_failed:
            v = new.vel_ned_m_s
            w = dp.wind_ned_m_s
            power = bat.power_demand_w(math.hypot(v[0] - w[0], v[1] - w[1]), -v[2], True, True, bp)
        else:
            power = bat.power_demand_w(0.0, 0.0, False, ap.armed, bp)
        was_depleted = self.battery.depleted
        self.battery = battery = bat.step(self.battery, power, dt_s, bp)
        if self._px4_battery:
            self.telemetry.filter_pack(battery, dt_s)
        t_end = t_s + dt_s
        if battery.depleted and not was_depleted:
            self._on_depleted()
        self.failsafes.step(t_end, new, battery)
        if self.missions.uploading:
            self.missions.step(t_end, self)
        flight = ap.mission
        if flight.reached or flight.changed or flight.streams_current:
            self.missions.report(t_end, self)
        self._swap_pack_at_base(t_end)

    def _on_depleted(self) -> None:
        ap = self.autopilot
        self.counters.depletions += 1
        in_air = not self.state.on_ground
        if in_air:
            self.counters.depletions_in_air += 1
        if ap.armed or in_air:
            ap.fail_motors()
        self._event("depleted", "Battery depleted: motors stopped" + (" in flight" if in_air else ""))

    def _swap_pack_at_base(self, t_s: float) -> None:
        """A used pack of a vehicle landed and disarmed within swap_radius_m of home for swap_s is
        replaced by a fresh one."""
        ap = self.autopilot
        p = self.state.pos_ned_m
        at_base = (self.pack_used and not ap.armed and ap.landed
                   and math.hypot(p[0], p[1]) <= self.params.swap_radius_m)
        if not at_base:
            self._swap_since_s = None
            return
        if self._swap_since_s is None:
            self._swap_since_s = t_s
        if t_s - self._swap_since_s >= self.params.swap_s:
            self.battery = bat.fresh_state(self._bparams, bat.power_demand_w(0.0, 0.0, False, False, self._bparams))
            self.pack_used = False
            self._swap_since_s = None
            self.failsafes.reset_battery()
            self._crashed = False
            ap.motors_failed = False
            self.counters.swaps += 1
            self._event("swap", "Battery swapped")

    def _event(self, kind: str, text: str, send: bool = True) -> None:
        """Record an event (the autopilot's and the failsafes' `notify`); STATUSTEXT unless send=False,
        or a PX4 EVENT (410) for 'rejected_event' (text 'event_name: message'; its id from the name
        as PX4's events::ID makes it)."""
        self.events.append(SimEvent(self.time_s, kind, text))
        if kind == "rejected_event":
            self._event_seq = (self._event_seq + 1) & 0xFFFF
            boot_ms = (self._t_us - self.telemetry.boot_us) // 1000
            payload = foreign.encode_event_payload(event_id_of(text.split(":", 1)[0]), boot_ms, self._event_seq,
                                                   EVENT_LOG_ERROR)
            self._send_all(self.encoder.encode_payload(foreign.EVENT_ID, payload,
                                                       foreign.FOREIGN_CRC_EXTRA_BYTE[foreign.EVENT_ID]))
        elif send:
            self._send_all(self.encoder.encode(M.MAVLink_statustext_message,
                                               SEVERITY.get(kind, M.MAV_SEVERITY_INFO),
                                               text[:50].encode("ascii", "replace"), 0, 0))

    # ---- incoming --------------------------------------------------------------------------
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
        handler = _HANDLERS.get(msg.get_msgId())
        if handler is not None:
            handler(self, msg, self._t_us / _US)

    def _handle_heartbeat(self, msg: Any, now_s: float) -> None:
        sysid = msg.get_srcSystem()
        if sysid == int(self.autopilot.settings["gcs_system_id"]) or msg.type == M.MAV_TYPE_GCS:
            self.last_gcs_heartbeat_s = self.time_s
        self.failsafes.note_heartbeat(sysid, msg.type, now_s)

    def _handle_command_long(self, msg: Any, now_s: float) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(msg, msg.command, params, M.MAV_FRAME_GLOBAL, now_s)

    def _handle_command_int(self, msg: Any, now_s: float) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x / 1e7, msg.y / 1e7, msg.z)
        self._command(msg, msg.command, params, msg.frame, now_s)

    def _command(self, msg: Any, command: int, p: tuple[float, ...], frame: int, now_s: float) -> None:
        """The command's handler gives the MAV_RESULT; the ack goes out, then what follows it."""
        handler = _COMMANDS.get(command)
        result = UNSUPPORTED if handler is None else handler(self, p, frame, now_s)
        self.ack(msg, command, result)
        if result == ACCEPTED:
            after = _AFTER_ACK.get(command)
            if after is not None:
                after(self, p, self._t_us)


MessageHandler = Callable[[SimVehicle, Any, float], None]
CommandHandler = Callable[[SimVehicle, tuple[float, ...], int, float], int]
AfterAck = Callable[[SimVehicle, tuple[float, ...], int], None]

_HANDLERS: dict[int, MessageHandler] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: SimVehicle._handle_heartbeat,
    M.MAVLINK_MSG_ID_COMMAND_LONG: SimVehicle._handle_command_long,
    M.MAVLINK_MSG_ID_COMMAND_INT: SimVehicle._handle_command_int,
    **commands.MESSAGES,
    **telemetry.MESSAGES,
    **mission_protocol.MESSAGES,
    **gcs_services.MESSAGES,
}
"""Message id -> handler(vehicle, msg, now_s vehicle time); other messages are ignored."""

_COMMANDS: dict[int, CommandHandler] = {
    **commands.COMMANDS,
    **telemetry.COMMANDS,
    **gcs_services.COMMANDS,
}
"""MAV_CMD -> handler(vehicle, p1..p7, frame, now_s) -> MAV_RESULT; others are UNSUPPORTED."""

_AFTER_ACK: dict[int, AfterAck] = {
    **telemetry.AFTER_ACK,
    **gcs_services.AFTER_ACK,
}
"""MAV_CMD -> what follows its ACCEPTED ack: handler(vehicle, p1..p7, t_us)."""
