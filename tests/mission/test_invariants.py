"""Each mission invariant detects its violation (hand-built telemetry and datagrams)."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.mavlink.codec import MavlinkCodec
from gcs.station.invariants import INVARIANTS, InvariantMonitor, decode_outgoing

IDS = [1, 2, 3]
T = np.array([True, True, True])
F = ~T


def _monitor() -> InvariantMonitor:
    # vehicles 1, 2: ArduPilot (3 s), vehicle 3: PX4 (1 s)
    return InvariantMonitor(IDS, [1.0, 1.0, 0.5], [3.0, 3.0, 1.0], v_empty_v=9.9)


def _setpoints(codec: MavlinkCodec, vel_by_id: dict[int, tuple[float, float]]) -> list[tuple[bytes, int | None]]:
    return [(codec.encode_velocity_setpoint(sid, (vn, ve, 0.0), 0), sid) for sid, (vn, ve) in vel_by_id.items()]


def test_decode_outgoing_reads_targets_and_setpoint_velocity() -> None:
    codec = MavlinkCodec(src_system=255)
    frame = decode_outgoing(codec.encode_velocity_setpoint(7, (0.3, -0.4, 0.1), 1234))
    assert frame is not None and frame.target_system == 7
    assert frame.vel_xy_m_s == pytest.approx((0.3, -0.4))
    frame = decode_outgoing(codec.encode_command_long(9, 400, (1.0,)))
    assert frame is not None and (frame.msg_id, frame.target_system, frame.vel_xy_m_s) == (76, 9, None)
    assert decode_outgoing(codec.encode_heartbeat()).target_system is None  # type: ignore[union-attr]
    # MAVLink 2 truncates trailing zeros: a zero velocity still decodes
    frame = decode_outgoing(codec.encode_velocity_setpoint(2, (0.0, 0.0, 0.0), 0))
    assert frame is not None and frame.vel_xy_m_s == (0.0, 0.0)
    assert decode_outgoing(b"\x00garbage") is None


def test_a_normal_tick_and_outbox_report_nothing() -> None:
    mon, codec = _monitor(), MavlinkCodec(src_system=255)
    volts = np.array([11.5, 11.0, 10.5])
    for k in range(50):
        now_s = 0.1 * k
        assert mon.check_tick(now_s, T, T, volts, T) == []
        out = _setpoints(codec, {1: (0.6, 0.8), 2: (0.0, -1.0), 3: (0.3, 0.3)}) + [(codec.encode_heartbeat(), None)]
        assert mon.check_outgoing(now_s, out) == []
    assert mon.summary() == {**{name: 0 for name in INVARIANTS}, "total": 0}


def test_air_voltage_below_v_empty_counts_once_per_excursion() -> None:
    mon = _monitor()
    low = np.array([9.8, 11.0, 9.0])
    airborne = np.array([True, True, False])  # vehicle 3 is on the ground: not a violation
    found = mon.check_tick(0.0, T, airborne, low, F)
    assert [(v.invariant, v.system_id) for v in found] == [("air_voltage", 1)]
    assert found[0].to_event()["event"] == "invariant_violation"
    assert mon.check_tick(0.1, T, airborne, low, F) == []  # same excursion
    assert mon.check_tick(0.2, T, airborne, np.array([10.0, 11.0, 9.0]), F) == []
    assert len(mon.check_tick(0.3, T, airborne, low, F)) == 1  # a new one
    assert mon.check_tick(0.4, F, airborne, low, F) == []  # lost: its telemetry is stale
    assert mon.counts["air_voltage"] == 2


def test_setpoint_beyond_the_speed_limit() -> None:
    mon, codec = _monitor(), MavlinkCodec(src_system=255)
    found = mon.check_outgoing(1.0, _setpoints(codec, {1: (0.6, 0.8), 3: (0.4, 0.4)}))
    assert [(v.invariant, v.system_id) for v in found] == [("setpoint_speed", 3)]
    assert found[0].detail["speed_m_s"] == pytest.approx(0.5657, abs=1e-3)
    assert mon.total == 1


@pytest.mark.parametrize("target, routed_to", [(42, 42), (0, None), (2, 1)])
def test_command_or_setpoint_to_a_foreign_system_id(target: int, routed_to: int | None) -> None:
    mon, codec = _monitor(), MavlinkCodec(src_system=255)
    datagrams = [(codec.encode_command_long(target, 176, (1.0, 4.0)), routed_to),
                 (codec.encode_velocity_setpoint(target, (0.1, 0.0, 0.0), 0), routed_to)]
    found = mon.check_outgoing(2.0, datagrams)
    assert [v.invariant for v in found] == ["foreign_target", "foreign_target"]
    assert found[0].detail == {"target_system": target, "routed_to": routed_to, "msg_id": 76}


def test_setpoint_gap_longer_than_the_autopilot_timeout() -> None:
    mon, codec = _monitor(), MavlinkCodec(src_system=255)
    volts = np.full(3, 11.5)
    mon.check_tick(0.0, T, T, volts, T)
    mon.check_outgoing(0.0, _setpoints(codec, {1: (0.1, 0.0), 2: (0.1, 0.0), 3: (0.1, 0.0)}))
    # Vehicle 2 keeps getting setpoints; 1 (ArduPilot, 3 s) and 3 (PX4, 1 s) do not.
    found = []
    for k in range(1, 40):
        now_s = 0.1 * k
        found += mon.check_tick(now_s, T, T, volts, T)
        mon.check_outgoing(now_s, _setpoints(codec, {2: (0.1, 0.0)}))
    assert [(v.system_id, round(v.t_s, 1)) for v in found] == [(3, 1.1), (1, 3.1)]
    assert all(v.invariant == "setpoint_gap" for v in found)
    # A setpoint closes the gap; a new one counts again.
    mon.check_outgoing(4.0, _setpoints(codec, {3: (0.1, 0.0)}))
    assert mon.check_tick(4.5, T, T, volts, T) == []
    assert [v.system_id for v in mon.check_tick(5.2, T, T, volts, T)] == [3]
    assert mon.counts["setpoint_gap"] == 3


def test_no_gap_while_lost_landed_or_not_streaming_and_the_clock_restarts_on_entry() -> None:
    mon = _monitor()
    volts = np.full(3, 11.5)
    assert mon.check_tick(0.0, F, T, volts, T) == []  # lost
    assert mon.check_tick(10.0, T, F, volts, T) == []  # on the ground
    assert mon.check_tick(20.0, T, T, volts, F) == []  # not streaming (e.g. ArduPilot takeoff)
    # Entering the watched state starts the clock: no setpoint yet, but no stale gap either.
    assert mon.check_tick(30.0, T, T, volts, T) == []
    assert [v.system_id for v in mon.check_tick(31.05, T, T, volts, T)] == [3]


def test_restore_continues_the_counts() -> None:
    mon = _monitor()
    mon.restore({"setpoint_gap": 2, "air_voltage": 1})
    assert mon.summary()["total"] == 3


def test_the_setpoint_header_peek_gives_what_decode_outgoing_gives(monkeypatch: pytest.MonkeyPatch) -> None:
    """check_outgoing's fast path (SET_POSITION_TARGET read from the header) against the full
    decode it stands for (``gcs.common.fastpaths`` off): the same violations and setpoint times."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    from gcs.common import fastpaths

    codec, v1 = MavlinkCodec(src_system=255), mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    rng = np.random.default_rng(11)
    batches = []
    for k in range(60):
        batch = []
        for sid in (1, 2, 3, 42, 0):
            vel = tuple(float(x) for x in rng.normal(0.0, 0.8, 3)) if k % 5 else (0.0, 0.0, 0.0)  # 0: truncated
            routed = [sid, None, 1][k % 3]
            batch.append((codec.encode_velocity_setpoint(sid, vel, k), routed))
            if k % 7 == 0:  # MAVLink 1, and a command
                batch.append((bytes(v1.set_position_target_local_ned_encode(
                    0, sid, 1, 1, 0x0DC7, 0, 0, 0, *vel, 0, 0, 0, 0, 0).pack(v1, force_mavlink1=True)), sid))
                batch.append((codec.encode_command_long(sid, 400, (1.0,)), routed))
        batch.append((codec.encode_heartbeat(), None))
        batches.append(batch)

    def run() -> tuple[list[dict[str, object]], list[float]]:
        mon = _monitor()
        found = [v.to_event() for k, batch in enumerate(batches) for v in mon.check_outgoing(0.1 * k, batch)]
        return found, mon.last_setpoint_s.tolist()

    fast = run()
    monkeypatch.setattr(fastpaths, "ENABLED", False)
    assert run() == fast
    assert {e["invariant"] for e in fast[0]} == {"setpoint_speed", "foreign_target"}
