"""Commands that need an acknowledgement, as a pure state machine handed ``now_s``.

``CommandTracker.submit`` queues a COMMAND_LONG and puts its bytes in the outbox; later
COMMAND_ACKs (``handle_ack``) and ``poll(now_s)`` resolve it. Nothing blocks: the control tick
never waits for an ack. Per COMMAND_ACK result (SPEC §7):

- 0 ACCEPTED: done;
- 1 TEMPORARILY_REJECTED: resent after a short back-off while retries last, then failed;
- 2 DENIED, 3 UNSUPPORTED, 4 FAILED, 6 CANCELLED: failed with ``CommandError``;
- 5 IN_PROGRESS: keep waiting (no resend) until ``in_progress_timeout_s`` after the last progress;
- no ack within ``timeout_s``: resent with ``confirmation`` incremented, up to ``retries`` times,
  then ``CommandTimeout``.

The one retry policy of the ground station: this tracker is the only place a command is sent
again. Each submitted command goes on the wire at most ``1 + retries`` times (the station passes
``link.command_retries``), always the same COMMAND_LONG with ``confirmation`` 0, 1, 2, ... as
MAVLink asks, and then it is definitively done: accepted, failed or timed out. What a definitive
failure means (abort a launch, land, fault the vehicle) is the mission machine's decision
(``gcs.mission.vehicle``); it never resends a failed command itself.

Only one command per (vehicle, component, command id) is in flight at a time, because
COMMAND_ACK does not say which of two identical commands it answers; later ones wait queued.
The alternative mode path sends the SET_MODE message (no ack) and confirms it from the
vehicle's HEARTBEAT.custom_mode.
"""

from __future__ import annotations

import enum
import logging
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.common.errors import CommandError, CommandTimeout
from gcs.mavlink.autopilots import MAV_AUTOPILOT_INVALID, MAV_CMD_DO_SET_MODE
from gcs.mavlink.codec import MAV_COMP_ID_AUTOPILOT1, MavlinkCodec
from gcs.mavlink.messages import CommandAck, Heartbeat, MavResult, Message
from gcs.mavlink.profiles import AutopilotProfile

log = logging.getLogger(__name__)

TEMPORARILY_REJECTED_BACKOFF_S = 0.5
SET_MODE_MESSAGE_ID = mavlink2.MAVLINK_MSG_ID_SET_MODE


def command_name(command_id: int) -> str:
    """``MAV_CMD_*`` name of a command id, or ``MAV_CMD(<id>)``."""
    entry = mavlink2.enums.get("MAV_CMD", {}).get(command_id)
    return entry.name if entry is not None else f"MAV_CMD({command_id})"


class CommandState(enum.Enum):
    """Life of a command: QUEUED -> PENDING [-> IN_PROGRESS] -> ACCEPTED | FAILED | TIMED_OUT."""

    QUEUED = "queued"
    PENDING = "pending"
    IN_PROGRESS = "in_progress"
    ACCEPTED = "accepted"
    FAILED = "failed"
    TIMED_OUT = "timed_out"
    CANCELLED = "cancelled"


_FINAL = {CommandState.ACCEPTED, CommandState.FAILED, CommandState.TIMED_OUT, CommandState.CANCELLED}


@dataclass(eq=False)
class CommandHandle:
    """One submitted command; poll ``state`` / ``done`` or pass ``on_done``.

    ``attempts``: sends so far. ``result``: the last COMMAND_ACK result (None before one, and
    for the SET_MODE message path). ``error``: the ``CommandError`` of a failed command.
    """

    system_id: int
    command_id: int
    params: tuple[float, ...]
    target_component: int
    timeout_s: float
    retries: int
    in_progress_timeout_s: float
    submitted_s: float
    on_done: Callable[[CommandHandle], None] | None = None
    custom_mode: int | None = None
    """Set for the SET_MODE message path: the HEARTBEAT.custom_mode that confirms it."""
    base_mode: int = 1
    state: CommandState = CommandState.QUEUED
    attempts: int = 0
    deadline_s: float = float("inf")
    result: MavResult | None = None
    progress_pct: int | None = None
    error: CommandError | None = None
    completed_s: float | None = None
    history: list[tuple[float, str]] = field(default_factory=list)

    @property
    def name(self) -> str:
        """Readable command name (``MAV_CMD_*`` or ``SET_MODE``)."""
        return "SET_MODE" if self.custom_mode is not None else command_name(self.command_id)

    @property
    def done(self) -> bool:
        """True once accepted, failed, timed out or cancelled."""
        return self.state in _FINAL

    @property
    def accepted(self) -> bool:
        return self.state is CommandState.ACCEPTED

    def raise_for_error(self) -> None:
        """Raise the recorded ``CommandError`` / ``CommandTimeout``, if any."""
        if self.error is not None:
            raise self.error


class CommandTracker:
    """Pending commands with deadlines for a whole fleet. Outgoing bytes go to :meth:`take_outbox`."""

    def __init__(self, codec: MavlinkCodec) -> None:
        self._codec = codec
        self._active: dict[tuple[int, int, int], CommandHandle] = {}
        self._queued: dict[tuple[int, int, int], deque[CommandHandle]] = {}
        self._outbox: list[tuple[int, bytes]] = []
        self.counters: Counter[str] = Counter()

    # ----------------------------------------------------------------- submit
    def submit(
        self, system_id: int, command_id: int, params: Sequence[float], now_s: float,
        timeout_s: float = 1.0, retries: int = 3, target_component: int = MAV_COMP_ID_AUTOPILOT1,
        on_done: Callable[[CommandHandle], None] | None = None, in_progress_timeout_s: float = 10.0,
    ) -> CommandHandle:
        """Queue a COMMAND_LONG; sent at once unless the same command is already in flight."""
        if timeout_s <= 0 or retries < 0 or len(params) > 7:
            raise ValueError(f"bad command request timeout_s={timeout_s} retries={retries} params={params}")
        handle = CommandHandle(
            system_id, command_id, tuple(float(p) for p in params), target_component, timeout_s,
            retries, in_progress_timeout_s, now_s, on_done,
        )
        self._enqueue(handle, now_s)
        return handle

    def submit_set_mode_message(
        self, system_id: int, custom_mode: int, now_s: float, timeout_s: float = 1.0,
        retries: int = 3, base_mode: int = 1,
        on_done: Callable[[CommandHandle], None] | None = None,
    ) -> CommandHandle:
        """Send the SET_MODE message; accepted when a HEARTBEAT reports ``custom_mode``."""
        handle = CommandHandle(
            system_id, SET_MODE_MESSAGE_ID, (), MAV_COMP_ID_AUTOPILOT1, timeout_s, retries,
            timeout_s, now_s, on_done, custom_mode=custom_mode, base_mode=base_mode,
        )
        self._enqueue(handle, now_s)
        return handle

    def submit_set_mode(
        self, system_id: int, profile: AutopilotProfile, mode: str, now_s: float,
        use_set_mode_message: bool = False, timeout_s: float = 1.0, retries: int = 3,
        on_done: Callable[[CommandHandle], None] | None = None,
    ) -> CommandHandle:
        """Switch mode by name: MAV_CMD_DO_SET_MODE (default) or the SET_MODE message."""
        if use_set_mode_message:
            return self.submit_set_mode_message(
                system_id, profile.mode_number(mode), now_s, timeout_s, retries, on_done=on_done
            )
        return self.submit(system_id, MAV_CMD_DO_SET_MODE, profile.set_mode_params(mode), now_s,
                           timeout_s, retries, on_done=on_done)

    def _key(self, handle: CommandHandle) -> tuple[int, int, int]:
        if handle.custom_mode is not None:
            return (handle.system_id, -1, SET_MODE_MESSAGE_ID)
        return (handle.system_id, handle.target_component, handle.command_id)

    def _enqueue(self, handle: CommandHandle, now_s: float) -> None:
        key = self._key(handle)
        if key in self._active:
            self._queued.setdefault(key, deque()).append(handle)
            handle.history.append((now_s, "queued"))
            return
        self._active[key] = handle
        self._send(handle, now_s)

    def _send(self, handle: CommandHandle, now_s: float) -> None:
        if handle.custom_mode is not None:
            data = self._codec.encode_set_mode(handle.system_id, handle.custom_mode, handle.base_mode)
        else:
            data = self._codec.encode_command_long(
                handle.system_id, handle.command_id, handle.params,
                confirmation=handle.attempts, target_component=handle.target_component,
            )
        handle.attempts += 1
        handle.state = CommandState.PENDING
        handle.deadline_s = now_s + handle.timeout_s
        handle.history.append((now_s, f"sent #{handle.attempts}"))
        self._outbox.append((handle.system_id, data))
        self.counters["sent"] += 1

    # ----------------------------------------------------------------- inputs
    def handle_message(self, message: Message, now_s: float) -> CommandHandle | None:
        """Dispatch COMMAND_ACK and HEARTBEAT; other messages are ignored."""
        if isinstance(message, CommandAck):
            return self.handle_ack(message, now_s)
        if isinstance(message, Heartbeat):
            return self.handle_heartbeat(message, now_s)
        return None

    def handle_ack(self, ack: CommandAck, now_s: float) -> CommandHandle | None:
        """Apply a COMMAND_ACK; returns the handle it answered, or None."""
        if ack.target_system not in (0, self._codec.src_system):
            self.counters["ack_for_other_gcs"] += 1
            return None
        handle = self._active.get((ack.system_id, ack.component_id, ack.command))
        if handle is None:
            handle = self._active.get((ack.system_id, 0, ack.command))
        if handle is None:
            self.counters["unmatched_acks"] += 1
            return None
        result = MavResult(ack.result) if ack.result in MavResult._value2member_map_ else None
        handle.result = result
        handle.history.append((now_s, f"ack {result.name if result else ack.result}"))
        if result is MavResult.ACCEPTED:
            self._finish(handle, CommandState.ACCEPTED, None, now_s)
        elif result is MavResult.IN_PROGRESS:
            handle.state = CommandState.IN_PROGRESS
            handle.progress_pct = ack.progress if ack.progress <= 100 else None
            handle.deadline_s = now_s + handle.in_progress_timeout_s
        elif result is MavResult.TEMPORARILY_REJECTED:
            if handle.attempts > handle.retries:
                self._fail(handle, f"temporarily rejected after {handle.attempts} attempts", now_s)
            else:
                handle.state = CommandState.PENDING
                handle.deadline_s = now_s + min(handle.timeout_s, TEMPORARILY_REJECTED_BACKOFF_S)
        else:
            reason = result.name.lower() if result is not None else f"result {ack.result}"
            self._fail(handle, reason, now_s)
        return handle

    def handle_heartbeat(self, heartbeat: Heartbeat, now_s: float) -> CommandHandle | None:
        """Confirm a pending SET_MODE message from the vehicle's reported mode."""
        handle = self._active.get((heartbeat.system_id, -1, SET_MODE_MESSAGE_ID))
        if handle is None or heartbeat.autopilot == MAV_AUTOPILOT_INVALID:
            return None
        if heartbeat.custom_mode == handle.custom_mode:
            self._finish(handle, CommandState.ACCEPTED, None, now_s)
            return handle
        return None

    def poll(self, now_s: float) -> list[CommandHandle]:
        """Resend or give up on commands past their deadline; returns the ones completed now."""
        completed: list[CommandHandle] = []
        for handle in [h for h in self._active.values() if now_s >= h.deadline_s]:
            if handle.state is CommandState.IN_PROGRESS:
                self._fail(handle, f"no final result {handle.in_progress_timeout_s:g} s after IN_PROGRESS", now_s, timeout=True)
            elif handle.attempts <= handle.retries:
                self._send(handle, now_s)
                self.counters["retries"] += 1
                continue
            elif handle.result is MavResult.TEMPORARILY_REJECTED:
                self._fail(handle, f"temporarily rejected after {handle.attempts} attempts", now_s)
            else:
                what = "heartbeat never showed the mode" if handle.custom_mode is not None else "no COMMAND_ACK"
                self._fail(handle, f"{what} after {handle.attempts} attempts", now_s, timeout=True)
            completed.append(handle)
        return completed

    def cancel(self, handle: CommandHandle, now_s: float) -> None:
        """Stop tracking a command (no message is sent); its state becomes CANCELLED."""
        if handle.done:
            return
        key = self._key(handle)
        queue = self._queued.get(key)
        if queue is not None and handle in queue:
            queue.remove(handle)
            handle.state, handle.completed_s = CommandState.CANCELLED, now_s
            return
        self._finish(handle, CommandState.CANCELLED, None, now_s)

    def cancel_vehicle(self, system_id: int, now_s: float) -> None:
        """Cancel every active and queued command of a vehicle (e.g. it was removed)."""
        for key in [k for k in self._queued if k[0] == system_id]:
            for handle in self._queued.pop(key):
                handle.state, handle.completed_s = CommandState.CANCELLED, now_s
        for handle in [h for k, h in self._active.items() if k[0] == system_id]:
            self._finish(handle, CommandState.CANCELLED, None, now_s)

    # ----------------------------------------------------------------- outputs
    def take_outbox(self) -> list[tuple[int, bytes]]:
        """Pending ``(system_id, datagram)`` pairs to send; empties the outbox."""
        out, self._outbox = self._outbox, []
        return out

    def active(self, system_id: int | None = None) -> list[CommandHandle]:
        """Commands in flight (not queued), optionally for one vehicle."""
        return [h for h in self._active.values() if system_id is None or h.system_id == system_id]

    # ----------------------------------------------------------------- internals
    def _fail(self, handle: CommandHandle, reason: str, now_s: float, timeout: bool = False) -> None:
        error_type = CommandTimeout if timeout else CommandError
        self._finish(handle, CommandState.TIMED_OUT if timeout else CommandState.FAILED,
                     error_type(handle.system_id, handle.name, reason), now_s)

    def _finish(self, handle: CommandHandle, state: CommandState, error: CommandError | None, now_s: float) -> None:
        key = self._key(handle)
        if self._active.get(key) is handle:
            del self._active[key]
        handle.state, handle.error, handle.completed_s = state, error, now_s
        handle.deadline_s = float("inf")
        handle.history.append((now_s, state.value))
        self.counters[state.value] += 1
        if handle.on_done is not None:
            try:
                handle.on_done(handle)
            except Exception:  # noqa: BLE001 - a failing callback must not stop the link
                log.exception("on_done callback of %s for vehicle %d failed", handle.name, handle.system_id)
        queue = self._queued.get(key)
        if queue and key not in self._active:
            nxt = queue.popleft()
            if not queue:
                del self._queued[key]
            self._active[key] = nxt
            self._send(nxt, now_s)
