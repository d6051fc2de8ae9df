"""The ground station, sans-I/O: bytes and time in, bytes out. Wiring only.

``GroundStation`` joins the MAVLink layer (codec, command tracker, stream manager), the fleet
telemetry, the mission state machine and the control core; what differs per firmware it asks of
each vehicle's ``AutopilotProfile`` (``gcs.mavlink.profiles``, chosen by the config). The edge
(``gcs.edge.service`` over real sockets, ``gcs.lab.harness`` in virtual time) calls:

- ``handle_bytes(data, source, now_s)`` for every datagram or stream chunk received;
- ``tick(now_s)`` at the control rate: watchdog, heartbeat, stream requests, command timeouts,
  snapshot -> control step -> mission update -> actions -> setpoints (nothing waits for an ack);
- ``take_outbox()`` -> ``[(datagram, system_id | None)]`` to send (None: every endpoint's peers),
  routed with ``routes(system_id)`` (the bound source, and while its slot is open the candidates);
- ``take_events()`` / ``take_metrics()`` for the events log and the metrics file.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Hashable
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from gcs.battery.budget import TravelBudget
from gcs.battery.health import BatteryHealth
from gcs.common.actions import Action
from gcs.common.geo import GeoOrigin, ned_m_to_latlon
from gcs.config.schema import MissionConfig
from gcs.control import (
    ControlInputs,
    ControlParams,
    ControlStep,
    compute_step,
)
from gcs.control.setpoints import setpoint_velocities
from gcs.mavlink.autopilots import AutopilotKind
from gcs.mavlink.codec import MavlinkCodec
from gcs.mavlink.commands import CommandHandle, CommandTracker
from gcs.mavlink.messages import CommandAck, Heartbeat, MavResult, StatusText
from gcs.mavlink.profiles import AutopilotProfile, profile_for
from gcs.mavlink.signing import LinkSigner
from gcs.mavlink.streams import StreamManager
from gcs.mission.planner import ActionResult, MissionPlanner, Observation
from gcs.mission.types import FLYING_PHASES, ControlView
from gcs.station.battery_tick import ModelSlopes, fold_battery_health
from gcs.station.binding import BindRule
from gcs.station.failsafe_setup import FailsafeSetup
from gcs.station.fleet import Fleet, FleetSnapshot, VehicleRecord, VehicleSpec
from gcs.station.freshness import Freshness
from gcs.station.intake import Intake, SourceGate
from gcs.station.invariants import InvariantMonitor
from gcs.station.operator import apply_operator_command
from gcs.station.rejections import rejection_counters
from gcs.station.reporting import metrics_row, status_rows

HEARTBEAT_PERIOD_S = 1.0
DEFAULT_SIGNING_EPOCH_UNIX_S = 1_767_225_600.0
"""Unix time at mission time 0 for signing timestamps in virtual runs (2026-01-01T00:00:00Z, as
``vehicle_sim.signing``); ``gcs.service`` sets the wall clock's date and pace (``signing_epoch_unix_s``,
``signing_unix_s_per_s``), so that timestamps keep increasing across a restart at any speedup."""
DEFAULT_ORIGIN = GeoOrigin(0.0, 0.0, 0.0)
LAND_SPEED_M_S = 0.5
DISARM_S = 2.0
"""Landing budget at x_B (descent at the autopilots' default land speed, then touchdown and disarm)."""


class TlogSink(Protocol):
    def write_datagram(self, datagram: bytes, timestamp_s: float) -> None: ...


def autopilot_profiles(cfg: MissionConfig) -> dict[int, AutopilotProfile]:
    """Each configured vehicle's autopilot profile by system id (the config says the firmware)."""
    return {v.system_id: profile_for(v.autopilot) for v in cfg.vehicles}


def _latlon(pair: tuple[Any, Any]) -> tuple[float, float]:
    return float(pair[0]), float(pair[1])


class GroundStation:
    """The whole ground side for one mission; see the module docstring for the call pattern."""

    def __init__(self, cfg: MissionConfig, tlog: TlogSink | None = None, tlog_offset_s: float = 0.0,
                 metrics_period_s: float = 1.0) -> None:
        self.cfg = cfg
        self.codec = MavlinkCodec(src_system=cfg.link.gcs_system_id)
        sig = cfg.link.signing
        self.signing = None if sig is None else LinkSigner(sig.key, link_id=sig.link_id, require=sig.require)
        """MAVLink 2 signing of everything sent and received (None: off, and no cost)."""
        self.signing_epoch_unix_s = DEFAULT_SIGNING_EPOCH_UNIX_S
        self.signing_unix_s_per_s = 1.0
        """Signing time = ``signing_epoch_unix_s + now_s * signing_unix_s_per_s`` (Unix seconds)."""
        self.tlog, self.tlog_offset_s = tlog, tlog_offset_s
        self.region = cfg.region.shape
        self.density = cfg.density.phi
        ctl = cfg.control
        self.params = ControlParams(law=ctl.law, gamma=ctl.gamma, kappa=ctl.kappa,  # type: ignore[arg-type]
                                    gamma_alpha=ctl.gamma_alpha, v_s_v=ctl.v_s_v, eps=ctl.eps)
        origin = cfg.origin
        self.origin = DEFAULT_ORIGIN if origin is None else GeoOrigin(origin.lat_deg, origin.lon_deg, origin.alt_m)
        # Without a geodetic origin, each vehicle's EKF origin is taken to be its base station.
        specs = [VehicleSpec(v.system_id, None if origin is not None else (v.base_ned_m[0], v.base_ned_m[1], 0.0))
                 for v in cfg.vehicles]
        self._base_latlon_deg: dict[int, tuple[float, float]] = {} if origin is None else {
            v.system_id: _latlon(ned_m_to_latlon(v.base_ned_m, self.origin)) for v in cfg.vehicles}
        """Each base's lat/lon (deg) from the origin projection, for a land that takes a position."""
        self.fleet = Fleet(specs, self.origin, heartbeat_timeout_s=cfg.link.heartbeat_timeout_s,
                           allow_roaming=cfg.link.allow_roaming,
                           ground_altitude_m=cfg.mission.altitude_tolerance_m,
                           bind_rule=BindRule.for_rate(cfg.link.telemetry_rate_hz))
        self.profiles = autopilot_profiles(cfg)
        """Every firmware quirk of each vehicle: launch program, mode, commands, setpoint timeout."""
        self.commands = CommandTracker(self.codec)
        rate = cfg.link.telemetry_rate_hz
        # only the position message the fleet reads comes at the telemetry rate (GLOBAL_POSITION_INT
        # with a geodetic origin, else LOCAL_POSITION_NED); the other at 1 Hz, for the logs
        global_rate, local_rate = (rate, min(rate, 1.0)) if origin is not None else (min(rate, 1.0), rate)
        self.streams = StreamManager(self.codec, self.commands,
                                     rates_hz={33: global_rate, 32: local_rate, 147: 2.0, 1: 1.0, 245: 1.0},
                                     heartbeat_timeout_s=cfg.link.heartbeat_timeout_s,
                                     command_timeout_s=cfg.link.command_timeout_s)
        self.planner = MissionPlanner(cfg, launch=self.profiles)
        self.failsafe_setup = (FailsafeSetup(cfg, self.profiles, self.codec)
                               if cfg.autopilot_failsafes.enabled else None)
        """Arms each autopilot's own failsafes before its first launch (None: disabled)."""

        self.system_ids = np.array([v.system_id for v in cfg.vehicles], dtype=np.int64)
        self.cfg_ids = frozenset(int(s) for s in self.system_ids)
        self.gate = SourceGate(self.cfg_ids)
        """Per-source budgets: what a datagram from a source no slot is bound to may cost."""
        self.access_ned_m = np.array([v.access_ned_m for v in cfg.vehicles], dtype=float)
        self.base_ned_m = np.array([v.base_ned_m for v in cfg.vehicles], dtype=float)
        self.speed_limit_m_s = np.array([v.speed_limit_m_s for v in cfg.vehicles], dtype=float)
        self.models = [v.voltage_model for v in cfg.vehicles]
        self.model_slopes = ModelSlopes(self.models)
        self._rows_cache: tuple[NDArray[np.int64], NDArray[np.intp]] | None = None
        self._system_id_list = [int(s) for s in self.system_ids]

        landing_s = np.array([v.altitude_m / LAND_SPEED_M_S + DISARM_S for v in cfg.vehicles])
        self.health = BatteryHealth(self.system_ids.tolist(), self.models, cfg.control.v_empty_v, TravelBudget(
            self.access_ned_m, self.base_ned_m, cfg.control.kappa, self.speed_limit_m_s, cfg.control.arrive_radius_m,
            landing_s))
        """Model-rate ratios (battery model disagreement), the scaled v_crit, the sensor-bias bound."""

        self._outbox: list[tuple[bytes, int | None]] = []
        self._events: list[dict[str, Any]] = []
        self._metrics: list[dict[str, Any]] = []
        self.metrics_period_s = metrics_period_s
        self._next_heartbeat_s = -math.inf
        self._next_metrics_s = -math.inf
        self.started = False
        self.last_step: ControlStep | None = None
        self.last_metrics: dict[str, Any] | None = None
        self.last_snapshot: FleetSnapshot | None = None
        self.last_setpoint_s: dict[int, float] = {}
        self.first_setpoint_s: dict[int, float] = {}
        self.counters: Counter[str] = Counter()
        self.min_air_voltage_v = math.inf
        self.max_setpoint_speed_m_s = 0.0
        self.invariants = InvariantMonitor(self.system_ids, self.speed_limit_m_s,
                                           [self.profiles[v.system_id].setpoint_timeout_s for v in cfg.vehicles],
                                           cfg.control.v_empty_v)
        self._mismatch_reported: set[int] = set()
        self.position_stale_s = cfg.link.position_stale_bound_s()
        self._guided_modes = [self.profiles[v.system_id].guided_mode for v in cfg.vehicles]
        self.freshness = Freshness(self._system_id_list, self.position_stale_s, cfg.link.voltage_stale_s,
                                   self._event)
        """Stale positions (held, out of the partition) and stale voltages (taken as v_crit)."""
        self._tick_s = 0.0
        """Mission time of the latest tick (when its outbox leaves)."""
        self.intake = Intake(self.codec, self.signing, self.gate, self.counters, self._event)
        """The receive path: the gate, signing, rate-limited rejection events."""
        self.rejections = self.intake.rejections
        self.crash_reports_s: dict[int, float] = {}
        """When each vehicle's autopilot last reported a crash (STATUSTEXT)."""
        self.failsafe_reports: dict[int, tuple[float, str]] = {}
        """When (and with what text) each vehicle's autopilot last said its own failsafe took over."""
        self.failsafe_heartbeats: dict[int, bool] = {}
        """Whether each vehicle's last HEARTBEAT said its autopilot's failsafe is in effect."""
        self.prearm_seen: dict[int, bool | None] = {}
        """The pre-arm state last logged per vehicle (a ``prearm`` event at each change)."""

    # ----------------------------------------------------------------- input
    def _note_failsafe_heartbeat(self, hb: Heartbeat, now_s: float) -> None:
        """A HEARTBEAT that starts saying the autopilot's failsafe is in effect is a failsafe report
        too (PX4's, beside its STATUSTEXT, which a lossy link may drop)."""
        sid = hb.system_id
        in_failsafe = self.profiles[sid].is_failsafe_heartbeat(hb.armed, hb.system_status)
        if in_failsafe and not self.failsafe_heartbeats.get(sid, False):
            self.failsafe_reports[sid] = (now_s, "HEARTBEAT system_status CRITICAL")
        self.failsafe_heartbeats[sid] = in_failsafe

    def handle_bytes(self, data: bytes, source: Hashable, now_s: float, stream: bool = False) -> bool:
        """Decode a datagram (or, with ``stream``, a chunk of a byte stream) and fold it in; a
        datagram from a stranger passes the ``gate`` first (``gcs.station.intake``). Returns whether
        ``source`` is one the station answers (a slot is bound or pinned to it, or it is a candidate)."""
        fleet = self.fleet
        self.counters["datagrams_in"] += 1
        frames = self.intake.frames(data, source, now_s, source in fleet.trusted_sources, stream,
                                    self.signing_epoch_unix_s + now_s * self.signing_unix_s_per_s)
        for frame in frames:
            if self.tlog is not None:
                self.tlog.write_datagram(frame.raw, self.tlog_offset_s + now_s)
            message = frame.message
            if not fleet.apply(message, source, now_s):
                if isinstance(message, (CommandAck, Heartbeat)) and fleet.is_candidate(message.system_id, source):
                    # a candidate for an open slot: its streams are requested (to earn the slot)
                    self.commands.handle_message(message, now_s)
                    self.streams.handle_message(message, now_s)
                continue
            if isinstance(message, (CommandAck, Heartbeat)):
                self.commands.handle_message(message, now_s)
            elif isinstance(message, StatusText) and message.system_id in self.cfg_ids:
                profile = self.profiles[message.system_id]
                if profile.is_crash_report(message.severity, message.text):
                    self.crash_reports_s[message.system_id] = now_s
                elif profile.is_failsafe_report(message.severity, message.text):
                    self.failsafe_reports[message.system_id] = (now_s, message.text.rstrip())
            if isinstance(message, Heartbeat) and message.system_id in self.cfg_ids:
                self._note_failsafe_heartbeat(message, now_s)
            self.streams.handle_message(message, now_s)
            if self.failsafe_setup is not None:
                if isinstance(message, Heartbeat):
                    self.failsafe_setup.heard(message.system_id, message.armed, now_s)
                self.failsafe_setup.handle_message(message, now_s)
        return fleet.knows(source)

    # ----------------------------------------------------------------- the tick
    def start(self, now_s: float) -> None:
        """Start the mission clock (the first launch becomes due); with the autopilot failsafes on,
        the mission clock starts once every vehicle's setup has ended (``_failsafe_tick``)."""
        self.started = True
        if self.failsafe_setup is None or self.planner.started:  # resumed: resume_station
            self.planner.start(now_s)
        else:
            self.failsafe_setup.start(now_s)

    def tick(self, now_s: float) -> None:
        """One control tick at mission time ``now_s``."""
        self.fleet.watchdog(now_s)  # its events come out of take_events() with the others
        for event in self.fleet.take_events():
            self._event(event.t_s, f"link_{event.kind}", event.system_id, {"detail": event.detail} if event.detail else {})
            if event.kind == "reboot" and event.system_id in self.cfg_ids:
                self.planner.handle_reboot(event.system_id, now_s)
        if now_s >= self._next_heartbeat_s:
            self._outbox.append((self.codec.encode_heartbeat(), None))
            self._next_heartbeat_s = now_s + HEARTBEAT_PERIOD_S
        self.streams.poll(now_s)
        self._events.extend(self.streams.take_events())
        self.commands.poll(now_s)
        if self.failsafe_setup is not None:
            self._failsafe_tick(now_s)

        snap = self.fleet.snapshot(now_s)
        self.last_snapshot = snap
        rows = self._rows(snap)
        snap = fold_battery_health(self.health, self.planner.vehicles, self.fleet, self._system_id_list, snap, rows, now_s)
        self._events.extend(self.health.take_events())
        view = self.planner.control_view()
        fresh = self.freshness.positions(snap.position_age_s[rows], view.streaming, snap.alive[rows], now_s)
        alive = snap.alive[rows] & snap.has_position[rows] & fresh
        pos = np.where(np.isfinite(snap.positions_ned_m[rows]), snap.positions_ned_m[rows], self.base_ned_m)
        volts = snap.voltages_v[rows]
        volts_ok = np.where(np.isfinite(volts), volts, self.cfg.control.v_s_v + 10.0)
        v_crit = self.health.critical_voltages_v(pos, self.cfg.control.margin_s)
        slopes = self.model_slopes.slopes_v_s(volts_ok, snap.voltage_slopes_v_s[rows])
        covering = view.covering & alive & np.isfinite(volts)
        docking = view.docking & alive
        step = compute_step(ControlInputs(
            positions_ned_m=pos, voltages_v=volts_ok, voltage_slopes_v_s=slopes,
            access_points_ned_m=self.access_ned_m, covering=covering, docking=docking,
            v_crit_v=np.nan_to_num(v_crit, nan=-1.0),  # unknown position: not covering anyway
            speed_limit_m_s=self.speed_limit_m_s, region=self.region, density=self.density), self.params)
        self.last_step = step

        # ending before the failsafe setup let the mission start: the planner ends it (no launch)
        if self.started and (self.planner.started or self.planner.ending):
            observations = self._observations(snap, rows, step, v_crit, now_s)
            for action in self.planner.update(now_s, observations):
                self._execute(action, snap, int(rows[self._index(action.system_id)]), now_s)
        for record in self.planner.drain_events():
            if record["event"] == "mission_end":
                record.update(self.supervision_counters())
                record["rejected"] = self.rejection_counters()
                record["invariants"] = self.invariants.summary()
                if self.failsafe_setup is not None:
                    record["failsafe_mismatches"] = self.failsafe_setup.mismatches
            self._events.append(record)

        view = self.planner.control_view()  # after the mission's update: this tick's phases
        self._send_setpoints(now_s, view, step, snap, rows, fresh)
        self._tick_s = now_s
        airborne = ~snap.landed[rows] & (snap.heartbeat_age_s[rows] < math.inf)
        for violation in self.invariants.check_tick(now_s, snap.alive[rows], airborne, snap.voltages_v[rows],
                                                    view.streaming):
            self._events.append(violation.to_event())
        if now_s >= self._next_metrics_s:
            self._next_metrics_s = now_s + self.metrics_period_s
            self.last_metrics = metrics_row(self, now_s, snap, rows, step, v_crit)
            self.last_metrics["violations"] = self.invariants.total
            rejected = self.rejection_counters()
            if any(rejected.values()):  # a nominal run's rows stay as they were
                self.last_metrics["rejected"] = rejected
            self._metrics.append(self.last_metrics)

    # ----------------------------------------------------------------- pieces of the tick
    def _index(self, system_id: int) -> int:
        return int(np.flatnonzero(self.system_ids == system_id)[0])

    @property
    def stale_position_ids(self) -> frozenset[int]:
        """The vehicles held now on a stale position (zero velocity, out of the partition)."""
        return frozenset(self.freshness.stale_position)

    def supervision_counters(self) -> dict[str, int]:
        """Totals for ``mission_end``: stale-position holds and stream re-requests (the mission's
        own counters hold the overrides and releases)."""
        return {"stale_position_holds": self.freshness.stale_position_holds,
                "stream_rerequests": int(self.streams.counters["rate_rerequests"])}

    def rejection_counters(self) -> dict[str, int]:
        """Frames rejected so far, exactly, by class (``gcs.station.rejections``)."""
        return rejection_counters(self.counters, self.fleet.counters, self.codec.counters, self.gate.counters)

    def _rows(self, snap: FleetSnapshot) -> NDArray[np.intp]:
        """Snapshot row of each configured vehicle (recomputed only when the fleet's ids change)."""
        cached = self._rows_cache
        if cached is None or not np.array_equal(cached[0], snap.system_ids):
            rows = np.array([snap.index_of(s) for s in self._system_id_list], dtype=np.intp)
            cached = self._rows_cache = (snap.system_ids.copy(), rows)
        return np.array(cached[1], dtype=np.intp)

    def _observations(self, snap: FleetSnapshot, rows: NDArray[np.intp], step: ControlStep,
                      v_crit: NDArray[np.float64], now_s: float) -> list[Observation]:
        """What the mission machine sees of each configured vehicle (one pass over plain values).

        A flying vehicle whose voltage is older than ``link.voltage_stale_s`` is seen at v_crit
        (``switched_to_docking``: the fail-safe switch triggers; event ``voltage_stale``)."""
        has_pos = snap.has_position[rows].tolist()
        positions = snap.positions_ned_m[rows].tolist()
        altitudes = snap.altitude_m[rows].tolist()
        heard = (snap.heartbeat_age_s[rows] < math.inf).tolist()
        armed, landed = snap.armed[rows].tolist(), snap.landed[rows].tolist()
        landed_known = snap.landed_known[rows].tolist()
        hb_ages, volt_ages = snap.heartbeat_age_s[rows].tolist(), snap.voltage_age_s[rows].tolist()
        modes = [snap.mode_names[r] for r in rows.tolist()]
        records, crashes, gaps = self.fleet.records, self.crash_reports_s, self.invariants.gap_starts_s(now_s)
        failsafes = self.failsafe_reports
        alive, volts = snap.alive[rows].tolist(), snap.voltages_v[rows].tolist()
        v_crits, alphas = v_crit.tolist(), step.alpha.tolist()
        switched = step.switched_to_docking.tolist()
        isfinite = math.isfinite
        out = []
        for i, system_id in enumerate(self._system_id_list):
            volt, alt, vc = volts[i], altitudes[i], v_crits[i]
            volt_known = isfinite(volt)
            flying = self.planner.vehicles[i].phase in FLYING_PHASES
            volt_stale = self.freshness.voltage_stale(i, flying, volt_ages[i], now_s)
            rec = records[system_id]
            # the mode counts once a message with time_boot arrived after its HEARTBEAT: a reboot
            # (which drops the mode, and is no override) would have shown by then
            mode_checked = heard[i] and rec.last_time_boot_rx_s is not None and rec.heartbeat_rx_s is not None \
                and rec.last_time_boot_rx_s >= rec.heartbeat_rx_s
            failsafe_rx_s, failsafe_text = failsafes.get(system_id, (None, ""))
            out.append(Observation(
                system_id=system_id, alive=alive[i],
                position_ned_m=tuple(positions[i]) if has_pos[i] else None,
                altitude_m=alt if isfinite(alt) else None,
                armed=armed[i] if heard[i] else None,
                landed=landed[i] if heard[i] and landed_known[i] else None,
                voltage_v=volt if volt_known else None, v_crit_v=vc if isfinite(vc) else None,
                alpha=alphas[i] if volt_known else None, switched_to_docking=switched[i] or volt_stale,
                guided=modes[i] == self._guided_modes[i] if mode_checked else None, mode_name=modes[i],
                mode_rx_s=now_s - hb_ages[i] if heard[i] else None, crash_rx_s=crashes.get(system_id),
                failsafe_rx_s=failsafe_rx_s, failsafe_text=failsafe_text,
                setpoint_gap_s=gaps[i],
                prearm_ok=self._prearm_ok(rec, now_s)))
        return out

    def _prearm_ok(self, rec: VehicleRecord, now_s: float) -> bool | None:
        """What the vehicle's latest SYS_STATUS says of its pre-arm checks, for a profile whose
        launch waits for them (None otherwise, or before any SYS_STATUS); each change is an event."""
        sid = rec.spec.system_id
        if not self.profiles[sid].launch_waits_for_prearm or rec.sys_status is None:
            return None
        ok = rec.sys_status.prearm_ok
        if ok != self.prearm_seen.get(sid):
            self.prearm_seen[sid] = ok
            self._event(now_s, "prearm", sid, {"ok": ok})
        return ok

    def _execute(self, action: Action, snap: FleetSnapshot, r: int, now_s: float) -> None:
        """Send a mission action as its vehicle's autopilot wants it; the result comes back to the
        planner when the command tracker is done with it (it alone resends: one retry policy)."""
        sid = action.system_id
        profile = self.profiles[sid]
        heard = snap.autopilot_kinds[r]
        if heard is not AutopilotKind.UNKNOWN and heard is not profile.kind and sid not in self._mismatch_reported:
            self._mismatch_reported.add(sid)  # flown as configured; said once
            self._event(now_s, "autopilot_mismatch", sid, {"config": profile.kind.value, "heartbeat": heard.value})
        rec = self.fleet.records[sid]
        home = rec.home  # a takeoff climbs above the vehicle's own home; a land aims at its base
        command = profile.command_for(action, home_amsl_m=self.origin.alt_m if home is None else home.alt_amsl_m,
                                      base_latlon_deg=self._base_latlon_deg.get(sid))

        def done(handle: CommandHandle) -> None:
            t_s = now_s if handle.completed_s is None else handle.completed_s
            reason = "" if handle.error is None else str(handle.error)
            self.planner.handle_result(ActionResult(action.action_id, sid, handle.accepted, reason,
                                                    resent=handle.attempts > 1,
                                                    temporary=handle.result is MavResult.TEMPORARILY_REJECTED), t_s)
            if handle.error is not None:  # with what the vehicle said meanwhile (STATUSTEXT, PX4 EVENT)
                said = list(dict.fromkeys(m.text for t, m in rec.statustexts if now_s - 0.5 <= t <= t_s + 0.5))
                self._event(t_s, "command_failed", sid, {"command": handle.name, "error": reason,
                                                         "vehicle_said": said})

        self.commands.submit(sid, command.command_id, command.params, now_s, timeout_s=self.cfg.link.command_timeout_s,
                             retries=self.cfg.link.command_retries, on_done=done)

    def _send_setpoints(self, now_s: float, view: ControlView, step: ControlStep, snap: FleetSnapshot,
                        rows: NDArray[np.intp], fresh: NDArray[np.bool_]) -> None:
        """One velocity setpoint (``gcs.control.setpoints``) to every streaming, live vehicle; zero
        velocity to those whose position is stale (held until it is fresh)."""
        send = np.flatnonzero(view.streaming & snap.alive[rows]).tolist()
        if not send:
            return
        velocities = setpoint_velocities(
            send, snap.positions_ned_m[rows], snap.altitude_m[rows], view.covering | view.docking,
            step.velocities_ned_m_s, view.goal_ned_m, view.altitude_m, self.speed_limit_m_s, self.cfg.control.kappa)
        time_boot_ms = int(now_s * 1000.0) & 0xFFFFFFFF
        encode, outbox, ids = self.codec.encode_velocity_setpoint, self._outbox, self._system_id_list
        last, first = self.last_setpoint_s, self.first_setpoint_s
        fastest = self.max_setpoint_speed_m_s
        for i, vel in zip(send, velocities):
            sysid = ids[i]
            if not fresh[i]:
                vel = (0.0, 0.0, 0.0)
            outbox.append((encode(sysid, vel, time_boot_ms), sysid))
            last[sysid] = now_s
            first.setdefault(sysid, now_s)
            fastest = max(fastest, math.hypot(vel[0], vel[1]))
        self.max_setpoint_speed_m_s = fastest
        self.counters["setpoints"] += len(send)

    # ----------------------------------------------------------------- output
    def route(self, system_id: int) -> Hashable | None:
        """The source a vehicle's slot is bound to (None: not bound yet)."""
        record = self.fleet.records.get(system_id)
        return None if record is None else record.source

    def routes(self, system_id: int) -> list[Hashable]:
        """Where to send a vehicle's datagrams: its bound source, and the candidates of an open
        slot (empty: nobody yet; the edge sends to the vehicle's configured peer)."""
        return self.fleet.routes(system_id)

    def take_outbox(self) -> list[tuple[bytes, int | None]]:
        """Datagrams to send, each with its vehicle's system id (None: broadcast)."""
        out = self._outbox
        out += [(data, sysid) for sysid, data in self.commands.take_outbox()]
        out += [(data, sysid) for sysid, data in self.streams.take_outbox()]
        if self.failsafe_setup is not None:
            out += [(data, sysid) for sysid, data in self.failsafe_setup.take_outbox()]
        self._outbox = []
        for violation in self.invariants.check_outgoing(self._tick_s, out):
            self._events.append(violation.to_event())
        if self.signing is not None:
            out = self._sign_outbox(out)
        return out

    def _sign_outbox(self, out: list[tuple[bytes, int | None]]) -> list[tuple[bytes, int | None]]:
        """Every datagram (one frame each) signed, stamped at the latest tick's time."""
        signing = self.signing
        assert signing is not None
        unix_s = self.signing_epoch_unix_s + self._tick_s * self.signing_unix_s_per_s
        signed = signing.sign_all([data for data, _ in out], unix_s)
        return [(data, sysid) for data, (_, sysid) in zip(signed, out)]

    def take_events(self) -> list[dict[str, Any]]:
        out, self._events = self._events, []
        return out

    def take_metrics(self) -> list[dict[str, Any]]:
        out, self._metrics = self._metrics, []
        return out

    def request_shutdown(self, now_s: float, mode: str | None = None) -> None:
        """Land or return every airborne vehicle (mission.shutdown by default)."""
        self.planner.request_shutdown(now_s, mode)

    def operator_command(self, command: str, now_s: float, system_id: int | None = None,
                         via: str = "") -> dict[str, Any]:
        """An operator's command between ticks (``gcs.station.operator``): return one vehicle,
        return all, land all, hold or resume launches; its ``operator_command`` event record."""
        return apply_operator_command(self, command, now_s, system_id, via)

    @property
    def finished(self) -> bool:
        return self.planner.finished

    def status_rows(self) -> list[dict[str, Any]]:
        """One row per vehicle for the live status view."""
        return status_rows(self)

    def _failsafe_tick(self, now_s: float) -> None:
        """Autopilot failsafe setup: retries, its events; once every vehicle's setup has ended,
        the launch gates (a vehicle whose setup failed is never launched) and the mission clock."""
        setup = self.failsafe_setup
        assert setup is not None
        setup.poll(now_s)
        for t_s, kind, system_id, detail in setup.take_events():
            self._event(t_s, kind, system_id, detail)
        if self.started and not self.planner.started and not self.planner.ending and setup.settled:
            self.planner.start(now_s)
        if self.planner.started:  # each gate follows its vehicle's setup (a resumed one re-runs)
            setup.apply_gates(self.planner, now_s)

    def _event(self, t_s: float, kind: str, system_id: int | None, detail: dict[str, Any]) -> None:
        record: dict[str, Any] = {"t_s": t_s, "event": kind}
        if system_id is not None:
            record["system_id"] = system_id
        record.update(detail)
        self._events.append(record)

