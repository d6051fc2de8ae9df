"""CommandTracker in virtual time: acks, retries, timeouts, denials, in-progress, SET_MODE path."""

from __future__ import annotations

import logging

import pytest
from mav_helpers import VehicleEncoder, parse

from gcs.common.errors import CommandError, CommandTimeout
from gcs.mavlink.codec import MavlinkCodec
from gcs.mavlink.commands import CommandHandle, CommandState, CommandTracker
from gcs.mavlink.messages import CommandAck, Heartbeat, MavResult
from gcs.mavlink.profiles import ARDUCOPTER_PROFILE, PX4_PROFILE

ARM = 400
TAKEOFF = 22


def setup() -> tuple[CommandTracker, VehicleEncoder, MavlinkCodec]:
    codec = MavlinkCodec()
    return CommandTracker(codec), VehicleEncoder(2), codec


def ack(vehicle: VehicleEncoder, command: int, result: int, progress: int = 0, target: int = 255) -> CommandAck:
    msg = MavlinkCodec().decode(vehicle.ack(command, result, target_system=target, progress=progress))[0]
    assert isinstance(msg, CommandAck)
    return msg


def sent(tracker: CommandTracker) -> list[object]:
    return [parse(data) for _, data in tracker.take_outbox()]


def test_accepted_first_try() -> None:
    tracker, vehicle, _ = setup()
    done: list[CommandHandle] = []
    handle = tracker.submit(2, ARM, ARDUCOPTER_PROFILE.arm_params(True), now_s=10.0, on_done=done.append)
    (out,) = sent(tracker)
    assert (out.command, out.param1, out.confirmation, out.target_system) == (ARM, 1.0, 0, 2)
    assert handle.state is CommandState.PENDING
    assert tracker.handle_ack(ack(vehicle, ARM, 0), now_s=10.2) is handle
    assert handle.accepted and handle.done and handle.result is MavResult.ACCEPTED
    assert done == [handle] and handle.completed_s == 10.2
    handle.raise_for_error()  # no error recorded


def test_timeout_retries_with_confirmation_then_command_timeout() -> None:
    tracker, _, _ = setup()
    handle = tracker.submit(2, TAKEOFF, ARDUCOPTER_PROFILE.takeoff_params(2.0), now_s=0.0, timeout_s=1.0, retries=3)
    confirmations = [m.confirmation for m in sent(tracker)]
    for t in (0.5, 1.0, 2.0, 3.0):
        assert tracker.poll(t) == []
        confirmations += [m.confirmation for m in sent(tracker)]
    assert confirmations == [0, 1, 2, 3] and handle.attempts == 4
    assert tracker.poll(3.9) == []
    assert tracker.poll(4.0) == [handle]
    assert handle.state is CommandState.TIMED_OUT
    assert isinstance(handle.error, CommandTimeout)
    with pytest.raises(CommandTimeout, match=r"vehicle 2: MAV_CMD_NAV_TAKEOFF: no COMMAND_ACK after 4 attempts"):
        handle.raise_for_error()


def test_ack_after_a_retry_completes() -> None:
    tracker, vehicle, _ = setup()
    handle = tracker.submit(2, ARM, ARDUCOPTER_PROFILE.arm_params(True), now_s=0.0)
    tracker.poll(1.0)
    assert len(tracker.take_outbox()) == 2
    tracker.handle_ack(ack(vehicle, ARM, 0), now_s=1.1)
    assert handle.accepted and handle.attempts == 2
    assert tracker.poll(5.0) == [] and tracker.take_outbox() == []


@pytest.mark.parametrize(("result", "reason"), [(2, "denied"), (3, "unsupported"), (4, "failed")])
def test_refusals_fail_with_command_error(result: int, reason: str) -> None:
    tracker, vehicle, _ = setup()
    handle = tracker.submit(2, ARM, ARDUCOPTER_PROFILE.arm_params(True), now_s=0.0)
    tracker.handle_ack(ack(vehicle, ARM, result), now_s=0.1)
    assert handle.state is CommandState.FAILED and handle.result == MavResult(result)
    with pytest.raises(CommandError, match=rf"vehicle 2: MAV_CMD_COMPONENT_ARM_DISARM: {reason}") as info:
        handle.raise_for_error()
    assert not isinstance(info.value, CommandTimeout)
    assert (info.value.system_id, info.value.command) == (2, "MAV_CMD_COMPONENT_ARM_DISARM")


def test_temporarily_rejected_is_retried_then_fails() -> None:
    tracker, vehicle, _ = setup()
    handle = tracker.submit(2, ARM, ARDUCOPTER_PROFILE.arm_params(True), now_s=0.0, retries=1)
    tracker.take_outbox()
    tracker.handle_ack(ack(vehicle, ARM, 1), now_s=0.1)
    assert handle.state is CommandState.PENDING and not handle.done
    tracker.poll(0.6)  # back-off 0.5 s, then resend
    assert [m.confirmation for m in sent(tracker)] == [1]
    tracker.handle_ack(ack(vehicle, ARM, 1), now_s=0.7)
    assert handle.state is CommandState.FAILED
    with pytest.raises(CommandError, match="temporarily rejected after 2 attempts"):
        handle.raise_for_error()


def test_in_progress_extends_deadline_without_resend() -> None:
    tracker, vehicle, _ = setup()
    handle = tracker.submit(2, TAKEOFF, (0, 0, 0, 0, 0, 0, 2.0), now_s=0.0, timeout_s=1.0, in_progress_timeout_s=5.0)
    tracker.take_outbox()
    tracker.handle_ack(ack(vehicle, TAKEOFF, 5, progress=30), now_s=0.5)
    assert handle.state is CommandState.IN_PROGRESS and handle.progress_pct == 30
    assert tracker.poll(4.0) == [] and tracker.take_outbox() == []
    tracker.handle_ack(ack(vehicle, TAKEOFF, 5, progress=80), now_s=4.0)
    assert tracker.poll(8.9) == []
    tracker.handle_ack(ack(vehicle, TAKEOFF, 0), now_s=8.95)
    assert handle.accepted and handle.attempts == 1


def test_in_progress_without_final_result_times_out() -> None:
    tracker, vehicle, _ = setup()
    handle = tracker.submit(2, TAKEOFF, (), now_s=0.0, in_progress_timeout_s=3.0)
    tracker.handle_ack(ack(vehicle, TAKEOFF, 5), now_s=0.2)
    assert tracker.poll(3.2) == [handle] and isinstance(handle.error, CommandTimeout)
    assert "IN_PROGRESS" in str(handle.error)


def test_same_command_is_serialised_and_acks_of_others_ignored() -> None:
    tracker, vehicle, _ = setup()
    first = tracker.submit(2, 511, (33, 1e5), now_s=0.0)
    second = tracker.submit(2, 511, (147, 5e5), now_s=0.0)
    other_vehicle = tracker.submit(3, 511, (33, 1e5), now_s=0.0)
    assert [m.param1 for m in sent(tracker)] == [33.0, 33.0]
    assert second.state is CommandState.QUEUED
    assert tracker.handle_ack(ack(vehicle, 511, 0, target=200), now_s=0.1) is None  # another GCS's
    assert tracker.handle_ack(ack(VehicleEncoder(9), 511, 0), now_s=0.1) is None  # unknown vehicle
    tracker.handle_ack(ack(vehicle, 511, 0), now_s=0.2)
    assert first.accepted and second.state is CommandState.PENDING and not other_vehicle.done
    assert [m.param1 for m in sent(tracker)] == [147.0]
    assert tracker.counters["ack_for_other_gcs"] == 1 and tracker.counters["unmatched_acks"] == 1


def test_set_mode_message_confirmed_by_heartbeat() -> None:
    tracker, vehicle, codec = setup()
    handle = tracker.submit_set_mode_message(2, 4, now_s=0.0)
    (out,) = sent(tracker)
    assert (out.get_type(), out.custom_mode) == ("SET_MODE", 4)
    hb_stabilize = codec.decode(vehicle.heartbeat(custom_mode=0))[0]
    hb_guided = codec.decode(vehicle.heartbeat(custom_mode=4))[0]
    assert isinstance(hb_guided, Heartbeat)
    assert tracker.handle_message(hb_stabilize, 0.3) is None and not handle.done
    tracker.poll(1.0)
    assert len(tracker.take_outbox()) == 1  # resent
    assert tracker.handle_message(hb_guided, 1.2) is handle and handle.accepted and handle.result is None


def test_set_mode_message_times_out() -> None:
    tracker, _, _ = setup()
    handle = tracker.submit_set_mode_message(2, 4, now_s=0.0, retries=0)
    assert tracker.poll(1.0) == [handle]
    with pytest.raises(CommandTimeout, match="SET_MODE: heartbeat never showed the mode"):
        handle.raise_for_error()


def test_cancel_and_failing_callback(caplog: pytest.LogCaptureFixture) -> None:
    tracker, vehicle, _ = setup()

    def boom(_: CommandHandle) -> None:
        raise RuntimeError("callback bug")

    handle = tracker.submit(2, ARM, ARDUCOPTER_PROFILE.arm_params(True), now_s=0.0, on_done=boom)
    queued = tracker.submit(2, ARM, ARDUCOPTER_PROFILE.arm_params(False), now_s=0.0)
    tracker.cancel(queued, 0.1)
    with caplog.at_level(logging.ERROR):
        tracker.handle_ack(ack(vehicle, ARM, 0), now_s=0.2)
    assert handle.accepted and queued.state is CommandState.CANCELLED
    assert "callback" in caplog.text
    late = tracker.submit(2, TAKEOFF, (), now_s=1.0)
    tracker.cancel_vehicle(2, 1.5)
    assert late.state is CommandState.CANCELLED and tracker.active() == []


def test_bad_submit_arguments() -> None:
    tracker, _, _ = setup()
    with pytest.raises(ValueError, match="timeout_s"):
        tracker.submit(2, ARM, (), now_s=0.0, timeout_s=0.0)


def test_submit_set_mode_both_paths() -> None:
    tracker, _, _ = setup()
    tracker.submit_set_mode(2, PX4_PROFILE, "OFFBOARD", now_s=0.0)
    tracker.submit_set_mode(3, PX4_PROFILE, "OFFBOARD", now_s=0.0, use_set_mode_message=True)
    cmd, msg = sent(tracker)
    assert (cmd.command, cmd.param1, cmd.param2, cmd.param3) == (176, 1.0, 6.0, 0.0)
    assert (msg.get_type(), msg.custom_mode, msg.target_system) == ("SET_MODE", 6 << 16, 3)
