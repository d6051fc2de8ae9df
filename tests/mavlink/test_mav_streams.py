"""StreamManager in virtual time: SET_MESSAGE_INTERVAL, fallback, re-requests."""

from __future__ import annotations

from mav_helpers import VehicleEncoder, parse

from gcs.mavlink.codec import MavlinkCodec
from gcs.mavlink.commands import CommandTracker
from gcs.mavlink.streams import StreamManager, StreamMethod, is_reboot

RATES = {33: 10.0, 147: 2.0}


class Rig:
    """Ground side (codec, tracker, stream manager) and one pymavlink-encoded vehicle."""

    def __init__(self, rates: dict[int, float] = RATES) -> None:
        self.codec = MavlinkCodec()
        self.tracker = CommandTracker(self.codec)
        self.streams = StreamManager(self.codec, self.tracker, rates_hz=rates, command_retries=1)
        self.vehicle = VehicleEncoder(4)

    def feed(self, data: bytes, now_s: float) -> None:
        for msg in self.codec.decode(data):
            self.tracker.handle_message(msg, now_s)
            self.streams.handle_message(msg, now_s)

    def step(self, now_s: float) -> list[object]:
        """poll both state machines; return what the ground sent, parsed by pymavlink."""
        self.tracker.poll(now_s)
        self.streams.poll(now_s)
        out = self.tracker.take_outbox() + self.streams.take_outbox()
        return [parse(data) for _, data in out]


def intervals(msgs: list[object]) -> list[float]:
    return [m.param1 for m in msgs if m.get_type() == "COMMAND_LONG" and m.command == 511]  # type: ignore[attr-defined]


def test_nothing_requested_before_a_heartbeat() -> None:
    rig = Rig()
    assert rig.step(0.0) == []


def test_requests_each_message_once_acked() -> None:
    rig = Rig()
    rig.feed(rig.vehicle.heartbeat(), 0.0)
    out = rig.step(0.0)
    assert intervals(out) == [33.0] and out[0].param2 == 100000.0  # type: ignore[attr-defined]
    rig.feed(rig.vehicle.ack(511, 0), 0.1)
    out = rig.step(0.1)
    assert intervals(out) == [147.0] and out[0].param2 == 500000.0  # type: ignore[attr-defined]
    rig.feed(rig.vehicle.ack(511, 0), 0.2)
    for k in range(30):  # streams arrive: nothing more is requested
        t = 0.3 + 0.1 * k
        rig.feed(rig.vehicle.global_position(1000 + 100 * k, 47.0, 8.0) + rig.vehicle.battery([4000] * 3), t)
        if k % 10 == 0:
            rig.feed(rig.vehicle.heartbeat(), t)
        assert rig.step(t) == []
    assert rig.streams.method(4) is StreamMethod.MESSAGE_INTERVAL


def test_unsupported_falls_back_to_request_data_stream() -> None:
    rig = Rig()
    rig.feed(rig.vehicle.heartbeat(), 0.0)
    rig.step(0.0)
    rig.feed(rig.vehicle.ack(511, 3), 0.1)
    out = rig.step(0.1)
    assert rig.streams.method(4) is StreamMethod.DATA_STREAM
    assert sorted((m.req_stream_id, m.req_message_rate) for m in out) == [(6, 10), (12, 2)]  # type: ignore[attr-defined]
    assert intervals(out) == []  # the queued interval request was cancelled, not sent


def test_no_ack_after_retries_falls_back() -> None:
    rig = Rig()
    rig.feed(rig.vehicle.heartbeat(), 0.0)
    sent = rig.step(0.0)
    rig.feed(rig.vehicle.heartbeat(), 1.0)
    sent += rig.step(1.0)
    assert intervals(sent) == [33.0, 33.0]
    rig.feed(rig.vehicle.heartbeat(), 2.0)
    out = rig.step(2.0)
    assert rig.streams.method(4) is StreamMethod.DATA_STREAM
    assert {m.get_type() for m in out} == {"REQUEST_DATA_STREAM"}


def test_missing_stream_is_rerequested() -> None:
    rig = Rig({33: 10.0})
    rig.feed(rig.vehicle.heartbeat(), 0.0)
    rig.step(0.0)
    rig.feed(rig.vehicle.ack(511, 0), 0.1)
    assert rig.step(0.1) == []
    out: list[object] = []
    for t in (1.0, 2.0, 3.0, 4.0, 5.0, 5.5):
        rig.feed(rig.vehicle.heartbeat(), t)
        out += rig.step(t)
    assert intervals(out) == [33.0]  # re-requested once after rerequest_interval_s = 5 s
    assert rig.streams.counters["stale_rerequests"] == 1


def test_reboot_and_heartbeat_return_rerequest() -> None:
    rig = Rig({33: 10.0})
    rig.feed(rig.vehicle.heartbeat(), 0.0)
    rig.step(0.0)
    rig.feed(rig.vehicle.ack(511, 0), 0.1)
    rig.feed(rig.vehicle.global_position(50_000, 47.0, 8.0), 0.2)
    assert rig.step(0.2) == []
    rig.feed(rig.vehicle.global_position(300, 47.0, 8.0), 0.3)  # vehicle time went backwards
    assert intervals(rig.step(0.3)) == [33.0]
    rig.feed(rig.vehicle.ack(511, 0), 0.4)
    assert rig.streams.vehicles[4].reboots == 1
    assert rig.step(2.0) == [] and rig.step(5.0) == []  # lost: no requests while silent
    rig.feed(rig.vehicle.heartbeat(), 9.0)
    assert intervals(rig.step(9.0)) == [33.0]
    assert rig.streams.counters["heartbeat_returned"] == 1 and rig.streams.counters["reboot"] == 1


def test_is_reboot_tolerates_reordering() -> None:
    assert not is_reboot(None, 0)
    assert not is_reboot(10_000, 9_500)
    assert is_reboot(10_000, 100)


def test_timeout_fallback_keeps_offering_intervals_and_recovers() -> None:
    rig = Rig({33: 10.0})
    for t in (0.0, 1.0, 2.0):
        rig.feed(rig.vehicle.heartbeat(), t)
        rig.step(t)
    assert rig.streams.method(4) is StreamMethod.DATA_STREAM
    out: list[object] = []
    for t in (3.0, 5.0, 7.0):
        rig.feed(rig.vehicle.heartbeat(), t)
        out += rig.step(t)
    types = sorted(m.get_type() for m in out)
    assert types == ["COMMAND_LONG", "REQUEST_DATA_STREAM"]  # both offered once the stream is stale
    rig.feed(rig.vehicle.ack(511, 0), 7.1)
    assert rig.streams.method(4) is StreamMethod.MESSAGE_INTERVAL
    assert rig.streams.counters["interval_recovered"] == 1
