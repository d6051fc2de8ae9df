"""Per-vehicle telemetry stream requests, as a pure state machine handed ``now_s``.

Telemetry must be requested (SPEC §7). For each vehicle, once its autopilot heartbeat is seen:

1. every configured message is requested with MAV_CMD_SET_MESSAGE_INTERVAL (511) through the
   :class:`CommandTracker` (one at a time per vehicle: COMMAND_ACK cannot tell them apart);
2. if the vehicle answers UNSUPPORTED, or never acks after the retries, the vehicle falls back to
   REQUEST_DATA_STREAM for the stream groups that carry those messages (no ack exists, so the
   request is repeated while a stream stays missing);
3. everything is requested again after a reboot (``time_boot_ms`` going backwards) or after the
   heartbeat was lost and came back, and a single message is re-requested when it does not arrive
   within ``stale_periods`` of its period;
4. each requested message's received rate is measured over ``rate_window_s`` of mission time
   (at least ``RATE_WINDOW_PERIODS`` of its period); one below ``low_rate_fraction`` of its
   requested rate (another GCS's REQUEST_DATA_STREAM clobbered it, a reboot) is requested again,
   at most once a window (counter ``rate_rerequests``, event ``stream_rate_low`` from
   :meth:`StreamManager.take_events`).

REQUEST_DATA_STREAM bytes go to this manager's own outbox; commands to the tracker's.
"""

from __future__ import annotations

import enum
import functools
from collections import Counter, deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from gcs.mavlink.autopilots import MAV_AUTOPILOT_INVALID, MAV_CMD_SET_MESSAGE_INTERVAL
from gcs.mavlink.codec import MavlinkCodec, set_message_interval_params
from gcs.mavlink.commands import CommandHandle, CommandState, CommandTracker
from gcs.mavlink.messages import (
    Heartbeat,
    MavResult,
    Message,
    message_id,
    time_boot_ms_of,
)

MSG_SYS_STATUS, MSG_LOCAL_POSITION_NED, MSG_GLOBAL_POSITION_INT = 1, 32, 33
MSG_BATTERY_STATUS, MSG_HOME_POSITION, MSG_EXTENDED_SYS_STATE = 147, 242, 245

DEFAULT_RATES_HZ: Mapping[int, float] = {
    MSG_GLOBAL_POSITION_INT: 10.0,
    MSG_LOCAL_POSITION_NED: 10.0,
    MSG_BATTERY_STATUS: 2.0,
    MSG_SYS_STATUS: 2.0,
    MSG_EXTENDED_SYS_STATE: 1.0,
}
"""What the ground side needs, message id -> rate (Hz)."""

MAV_DATA_STREAM_EXTENDED_STATUS, MAV_DATA_STREAM_POSITION = 2, 6
MAV_DATA_STREAM_EXTRA1, MAV_DATA_STREAM_EXTRA3 = 10, 12

DATA_STREAM_OF_MESSAGE: Mapping[int, int] = {
    MSG_SYS_STATUS: MAV_DATA_STREAM_EXTENDED_STATUS,
    MSG_GLOBAL_POSITION_INT: MAV_DATA_STREAM_POSITION,
    MSG_LOCAL_POSITION_NED: MAV_DATA_STREAM_POSITION,
    MSG_BATTERY_STATUS: MAV_DATA_STREAM_EXTRA3,
    MSG_EXTENDED_SYS_STATE: MAV_DATA_STREAM_EXTENDED_STATUS,
    MSG_HOME_POSITION: MAV_DATA_STREAM_EXTRA3,
}
"""Legacy stream group (MAV_DATA_STREAM) carrying each message, as ArduPilot groups them."""

RATE_WINDOW_PERIODS = 5.0
"""The rate of a message is measured over at least this many of its periods."""

REBOOT_TOLERANCE_MS = 1000
"""time_boot_ms may step back this much (reordered datagrams) without counting as a reboot."""


def is_reboot(last_time_boot_ms: int | None, time_boot_ms: int, tolerance_ms: int = REBOOT_TOLERANCE_MS) -> bool:
    """True when vehicle time went backwards by more than ``tolerance_ms``."""
    return last_time_boot_ms is not None and time_boot_ms + tolerance_ms < last_time_boot_ms


class StreamMethod(enum.Enum):
    """How a vehicle's streams are requested."""

    MESSAGE_INTERVAL = "message_interval"
    DATA_STREAM = "data_stream"


@dataclass
class VehicleStreams:
    """Request state of one vehicle."""

    system_id: int
    method: StreamMethod = StreamMethod.MESSAGE_INTERVAL
    needs_request: bool = True
    handles: dict[int, CommandHandle] = field(default_factory=dict)
    last_arrival_s: dict[int, float] = field(default_factory=dict)
    requested_s: dict[int, float] = field(default_factory=dict)
    last_heartbeat_s: float | None = None
    last_time_boot_ms: int | None = None
    fallback_reason: str = ""
    requests: int = 0
    reboots: int = 0
    arrivals: dict[int, deque[float]] = field(default_factory=dict)
    """Per message id, receive times (mission s) within its rate window."""
    rate_checked_s: dict[int, float] = field(default_factory=dict)
    """Per message id, since when its rate may be judged (a request, or a re-request)."""


class StreamManager:
    """Requests and watches the telemetry streams of every vehicle that sends a heartbeat."""

    def __init__(
        self, codec: MavlinkCodec, tracker: CommandTracker,
        rates_hz: Mapping[int, float] = DEFAULT_RATES_HZ,
        data_streams: Mapping[int, int] = DATA_STREAM_OF_MESSAGE,
        heartbeat_timeout_s: float = 3.0, command_timeout_s: float = 1.0, command_retries: int = 2,
        stale_periods: float = 5.0, min_stale_s: float = 2.0, rerequest_interval_s: float = 5.0,
        rate_window_s: float = 3.0, low_rate_fraction: float = 0.5,
    ) -> None:
        self._codec = codec
        self._tracker = tracker
        self.rates_hz = dict(rates_hz)
        self.data_streams = dict(data_streams)
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.command_timeout_s = command_timeout_s
        self.command_retries = command_retries
        self.stale_periods = stale_periods
        self.min_stale_s = min_stale_s
        self.rerequest_interval_s = rerequest_interval_s
        self.rate_window_s = rate_window_s
        self.low_rate_fraction = low_rate_fraction
        self.vehicles: dict[int, VehicleStreams] = {}
        self._events: list[dict[str, Any]] = []
        self.counters: Counter[str] = Counter()
        self._outbox: list[tuple[int, bytes]] = []

    # ----------------------------------------------------------------- inputs
    def handle_message(self, message: Message, now_s: float) -> None:
        """Note arrivals; detect new vehicles, reboots and heartbeats that come back."""
        sysid = message.system_id
        if isinstance(message, Heartbeat):
            if message.autopilot == MAV_AUTOPILOT_INVALID:
                return  # a GCS, gimbal or camera: not the vehicle's autopilot
            vehicle = self.vehicles.get(sysid)
            if vehicle is None:
                vehicle = self.vehicles[sysid] = VehicleStreams(sysid)
                self.counters["vehicles"] += 1
            elif vehicle.last_heartbeat_s is not None and now_s - vehicle.last_heartbeat_s > self.heartbeat_timeout_s:
                self._restart(vehicle, "heartbeat_returned", now_s)
            vehicle.last_heartbeat_s = now_s
        vehicle = self.vehicles.get(sysid)
        if vehicle is None:
            return
        boot_ms = time_boot_ms_of(message)
        if boot_ms is not None:
            if is_reboot(vehicle.last_time_boot_ms, boot_ms):
                vehicle.reboots += 1
                self._restart(vehicle, "reboot", now_s)
            vehicle.last_time_boot_ms = boot_ms
        msg_id = message_id(message)
        vehicle.last_arrival_s[msg_id] = now_s
        if msg_id in self.rates_hz:
            window = vehicle.arrivals.get(msg_id)
            if window is None:
                window = vehicle.arrivals[msg_id] = deque()
            window.append(now_s)

    def poll(self, now_s: float) -> None:
        """Send the requests due now (call at the control or watchdog rate)."""
        for vehicle in self.vehicles.values():
            if vehicle.last_heartbeat_s is None or now_s - vehicle.last_heartbeat_s > self.heartbeat_timeout_s:
                continue  # lost: requests resume when its heartbeat returns
            if vehicle.needs_request:
                vehicle.needs_request = False
                vehicle.requests += 1
                self._request(vehicle, list(self.rates_hz), now_s)
                continue
            stale = self._stale(vehicle, now_s)
            if stale:
                self.counters["stale_rerequests"] += len(stale)
                self._request(vehicle, stale, now_s)
            slow = self._slow(vehicle, now_s)
            if slow:
                self._request(vehicle, slow, now_s)

    def take_events(self) -> list[dict[str, Any]]:
        """``stream_rate_low`` records since the last call (t_s, system_id, msg_id, measured_hz,
        requested_hz)."""
        out, self._events = self._events, []
        return out

    def window_s(self, msg_id: int) -> float:
        """The span (s) over which a message's received rate is measured."""
        return max(self.rate_window_s, RATE_WINDOW_PERIODS / self.rates_hz[msg_id])

    def measured_rate_hz(self, system_id: int, msg_id: int, now_s: float) -> float:
        """Arrivals of ``msg_id`` from the vehicle within its window before ``now_s``, per second."""
        window_s = self.window_s(msg_id)
        times = self.vehicles[system_id].arrivals.get(msg_id, ())
        return sum(1 for t in times if now_s - t < window_s) / window_s

    def _slow(self, vehicle: VehicleStreams, now_s: float) -> list[int]:
        """The messages arriving (not missing: :meth:`_stale` handles those) at under
        ``low_rate_fraction`` of their rate over a whole window since they were last requested."""
        out: list[int] = []
        for msg_id, rate_hz in self.rates_hz.items():
            times = vehicle.arrivals.get(msg_id)
            if not times:
                continue
            window_s = self.window_s(msg_id)
            while times and now_s - times[0] >= window_s:
                times.popleft()
            requested = vehicle.requested_s.get(msg_id)
            if requested is None:
                continue
            since = max(requested, vehicle.rate_checked_s.get(msg_id, requested))
            if now_s - since < window_s or not times:
                continue
            handle = vehicle.handles.get(msg_id)
            if handle is not None and not handle.done:
                continue
            measured_hz = len(times) / window_s
            if measured_hz >= self.low_rate_fraction * rate_hz:
                continue
            vehicle.rate_checked_s[msg_id] = now_s
            self.counters["rate_rerequests"] += 1
            self._events.append({"t_s": now_s, "event": "stream_rate_low", "system_id": vehicle.system_id,
                                 "msg_id": msg_id, "measured_hz": measured_hz, "requested_hz": rate_hz})
            out.append(msg_id)
        return out

    def take_outbox(self) -> list[tuple[int, bytes]]:
        """Pending ``(system_id, REQUEST_DATA_STREAM datagram)`` pairs; empties the outbox."""
        out, self._outbox = self._outbox, []
        return out

    def method(self, system_id: int) -> StreamMethod:
        """How the vehicle's streams are being requested."""
        return self.vehicles[system_id].method

    # ----------------------------------------------------------------- internals
    def _cancel_all(self, vehicle: VehicleStreams, now_s: float, keep: CommandHandle | None = None) -> None:
        """Cancel the vehicle's interval commands, queued ones first (so none is sent)."""
        handles = sorted(vehicle.handles.values(), key=lambda h: h.state is not CommandState.QUEUED)
        for handle in handles:
            if handle is not keep:
                self._tracker.cancel(handle, now_s)
        vehicle.handles.clear()

    def _restart(self, vehicle: VehicleStreams, reason: str, now_s: float) -> None:
        self.counters[reason] += 1
        self._cancel_all(vehicle, now_s)
        vehicle.requested_s.clear()
        vehicle.last_arrival_s.clear()
        vehicle.arrivals.clear()
        vehicle.rate_checked_s.clear()
        vehicle.method, vehicle.fallback_reason = StreamMethod.MESSAGE_INTERVAL, ""  # firmware may have changed
        vehicle.needs_request = True

    def _stale(self, vehicle: VehicleStreams, now_s: float) -> list[int]:
        """The configured messages for which :meth:`_is_stale` holds, in ``rates_hz`` order; the
        same tests, cheapest first (a message that arrived recently is not stale)."""
        arrivals, requested_s, handles = vehicle.last_arrival_s, vehicle.requested_s, vehicle.handles
        stale_periods, min_stale_s, rerequest_s = self.stale_periods, self.min_stale_s, self.rerequest_interval_s
        out: list[int] = []
        for msg_id, rate_hz in self.rates_hz.items():
            last = arrivals.get(msg_id)
            if last is not None and now_s - last <= max(stale_periods / rate_hz, min_stale_s):
                continue
            requested = requested_s.get(msg_id)
            if requested is None or now_s - requested < rerequest_s:
                continue
            handle = handles.get(msg_id)
            if handle is not None and not handle.done:
                continue
            out.append(msg_id)
        return out

    def _is_stale(self, vehicle: VehicleStreams, msg_id: int, now_s: float) -> bool:
        handle = vehicle.handles.get(msg_id)
        if handle is not None and not handle.done:
            return False
        requested = vehicle.requested_s.get(msg_id)
        if requested is None or now_s - requested < self.rerequest_interval_s:
            return False
        limit_s = max(self.stale_periods / self.rates_hz[msg_id], self.min_stale_s)
        last = vehicle.last_arrival_s.get(msg_id)
        return last is None or now_s - last > limit_s

    def _request(self, vehicle: VehicleStreams, msg_ids: list[int], now_s: float) -> None:
        for msg_id in msg_ids:
            vehicle.requested_s[msg_id] = now_s
        fallen_back = vehicle.method is StreamMethod.DATA_STREAM
        if fallen_back:
            self._request_data_streams(vehicle, msg_ids)
            if vehicle.fallback_reason != "timeout":
                return
            # The interval commands went unanswered (a lossy link, not a refusal), and some stacks
            # (PX4) ignore REQUEST_DATA_STREAM: keep offering both while streams stay missing.
        for msg_id in msg_ids:
            old = vehicle.handles.get(msg_id)
            if old is not None and not old.done:
                continue
            vehicle.handles[msg_id] = self._tracker.submit(
                vehicle.system_id, MAV_CMD_SET_MESSAGE_INTERVAL,
                set_message_interval_params(msg_id, self.rates_hz[msg_id]), now_s,
                timeout_s=self.command_timeout_s, retries=self.command_retries,
                on_done=functools.partial(self._on_interval_done, vehicle),
            )

    def _on_interval_done(self, vehicle: VehicleStreams, handle: CommandHandle) -> None:
        if handle.state is CommandState.CANCELLED:
            return
        if handle.state is CommandState.ACCEPTED and vehicle.fallback_reason == "timeout":
            vehicle.method, vehicle.fallback_reason = StreamMethod.MESSAGE_INTERVAL, ""
            self.counters["interval_recovered"] += 1
            return
        if vehicle.method is StreamMethod.DATA_STREAM:
            return
        unsupported = handle.state is CommandState.FAILED and handle.result is MavResult.UNSUPPORTED
        if not (unsupported or handle.state is CommandState.TIMED_OUT):
            if handle.state is CommandState.FAILED:
                self.counters["interval_rejected"] += 1
            return
        self.counters["fallbacks"] += 1
        vehicle.method = StreamMethod.DATA_STREAM
        vehicle.fallback_reason = "unsupported" if unsupported else "timeout"
        now_s = handle.completed_s if handle.completed_s is not None else handle.submitted_s
        self._cancel_all(vehicle, now_s, keep=handle)
        msg_ids = list(self.rates_hz)
        for msg_id in msg_ids:
            vehicle.requested_s[msg_id] = now_s
        self._request_data_streams(vehicle, msg_ids)

    def _request_data_streams(self, vehicle: VehicleStreams, msg_ids: list[int]) -> None:
        rates: dict[int, float] = {}
        for msg_id in msg_ids:
            stream = self.data_streams.get(msg_id)
            if stream is None:
                self.counters["no_data_stream_for_message"] += 1
                continue
            rates[stream] = max(rates.get(stream, 0.0), self.rates_hz[msg_id])
        for stream, rate_hz in sorted(rates.items()):
            self._outbox.append((vehicle.system_id, self._codec.encode_request_data_stream(
                vehicle.system_id, stream, max(1.0, rate_hz)
            )))
            self.counters["data_stream_requests"] += 1
