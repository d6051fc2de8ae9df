"""Mission invariants, checked on every control tick and on every outgoing datagram. Pure: no I/O,
no clock (handed ``now_s``).

- ``air_voltage``: no vehicle in the air (from telemetry: alive, not landed) reports a voltage
  below v_empty;
- ``setpoint_speed``: every velocity setpoint sent is within its vehicle's horizontal speed limit;
- ``foreign_target``: every command or setpoint is addressed to a system id of the fleet (a
  broadcast, target 0, counts as foreign) and to the vehicle it is routed to;
- ``setpoint_gap``: while a vehicle is airborne, streaming and not lost, its setpoint stream has
  no gap longer than its autopilot's timeout (ArduPilot GUID_TIMEOUT 3 s, PX4 COM_OF_LOSS_T 1 s),
  after which the autopilot would brake / fall back to hold on its own.

Each violation is counted (``InvariantMonitor.counts``) and returned as a :class:`Violation`
for the events log. The state invariants (voltage, gap) are reported once per excursion: a
vehicle below v_empty counts once until it is back above or down; a gap once until the next
setpoint.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.common import fastpaths
from mavwire import HEADER_LEN_V1, HEADER_LEN_V2, MIN_FRAME_LEN_V1, STX_V1, STX_V2, TARGET_SYSTEM_OFFSET

INVARIANTS = ("air_voltage", "setpoint_speed", "foreign_target", "setpoint_gap")
SPEED_TOLERANCE_M_S = 1e-6
"""Float slack on the speed limit (setpoints travel as float32)."""

MSG_ID_SET_POSITION_TARGET_LOCAL_NED = 84
_VXVY = struct.Struct("<ff")
_VXVY_OFFSET = 16
"""SET_POSITION_TARGET_LOCAL_NED payload: time_boot_ms (4), x, y, z (12), then vx, vy."""
_SETPOINT_TARGET_OFFSET = TARGET_SYSTEM_OFFSET[MSG_ID_SET_POSITION_TARGET_LOCAL_NED]
"""Payload offset of the setpoint's target_system (50: after the 12 floats and the type mask)."""
_SETPOINT_TARGET_AT = HEADER_LEN_V2 + _SETPOINT_TARGET_OFFSET


@dataclass(frozen=True)
class OutgoingFrame:
    """What the invariants need of one outgoing MAVLink frame."""

    msg_id: int
    target_system: int | None
    """None: the message has no target (HEARTBEAT, TIMESYNC...)."""
    vel_xy_m_s: tuple[float, float] | None = None
    """Horizontal velocity of a SET_POSITION_TARGET_LOCAL_NED setpoint."""


def decode_outgoing(datagram: bytes) -> OutgoingFrame | None:
    """Header, target and (for setpoints) velocity of a MAVLink 1 or 2 frame; None if not one.

    MAVLink 2 drops trailing zero bytes of a payload; they are restored before reading."""
    if len(datagram) < MIN_FRAME_LEN_V1:
        return None
    if datagram[0] == STX_V2 and len(datagram) >= HEADER_LEN_V2:
        length, msg_id, start = datagram[1], datagram[7] | datagram[8] << 8 | datagram[9] << 16, HEADER_LEN_V2
    elif datagram[0] == STX_V1:
        length, msg_id, start = datagram[1], datagram[5], HEADER_LEN_V1
    else:
        return None
    payload = datagram[start:start + length]
    offset = TARGET_SYSTEM_OFFSET.get(msg_id)
    target = None
    if offset is not None:
        target = payload[offset] if offset < len(payload) else 0
    vel = None
    if msg_id == MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
        raw = payload[_VXVY_OFFSET:_VXVY_OFFSET + 8].ljust(8, b"\0")
        vel = _VXVY.unpack(raw)
    return OutgoingFrame(msg_id, target, vel)


@dataclass(frozen=True)
class Violation:
    """One broken invariant at ``t_s`` (``system_id`` None: not about one fleet vehicle)."""

    invariant: str
    t_s: float
    system_id: int | None
    detail: dict[str, Any] = field(default_factory=dict)

    def to_event(self) -> dict[str, Any]:
        record: dict[str, Any] = {"t_s": self.t_s, "event": "invariant_violation",
                                  "invariant": self.invariant}
        if self.system_id is not None:
            record["system_id"] = self.system_id
        record.update(self.detail)
        return record


class InvariantMonitor:
    """The four invariants over one fleet, in config order.

    system_ids : (N,) int. speed_limits_m_s : (N,) float. setpoint_timeouts_s : (N,) float, each
    vehicle's autopilot setpoint timeout (``AutopilotProfile.setpoint_timeout_s``).
    """

    def __init__(self, system_ids: ArrayLike, speed_limits_m_s: ArrayLike, setpoint_timeouts_s: ArrayLike,
                 v_empty_v: float) -> None:
        self.system_ids = [int(s) for s in np.asarray(system_ids).ravel()]
        self._index = {s: i for i, s in enumerate(self.system_ids)}
        self.speed_limits_m_s = np.asarray(speed_limits_m_s, dtype=float)
        self._limits_m_s = [float(v) for v in self.speed_limits_m_s]
        self.setpoint_timeouts_s = np.asarray(setpoint_timeouts_s, dtype=float)
        self.v_empty_v = float(v_empty_v)
        n = len(self.system_ids)
        self.counts: dict[str, int] = {name: 0 for name in INVARIANTS}
        self.last_setpoint_s = np.full(n, -math.inf)
        self._watch_since_s = np.full(n, math.nan)
        """Since when each vehicle has been airborne, streaming and alive (NaN: it is not)."""
        self._gap_reported = np.zeros(n, dtype=bool)
        self.last_gap_s: list[float | None] = [None] * n
        """When each vehicle's last setpoint gap began: its last setpoint before it (None: none yet)."""
        self._below_empty = np.zeros(n, dtype=bool)

    @property
    def total(self) -> int:
        """Violations of every invariant so far."""
        return sum(self.counts.values())

    def summary(self) -> dict[str, int]:
        """Per-invariant counts plus ``total`` (JSON-ready)."""
        return {**self.counts, "total": self.total}

    def restore(self, counts: dict[str, int]) -> None:
        """Continue the counts of an earlier run (a resumed mission)."""
        for name in INVARIANTS:
            self.counts[name] = int(counts.get(name, 0))

    def _violation(self, invariant: str, t_s: float, system_id: int | None,
                   detail: dict[str, Any]) -> Violation:
        self.counts[invariant] += 1
        return Violation(invariant, t_s, system_id, detail)

    # ----------------------------------------------------------------- per tick
    def check_tick(self, now_s: float, alive: NDArray[np.bool_], airborne: NDArray[np.bool_],
                   voltages_v: NDArray[np.float64], streaming: NDArray[np.bool_]) -> list[Violation]:
        """Voltage and setpoint-gap invariants from this tick's telemetry and mission view.

        alive, airborne, streaming : (N,) bool; voltages_v : (N,) float (NaN: unknown)."""
        out: list[Violation] = []
        flying = alive & airborne
        with np.errstate(invalid="ignore"):
            low = flying & (voltages_v < self.v_empty_v)
        for i in np.flatnonzero(low & ~self._below_empty):
            out.append(self._violation("air_voltage", now_s, self.system_ids[i], {
                "voltage_v": float(voltages_v[i]), "v_empty_v": self.v_empty_v}))
        self._below_empty = low

        watched = flying & streaming
        since = self._watch_since_s
        since[~watched] = math.nan
        since[watched & np.isnan(since)] = now_s
        self._gap_reported &= watched
        ref = np.maximum(self.last_setpoint_s, np.where(watched, since, math.inf))
        gap = np.where(watched, now_s - ref, 0.0)
        for i in np.flatnonzero((gap > self.setpoint_timeouts_s) & ~self._gap_reported):
            self._gap_reported[i] = True
            self.last_gap_s[i] = float(now_s - gap[i])
            out.append(self._violation("setpoint_gap", now_s, self.system_ids[i], {
                "gap_s": float(gap[i]), "timeout_s": float(self.setpoint_timeouts_s[i])}))
        return out

    def gap_starts_s(self, now_s: float) -> list[float | None]:
        """Per vehicle, when its latest setpoint gap beyond its autopilot's timeout began (its last
        setpoint before it), counting a gap still open at ``now_s`` (a stalled station sees it at
        the start of its next tick, before the check); None: none yet."""
        out = list(self.last_gap_s)
        open_gap = ~np.isnan(self._watch_since_s) & (now_s - self.last_setpoint_s > self.setpoint_timeouts_s)
        for i in np.flatnonzero(open_gap):
            out[i] = float(self.last_setpoint_s[i])
        return out

    # ----------------------------------------------------------------- per datagram
    def check_outgoing(self, now_s: float,
                       datagrams: Iterable[tuple[bytes, int | None]]) -> list[Violation]:
        """Targets and setpoint speeds of datagrams about to be sent, each with the system id it
        is routed to (None: broadcast to every endpoint)."""
        out: list[Violation] = []
        index, limits = self._index, self._limits_m_s
        streamed: list[int] = []
        vel: tuple[float, ...] | None
        fast = fastpaths.ENABLED  # off: every datagram through decode_outgoing
        for data, routed_to in datagrams:
            # Fast path (the bulk: MAVLink 2 setpoints, whole payload): no parsing beyond the header.
            if fast and len(data) > _SETPOINT_TARGET_AT and data[0] == STX_V2 \
                    and data[7] == MSG_ID_SET_POSITION_TARGET_LOCAL_NED and data[8] == 0 and data[9] == 0 \
                    and data[1] > _SETPOINT_TARGET_OFFSET:
                target, vel = data[_SETPOINT_TARGET_AT], _VXVY.unpack_from(data, HEADER_LEN_V2 + _VXVY_OFFSET)
            else:
                frame = decode_outgoing(data)
                if frame is None or frame.target_system is None:
                    continue
                target, vel = frame.target_system, frame.vel_xy_m_s
            i = index.get(target)
            if i is None or (routed_to is not None and routed_to != target):
                msg_id = data[7] | data[8] << 8 | data[9] << 16 if data[0] == STX_V2 else data[5]
                out.append(self._violation("foreign_target", now_s, None, {
                    "target_system": target, "routed_to": routed_to, "msg_id": msg_id}))
                continue
            if vel is not None:
                streamed.append(i)
                speed = math.hypot(vel[0], vel[1])
                if speed > limits[i] + SPEED_TOLERANCE_M_S:
                    out.append(self._violation("setpoint_speed", now_s, target, {
                        "speed_m_s": speed, "limit_m_s": limits[i]}))
        if streamed:
            self.last_setpoint_s[streamed] = now_s
            self._gap_reported[streamed] = False
        return out
