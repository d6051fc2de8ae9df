"""Per-vehicle telemetry records and the fleet snapshot the control tick reads.

``Fleet.apply(message, source, now_s)`` folds one typed message (``gcs.mavlink.messages``) into
the record of its system id, stamped with the ground receive time ``now_s``; vehicle time
(``time_boot_ms``) is kept where the message has it. ``Fleet.snapshot(now_s)`` returns arrays in
a fixed, sorted system-id order. Pure: no I/O, no clock.

- Source binding (``gcs.station.binding``): a slot listens to its pinned source, else to the
  source that earned it (``bind_rule``: a consistent stream of heartbeats and positions; None:
  the first speaker); messages claiming that id from another address are ignored and counted
  (``roaming_rejected``) unless ``allow_roaming``, or the vehicle is lost and
  ``rebind_after_loss`` (a rebooted radio or companion computer may come back on a new port),
  when the new source must earn the slot again. ``trusted_sources``: the bound and pinned ones.
- Positions in the mission frame: from GLOBAL_POSITION_INT projected at the mission origin
  (``gcs.geo``), or, for vehicles configured with ``local_origin_ned_m``, LOCAL_POSITION_NED plus
  that offset of the vehicle's EKF origin in the mission frame. Altitude is positive up: the
  GLOBAL_POSITION_INT ``relative_alt`` (above home), or ``-(z + origin down)``.
- Pack voltage from BATTERY_STATUS (SPEC §7), falling back to SYS_STATUS when no BATTERY_STATUS
  voltage arrived within ``battery_stale_s``; every sample goes through the record's
  ``gcs.voltage_filter.VoltageFilter`` (spikes, 0 V, dropped cells) and ``voltage_v`` is the
  filtered value (``voltage_raw_v`` the last raw one). The slope comes from a pluggable estimator
  (default ``gcs.battery.SlopeEstimator``) fed with vehicle time: the last ``time_boot_ms``
  carried forward by the ground time elapsed since it arrived.
- Alive: an autopilot HEARTBEAT within ``heartbeat_timeout_s``. Lost vehicles come back on their
  own when heartbeats return. A reboot is ``time_boot_ms`` going backwards.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from collections.abc import Callable, Hashable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from gcs.battery.slope import SlopeEstimator
from gcs.battery.voltage_filter import VoltageFilter
from gcs.common.geo import GeoOrigin, latlon_to_ned_m_scalar
from gcs.mavlink.autopilots import MAV_AUTOPILOT_INVALID, AutopilotKind
from gcs.mavlink.messages import (
    AutopilotEvent,
    BatteryStatus,
    ExtendedSysState,
    GlobalPosition,
    Heartbeat,
    HomePosition,
    LandedState,
    LocalPosition,
    Message,
    StatusText,
    SysStatus,
    time_boot_ms_of,
)
from gcs.mavlink.streams import is_reboot
from gcs.station.binding import BindRule, SlotBinder

ROAMING_EVENT_PERIOD_S = 1.0
"""At most one ``roaming_rejected`` event a second per vehicle (a spoofer's flood, from one
address or many, must not flood the events log); ``counters['roaming_rejected_messages']`` counts
them all."""


class SlopeEstimatorLike(Protocol):
    """What the fleet needs of a voltage-slope estimator."""

    def update(self, t_s: float, voltage_v: float) -> float: ...

    @property
    def slope_v_s(self) -> float: ...

    def reset(self) -> None: ...


@dataclass(frozen=True)
class VehicleSpec:
    """A fleet member. ``local_origin_ned_m``: its EKF origin in the mission frame (NED m);
    when set, positions come from LOCAL_POSITION_NED instead of GLOBAL_POSITION_INT."""

    system_id: int
    local_origin_ned_m: tuple[float, float, float] | None = None
    battery_id: int = 0


@dataclass(frozen=True)
class FleetEvent:
    """Something the mission and the status view care about: ``discovered`` (auto-added),
    ``connected`` (first heartbeat), ``lost``, ``back``, ``reboot``, ``roaming_rejected``,
    ``statustext`` (``detail`` holds the text)."""

    kind: str
    system_id: int
    t_s: float
    detail: str = ""


@dataclass
class VehicleRecord:
    """Latest typed telemetry of one vehicle, each with its ground receive time (``*_rx_s``)."""

    spec: VehicleSpec
    estimator: SlopeEstimatorLike
    source: Hashable | None = None
    autopilot_component: int | None = None
    heartbeat: Heartbeat | None = None
    heartbeat_rx_s: float | None = None
    battery: BatteryStatus | None = None
    battery_rx_s: float | None = None
    sys_status: SysStatus | None = None
    sys_status_rx_s: float | None = None
    global_position: GlobalPosition | None = None
    local_position: LocalPosition | None = None
    extended_state: ExtendedSysState | None = None
    extended_state_rx_s: float | None = None
    home: HomePosition | None = None
    statustexts: deque[tuple[float, StatusText]] = field(default_factory=lambda: deque(maxlen=32))
    position_ned_m: tuple[float, float] = (math.nan, math.nan)
    altitude_m: float = math.nan
    vel_ned_m_s: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    position_rx_s: float | None = None
    voltage_v: float = math.nan
    """Filtered pack voltage (``gcs.voltage_filter``): what alpha, the switch and v_crit see."""
    voltage_raw_v: float = math.nan
    voltage_filter: VoltageFilter = field(default_factory=VoltageFilter)
    voltage_rx_s: float | None = None
    voltage_source: str = ""
    last_time_boot_ms: int | None = None
    last_time_boot_rx_s: float | None = None
    reboots: int = 0
    roaming_source: Hashable | None = None
    roaming_event_s: float = -math.inf
    alive: bool = False
    ever_alive: bool = False

    @property
    def system_id(self) -> int:
        return self.spec.system_id

    def vehicle_time_s(self, now_s: float) -> float:
        """Best estimate of the vehicle's time_boot at ground time ``now_s`` (NaN if unknown)."""
        if self.last_time_boot_ms is None or self.last_time_boot_rx_s is None:
            return math.nan
        return self.last_time_boot_ms / 1000.0 + max(0.0, now_s - self.last_time_boot_rx_s)


@dataclass(frozen=True)
class FleetSnapshot:
    """The fleet at ground time ``t_s``; row i of every array is ``system_ids[i]``.

    Unknown values are NaN (positions, voltages, slopes, vehicle time) or ``inf`` (ages).
    ``landed``: EXTENDED_SYS_STATE says ON_GROUND, or (no landed state known: ``landed_known``
    False) the relative altitude is at most ``ground_altitude_m`` (unknown too: on the ground).
    It is never guessed from the armed flag: a vehicle may arm before its first landed state.
    The armed flag's age is ``heartbeat_age_s``, the landed state's ``landed_age_s``.
    """

    t_s: float
    system_ids: NDArray[np.int64]            # (N,)
    positions_ned_m: NDArray[np.float64]     # (N, 2)
    altitude_m: NDArray[np.float64]          # (N,)
    vel_ned_m_s: NDArray[np.float64]         # (N, 3)
    voltages_v: NDArray[np.float64]          # (N,)
    voltage_slopes_v_s: NDArray[np.float64]  # (N,)
    alive: NDArray[np.bool_]                 # (N,)
    armed: NDArray[np.bool_]                 # (N,)
    landed: NDArray[np.bool_]                # (N,)
    landed_state: NDArray[np.int64]          # (N,) LandedState
    landed_known: NDArray[np.bool_]          # (N,) a landed state (not UNDEFINED) was reported
    landed_age_s: NDArray[np.float64]        # (N,) age of the last EXTENDED_SYS_STATE
    has_position: NDArray[np.bool_]          # (N,)
    mode_names: tuple[str, ...]
    autopilot_kinds: tuple[AutopilotKind, ...]
    heartbeat_age_s: NDArray[np.float64]     # (N,)
    position_age_s: NDArray[np.float64]      # (N,)
    voltage_age_s: NDArray[np.float64]       # (N,)
    vehicle_time_s: NDArray[np.float64]      # (N,) last time_boot, carried forward to t_s

    def index_of(self, system_id: int) -> int:
        """Row of a system id; raises KeyError when it is not in the fleet."""
        rows = np.flatnonzero(self.system_ids == system_id)
        if rows.size == 0:
            raise KeyError(f"system id {system_id} not in the fleet")
        return int(rows[0])


def _age(now_s: float, rx_s: float | None) -> float:
    return math.inf if rx_s is None else max(0.0, now_s - rx_s)


class Fleet:
    """Telemetry records keyed by system id, and the snapshot the control tick reads."""

    def __init__(
        self, vehicles: Iterable[VehicleSpec | int], origin: GeoOrigin,
        heartbeat_timeout_s: float = 3.0, battery_stale_s: float = 5.0,
        allow_roaming: bool = False, rebind_after_loss: bool = True, auto_add: bool = False,
        slope_estimator_factory: Callable[[], SlopeEstimatorLike] = SlopeEstimator,
        ground_altitude_m: float = 0.3, bind_rule: BindRule | None = None,
    ) -> None:
        """``ground_altitude_m``: at or below this relative altitude (m) a vehicle whose landed
        state is unknown is taken to be on the ground. ``bind_rule``: what a source must send to
        win a slot (None: its first message)."""
        self.ground_altitude_m = ground_altitude_m
        self.origin = origin
        self._origin_far_from_null_island = abs(origin.lat_deg) > 1.0 or abs(origin.lon_deg) > 1.0
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.battery_stale_s = battery_stale_s
        self.allow_roaming = allow_roaming
        self.rebind_after_loss = rebind_after_loss
        self.auto_add = auto_add
        self._factory = slope_estimator_factory
        self.records: dict[int, VehicleRecord] = {}
        self.counters: Counter[str] = Counter()
        self._events: list[FleetEvent] = []
        self.binder = SlotBinder(bind_rule)
        self.trusted_sources: frozenset[Hashable] = frozenset()
        """The sources slots are bound or pinned to (the receive path's fast lane)."""
        for vehicle in vehicles:
            self.add(vehicle if isinstance(vehicle, VehicleSpec) else VehicleSpec(int(vehicle)))

    def add(self, spec: VehicleSpec) -> VehicleRecord:
        """Add a vehicle; raises ValueError on a duplicate system id."""
        if not 1 <= spec.system_id <= 255:
            raise ValueError(f"system id must be 1..255, got {spec.system_id}")
        if spec.system_id in self.records:
            raise ValueError(f"duplicate system id {spec.system_id}")
        record = self.records[spec.system_id] = VehicleRecord(spec, self._factory())
        self._order = np.array(sorted(self.records), dtype=np.int64)
        return record

    @property
    def system_ids(self) -> Sequence[int]:
        return [int(s) for s in self._order]

    # ----------------------------------------------------------------- sources
    def pin(self, system_id: int, source: Hashable) -> None:
        """Slot ``system_id`` listens to ``source`` only (a configured address)."""
        self.binder.pin(system_id, source)
        self._bind(self.records[system_id], source)

    def restore_source(self, system_id: int, source: Hashable) -> None:
        """Bind a slot to a source it was bound to before a restart (a journal)."""
        record = self.records[system_id]
        if system_id not in self.binder.pins:
            self._bind(record, source)

    def is_candidate(self, system_id: int, source: Hashable) -> bool:
        """``source`` claims slot ``system_id``, which is open, and has not earned it yet."""
        return self.binder.is_candidate(system_id, source)

    def knows(self, source: Hashable) -> bool:
        """A slot is bound or pinned to ``source``, or it is a candidate for one."""
        return source in self.trusted_sources or self.binder.has_candidate(source)

    def routes(self, system_id: int) -> list[Hashable]:
        """Where to send to a vehicle: its bound source, and the candidates of an open slot."""
        record = self.records.get(system_id)
        if record is None:
            return []
        out = [] if record.source is None else [record.source]
        return out + [s for s in self.binder.candidate_sources(system_id) if s != record.source]

    def _bind(self, record: VehicleRecord, source: Hashable) -> None:
        record.source = source
        self.binder.forget(record.system_id)
        self.trusted_sources = frozenset({r.source for r in self.records.values() if r.source is not None})

    # ----------------------------------------------------------------- apply
    def apply(self, message: Message, source: Hashable, now_s: float) -> bool:
        """Fold one message in; returns False when it was ignored (unknown id, wrong source...)."""
        record = self.records.get(message.system_id)
        if record is None:
            if not self.auto_add or not isinstance(message, Heartbeat) or message.autopilot == MAV_AUTOPILOT_INVALID:
                self.counters["unknown_system"] += 1
                return False
            record = self.add(VehicleSpec(message.system_id))
            self._event("discovered", record, now_s)
        if record.source != source and not self._check_source(record, source, message, now_s):
            return False
        if isinstance(message, Heartbeat):
            return self._apply_heartbeat(record, message, now_s)
        if record.autopilot_component is not None and message.component_id != record.autopilot_component:
            self.counters["other_component"] += 1
            return False
        boot_ms = time_boot_ms_of(message)
        if boot_ms is not None:
            if is_reboot(record.last_time_boot_ms, boot_ms):
                record.reboots += 1
                record.estimator.reset()
                self._event("reboot", record, now_s, f"time_boot_ms {record.last_time_boot_ms} -> {boot_ms}")
            record.last_time_boot_ms, record.last_time_boot_rx_s = boot_ms, now_s
        if isinstance(message, GlobalPosition):
            record.global_position = message
            if message.lat_deg == 0.0 and message.lon_deg == 0.0 and self._origin_far_from_null_island:
                self.counters["position_without_fix"] += 1  # autopilots send 0/0 before a fix
            elif record.spec.local_origin_ned_m is None:
                ne_m = latlon_to_ned_m_scalar(message.lat_deg, message.lon_deg, self.origin)
                self._set_position(record, ne_m, message.relative_alt_m, message.vel_ned_m_s, now_s)
        elif isinstance(message, LocalPosition):
            record.local_position = message
            offset = record.spec.local_origin_ned_m
            if offset is not None:
                pos = message.pos_ned_m
                self._set_position(record, (pos[0] + offset[0], pos[1] + offset[1]),
                                   -(pos[2] + offset[2]), message.vel_ned_m_s, now_s)
        elif isinstance(message, BatteryStatus):
            if message.battery_id != record.spec.battery_id:
                return False
            record.battery, record.battery_rx_s = message, now_s
            if message.voltage_v is not None:
                self._set_voltage(record, message.voltage_v, "battery_status", now_s)
        elif isinstance(message, SysStatus):
            record.sys_status, record.sys_status_rx_s = message, now_s
            battery_fresh = (
                record.voltage_source == "battery_status"
                and _age(now_s, record.voltage_rx_s) <= self.battery_stale_s
            )
            if message.voltage_v is not None and not battery_fresh:
                self._set_voltage(record, message.voltage_v, "sys_status", now_s)
        elif isinstance(message, ExtendedSysState):
            record.extended_state, record.extended_state_rx_s = message, now_s
        elif isinstance(message, HomePosition):
            record.home = message
        elif isinstance(message, StatusText):
            record.statustexts.append((now_s, message))
            self._event("statustext", record, now_s, message.text)
        elif isinstance(message, AutopilotEvent):  # PX4's reasons (a refusal's) come as EVENTs
            text = f"event 0x{message.event_id:08x} args {message.arguments.rstrip(bytes(1)).hex() or '-'}"
            record.statustexts.append((now_s, StatusText(message.system_id, message.component_id,
                                                         message.log_level, text)))
            self._event("autopilot_event", record, now_s, text)
        return True

    def _check_source(self, record: VehicleRecord, source: Hashable, message: Message, now_s: float) -> bool:
        """May a message from ``source`` (not the slot's bound source) be applied?"""
        pin = self.binder.pins.get(record.system_id)
        if pin is None:
            if self.allow_roaming:  # any source, any time: nothing to earn
                self.counters["source_rebound" if record.source is not None else "source_bound"] += 1
                self._bind(record, source)
                return True
            if record.source is None or (self.rebind_after_loss and not self._is_alive(record, now_s)):
                if not self.binder.offer(record.system_id, source, message, now_s):
                    self.counters["binding_pending"] += 1
                    return False
                if record.source is not None:
                    self.counters["source_rebound"] += 1
                self._bind(record, source)
                return True
        # every one is counted; the events log gets at most one a second per vehicle (a flood from
        # many addresses in turn is as bounded as one from a single address)
        self.counters["roaming_rejected_messages"] += 1
        if now_s - record.roaming_event_s >= ROAMING_EVENT_PERIOD_S:
            record.roaming_source, record.roaming_event_s = source, now_s
            self._event("roaming_rejected", record, now_s, repr(source))
        return False

    def _apply_heartbeat(self, record: VehicleRecord, hb: Heartbeat, now_s: float) -> bool:
        if hb.autopilot == MAV_AUTOPILOT_INVALID:
            self.counters["non_autopilot_heartbeat"] += 1
            return False
        if record.autopilot_component is None:
            record.autopilot_component = hb.component_id
        elif hb.component_id != record.autopilot_component:
            self.counters["other_component"] += 1
            return False
        was_alive = self._is_alive(record, now_s)
        record.heartbeat, record.heartbeat_rx_s = hb, now_s
        if not was_alive:
            self.binder.forget(record.system_id)  # its slot is no longer open
            self._event("back" if record.ever_alive else "connected", record, now_s)
        record.alive = record.ever_alive = True
        return True

    def _set_position(self, record: VehicleRecord, ne_m: tuple[float, float], alt_m: float,
                      vel: tuple[float, float, float], now_s: float) -> None:
        record.position_ned_m, record.altitude_m, record.vel_ned_m_s = ne_m, alt_m, vel
        record.position_rx_s = now_s

    def _set_voltage(self, record: VehicleRecord, voltage_v: float, source: str, now_s: float) -> None:
        if source != record.voltage_source:
            record.estimator.reset()
            record.voltage_filter.reset()
            record.voltage_source = source
        t_vehicle_s = record.vehicle_time_s(now_s)
        record.voltage_raw_v = voltage_v
        filtered_v = record.voltage_filter.update(t_vehicle_s if math.isfinite(t_vehicle_s) else now_s, voltage_v)
        if not math.isfinite(filtered_v):
            return
        record.voltage_v, record.voltage_rx_s = filtered_v, now_s
        if math.isfinite(t_vehicle_s):
            record.estimator.update(t_vehicle_s, filtered_v)

    # ----------------------------------------------------------------- time
    def _is_alive(self, record: VehicleRecord, now_s: float) -> bool:
        return record.heartbeat_rx_s is not None and now_s - record.heartbeat_rx_s <= self.heartbeat_timeout_s

    def watchdog(self, now_s: float) -> list[FleetEvent]:
        """Mark vehicles lost after the heartbeat timeout; returns the events raised now."""
        lost: list[FleetEvent] = []
        for record in self.records.values():
            if record.alive and not self._is_alive(record, now_s):
                record.alive = False
                self._event("lost", record, now_s)
                lost.append(self._events[-1])
        return lost

    def take_events(self) -> list[FleetEvent]:
        """Events since the last call (discovered, lost, back, reboot, ...)."""
        out, self._events = self._events, []
        return out

    def _event(self, kind: str, record: VehicleRecord, now_s: float, detail: str = "") -> None:
        self.counters[kind] += 1
        self._events.append(FleetEvent(kind, record.system_id, now_s, detail))

    # ----------------------------------------------------------------- snapshot
    def snapshot(self, now_s: float) -> FleetSnapshot:
        """Arrays of the whole fleet at ground time ``now_s`` (no state changes)."""
        records = self.records
        recs = [records[s] for s in self._order.tolist()]
        n = len(recs)
        # One pass over the records: a row of floats each (one array conversion), plus the rest.
        floats: list[tuple[float, ...]] = []
        landed_states: list[int] = []
        landed_ages: list[float] = []
        armed_list: list[bool] = []
        alive_list: list[bool] = []
        modes: list[str] = []
        kinds: list[AutopilotKind] = []
        for r in recs:
            hb, ext = r.heartbeat, r.extended_state
            landed_states.append(int(ext.landed_state) if ext is not None else 0)
            landed_ages.append(_age(now_s, r.extended_state_rx_s))
            if hb is None:
                armed_list.append(False)
                modes.append("")
                kinds.append(AutopilotKind.UNKNOWN)
            else:
                armed_list.append(hb.armed)
                modes.append(hb.mode_name)
                kinds.append(hb.autopilot_kind)
            alive_list.append(self._is_alive(r, now_s))
            floats.append((*r.position_ned_m, *r.vel_ned_m_s, r.altitude_m, r.voltage_v, r.estimator.slope_v_s,
                           _age(now_s, r.heartbeat_rx_s), _age(now_s, r.position_rx_s), _age(now_s, r.voltage_rx_s),
                           r.vehicle_time_s(now_s)))
        table = np.array(floats, dtype=np.float64).reshape(n, 12)
        columns = table[:, 5:].T.copy()  # (7, N): one contiguous row per per-vehicle scalar
        landed_state = np.array(landed_states, dtype=np.int64)
        armed = np.array(armed_list, dtype=bool)
        known = landed_state != int(LandedState.UNDEFINED)
        alt = columns[0]
        low = np.where(np.isfinite(alt), alt <= self.ground_altitude_m, True)
        landed = np.where(known, landed_state == int(LandedState.ON_GROUND), low)
        positions = table[:, 0:2].copy()
        return FleetSnapshot(
            t_s=now_s,
            system_ids=self._order.copy(),
            positions_ned_m=positions,
            altitude_m=columns[0],
            vel_ned_m_s=table[:, 2:5].copy(),
            voltages_v=columns[1],
            voltage_slopes_v_s=columns[2],
            alive=np.array(alive_list, dtype=bool),
            armed=armed,
            landed=np.asarray(landed, dtype=bool),
            landed_state=landed_state,
            landed_known=known,
            landed_age_s=np.array(landed_ages, dtype=np.float64),
            has_position=np.all(np.isfinite(positions), axis=1),
            mode_names=tuple(modes),
            autopilot_kinds=tuple(kinds),
            heartbeat_age_s=columns[3],
            position_age_s=columns[4],
            voltage_age_s=columns[5],
            vehicle_time_s=columns[6],
        )
