"""The stranger gate (``gcs.station.intake.SourceGate``) lets an unbound vehicle's heartbeats through
however much else it streams, and still bounds what a stranger may have decoded."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.mavlink.codec import MavlinkCodec
from gcs.station.binding import BindRule, SlotBinder
from gcs.station.intake import (
    HEARTBEAT_BURST,
    HEARTBEAT_RATE_PER_S,
    STRANGER_BURST,
    STRANGER_RATE_PER_S,
    SourceGate,
    is_lone_heartbeat,
)

SOURCE = ("127.0.0.1", 14555)


def _frames(system_id: int = 1) -> tuple[bytes, bytes]:
    """(HEARTBEAT, GLOBAL_POSITION_INT) datagrams from ``system_id``."""
    mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=1)
    heartbeat = bytes(mav.heartbeat_encode(2, 12, 0x81, 0, 3, 3).pack(mav))
    position = bytes(mav.global_position_int_encode(1000, 473977000, 85455000, 500000, 1000, 10, 0, 0, 0).pack(mav))
    return heartbeat, position


def test_a_lone_heartbeat_is_exactly_one_heartbeat_frame() -> None:
    heartbeat, position = _frames()
    assert is_lone_heartbeat(heartbeat)
    assert not is_lone_heartbeat(position)
    assert not is_lone_heartbeat(heartbeat + position)  # a second frame rides along: not lone
    assert not is_lone_heartbeat(heartbeat[:-1])
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    status = bytes(mav.statustext_encode(6, b"hi").pack(mav))
    assert not is_lone_heartbeat(heartbeat + status)
    assert is_lone_heartbeat(bytes([0xFE, 9, 0, 1, 1, 0]) + bytes(11))  # MAVLink 1: id in byte 5
    assert not is_lone_heartbeat(bytes([0xFE, 28, 0, 1, 1, 33]) + bytes(30))
    assert not is_lone_heartbeat(b"\x00garbage")


def test_a_chatty_unbound_vehicle_gets_every_heartbeat_decoded_and_earns_its_slot() -> None:
    """1000 position datagrams a second (5x the per-stranger budget) and a HEARTBEAT each second,
    not at the start of a refill: with one budget for both, most heartbeats were crowded out and the
    slot, which needs two heartbeats in 2 s, was not won in 30 s."""
    gate = SourceGate(frozenset({1}))
    binder = SlotBinder(BindRule())
    heartbeat, position = _frames()
    codec = MavlinkCodec()
    heartbeats_admitted = positions_admitted = 0
    bound_at_s = None
    for ms in range(30_000):
        now_s = ms / 1000.0
        datagrams = [position] + ([heartbeat] if ms % 1000 == 437 else [])
        for datagram in datagrams:
            if gate.admit(datagram, SOURCE, now_s) is not None:
                continue
            is_heartbeat = datagram is heartbeat
            heartbeats_admitted += is_heartbeat
            positions_admitted += not is_heartbeat
            if bound_at_s is None:
                (frame,) = codec.decode_frames(datagram)
                if binder.offer(1, SOURCE, frame.message, now_s):
                    bound_at_s = now_s
    assert heartbeats_admitted == 30
    # the rest of its traffic still gets only the stranger budget
    assert positions_admitted <= STRANGER_BURST + STRANGER_RATE_PER_S * 30 + 1
    assert bound_at_s is not None and bound_at_s < 2.5


def test_lone_heartbeats_have_a_bounded_reserve_on_top_of_the_budget() -> None:
    """A source spraying HEARTBEATs gets the reserve and the ordinary budget decoded, no more."""
    gate = SourceGate(frozenset({1}))
    heartbeat, position = _frames()
    admitted = sum(gate.admit(heartbeat, SOURCE, ms / 1000.0) is None for ms in range(10_000))
    budget = STRANGER_BURST + STRANGER_RATE_PER_S * 10
    reserve = HEARTBEAT_BURST + HEARTBEAT_RATE_PER_S * 10
    assert budget + 0.9 * reserve <= admitted <= budget + reserve + 2  # (float refills lose a few)
    # the reserve is per source: a second address has its own, and all together are capped
    many = SourceGate(frozenset({1}), rate_per_s=1e-9, burst=1.0, total_rate_per_s=1e-9,
                      heartbeat_total_rate_per_s=50.0)
    admitted_many = sum(many.admit(heartbeat, ("10.0.0.1", port), 0.0) is None for port in range(200))
    assert admitted_many == 50 + 1  # the reserve's total, then the ordinary total's burst of 1


def test_a_heartbeat_header_cannot_carry_bulk_past_the_budget() -> None:
    """A datagram that starts with a HEARTBEAT but carries more frames is judged as any other."""
    gate = SourceGate(frozenset({1}), rate_per_s=1.0, burst=1.0, heartbeat_rate_per_s=1000.0)
    heartbeat, position = _frames()
    bulk = heartbeat + position * 10
    admitted = [gate.admit(bulk, SOURCE, i / 100.0) is None for i in range(100)]
    assert sum(admitted) <= 2
    assert gate.counters["stranger_over_budget"] >= 98
