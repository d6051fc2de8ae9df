"""Codec: round trips on bytes, SPEC §7 voltage cases, and counted skipping of bad input."""

from __future__ import annotations

import numpy as np
import pytest
from mav_helpers import PX4, VehicleEncoder, parse
from pymavlink.dialects.v10 import ardupilotmega as mavlink1

from gcs.mavlink.autopilots import AutopilotKind, px4_custom_mode
from gcs.mavlink.codec import (
    TYPE_MASK_VELOCITY_ONLY,
    MavlinkCodec,
    MavlinkStreamDecoder,
)
from gcs.mavlink.messages import (
    BatteryStatus,
    CommandAck,
    ExtendedSysState,
    GlobalPosition,
    Heartbeat,
    LandedState,
    LocalPosition,
    OtherMessage,
    StatusText,
    SysStatus,
)

V = VehicleEncoder(7)


def decode_one(data: bytes) -> object:
    codec = MavlinkCodec()
    msgs = codec.decode(data)
    assert len(msgs) == 1, (msgs, codec.counters)
    return msgs[0]


# ------------------------------------------------------------------ decoding round trips
def test_heartbeat_ardupilot_guided_armed() -> None:
    hb = decode_one(V.heartbeat(custom_mode=4, armed=True))
    assert isinstance(hb, Heartbeat)
    assert (hb.system_id, hb.component_id, hb.custom_mode) == (7, 1, 4)
    assert hb.armed and hb.autopilot_kind is AutopilotKind.ARDUCOPTER and hb.mode_name == "GUIDED"


def test_heartbeat_px4_offboard_disarmed() -> None:
    hb = decode_one(V.heartbeat(custom_mode=px4_custom_mode(6), armed=False, autopilot=PX4))
    assert isinstance(hb, Heartbeat)
    assert not hb.armed and hb.autopilot_kind is AutopilotKind.PX4 and hb.mode_name == "OFFBOARD"


def test_global_position_units() -> None:
    msg = decode_one(V.global_position(123456, 47.3977419, 8.5455938, alt_m=488.25,
                                       relative_alt_m=2.5, vel_cm_s=(150, -20, 5)))
    assert isinstance(msg, GlobalPosition)
    assert msg.time_boot_ms == 123456
    assert msg.lat_deg == pytest.approx(47.3977419, abs=1e-7)
    assert msg.lon_deg == pytest.approx(8.5455938, abs=1e-7)
    assert (msg.alt_amsl_m, msg.relative_alt_m) == (pytest.approx(488.25), pytest.approx(2.5))
    assert msg.vel_ned_m_s == pytest.approx((1.5, -0.2, 0.05))
    assert msg.heading_deg is None


def test_local_position_and_landed_state_and_text_and_ack() -> None:
    lp = decode_one(V.local_position(99, (1.0, -2.0, -3.0), (0.5, 0.0, -0.1)))
    assert isinstance(lp, LocalPosition) and lp.time_boot_ms == 99
    assert lp.pos_ned_m == pytest.approx((1.0, -2.0, -3.0))
    ext = decode_one(V.extended_sys_state(2))
    assert isinstance(ext, ExtendedSysState) and ext.landed_state is LandedState.IN_AIR
    st = decode_one(V.statustext("battery swapped"))
    assert isinstance(st, StatusText) and st.text == "battery swapped"
    ack = decode_one(V.ack(400, 2))
    assert isinstance(ack, CommandAck) and (ack.command, ack.result, ack.target_system) == (400, 2, 255)


def test_untyped_message_is_other() -> None:
    data = V.pack(V.mav.attitude_encode(1, 0.1, 0.2, 0.3, 0, 0, 0))
    msg = decode_one(data)
    assert isinstance(msg, OtherMessage) and msg.msg_type == "ATTITUDE" and msg.msg_id == 30


# ------------------------------------------------------------------ SPEC §7 pack voltage
@pytest.mark.parametrize(
    ("cells", "ext", "expected_v", "measured"),
    [
        ([4000, 4010, 3990], None, 12.0, True),                  # per-cell, rest UINT16_MAX
        ([11100], None, 11.1, False),                            # pack total in [0]
        ([65534, 10466], None, 76.0, False),                     # total spills into [1]
        ([4000] * 10, [4100, 4200, 0, 0], 48.3, True),           # 12 cells via voltages_ext
        ([4000, 65535, 4000], None, 8.0, True),                  # a missing cell in the middle
    ],
)
def test_battery_pack_voltage(cells: list[int], ext: list[int] | None, expected_v: float, measured: bool) -> None:
    msg = decode_one(V.battery(cells, ext, current_ca=1234, remaining_pct=57))
    assert isinstance(msg, BatteryStatus)
    assert msg.voltage_v == pytest.approx(expected_v, abs=1e-9)
    assert msg.cells_measured is measured
    assert msg.current_a == pytest.approx(12.34) and msg.remaining_pct == 57


def test_battery_unknowns_and_no_cells() -> None:
    msg = decode_one(V.battery([]))
    assert isinstance(msg, BatteryStatus)
    assert msg.voltage_v is None and msg.current_a is None and msg.remaining_pct is None


def test_sys_status_voltage_and_unknown() -> None:
    ok = decode_one(V.sys_status(11875, current_ca=550, remaining_pct=80))
    assert isinstance(ok, SysStatus) and ok.voltage_v == pytest.approx(11.875) and ok.current_a == pytest.approx(5.5)
    unknown = decode_one(V.sys_status(65535))
    assert isinstance(unknown, SysStatus) and unknown.voltage_v is None and unknown.remaining_pct is None


# ------------------------------------------------------------------ encoders
def test_encode_heartbeat_is_gcs() -> None:
    codec = MavlinkCodec(src_system=250)
    m = parse(codec.encode_heartbeat())
    assert (m.get_srcSystem(), m.get_srcComponent()) == (250, 190)
    assert (m.type, m.autopilot) == (6, 8)


def test_encode_velocity_setpoint() -> None:
    m = parse(MavlinkCodec().encode_velocity_setpoint(3, np.array([0.5, -0.25, 0.0]), 4321))
    assert m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    assert (m.target_system, m.target_component, m.coordinate_frame) == (3, 1, 1)
    assert m.type_mask == TYPE_MASK_VELOCITY_ONLY == 3527
    assert (m.vx, m.vy, m.vz, m.time_boot_ms) == (0.5, -0.25, 0.0, 4321)


def test_encode_position_velocity_setpoint_and_bad_vector() -> None:
    codec = MavlinkCodec()
    m = parse(codec.encode_position_velocity_setpoint(3, (1.0, 2.0, -2.0), (0.1, 0.0, 0.0), 5))
    assert m.type_mask == 0x0DC0 and (m.x, m.y, m.z, m.vx) == (1.0, 2.0, -2.0, pytest.approx(0.1))
    with pytest.raises(ValueError, match="vel_ned_m_s"):
        codec.encode_velocity_setpoint(3, (1.0, 2.0), 0)
    with pytest.raises(ValueError, match="vel_ned_m_s"):
        codec.encode_velocity_setpoint(3, (1.0, float("nan"), 0.0), 0)


def test_encode_commands() -> None:
    codec = MavlinkCodec()
    cmd = parse(codec.encode_command_long(2, 400, (1.0,), confirmation=2))
    assert (cmd.command, cmd.param1, cmd.param2, cmd.confirmation, cmd.target_system) == (400, 1.0, 0.0, 2, 2)
    interval = parse(codec.encode_set_message_interval(2, 147, 4.0))
    assert (interval.command, interval.param1, interval.param2) == (511, 147.0, 250000.0)
    disable = parse(codec.encode_set_message_interval(2, 147, 0.0))
    assert disable.param2 == -1.0
    rds = parse(codec.encode_request_data_stream(2, 6, 10.0))
    assert (rds.req_stream_id, rds.req_message_rate, rds.start_stop) == (6, 10, 1)
    mode = parse(codec.encode_set_mode(2, px4_custom_mode(6)))
    assert (mode.target_system, mode.base_mode, mode.custom_mode) == (2, 1, 6 << 16)
    with pytest.raises(ValueError, match="at most 7"):
        codec.encode_command_long(2, 400, [0.0] * 8)


def test_sequence_numbers_advance() -> None:
    codec = MavlinkCodec()
    seqs = [parse(codec.encode_heartbeat()).get_seq() for _ in range(3)]
    assert seqs == [0, 1, 2]


# ------------------------------------------------------------------ bad input, counted
def test_garbage_then_valid_frame() -> None:
    codec = MavlinkCodec()
    msgs = codec.decode(b"APM boot banner\r\n" + V.heartbeat())
    assert len(msgs) == 1 and isinstance(msgs[0], Heartbeat)
    assert codec.counters["not_mavlink"] == 1 and codec.counters["skipped_bytes"] == 17


def test_bad_crc_counted_and_next_frame_decodes() -> None:
    bad = bytearray(V.heartbeat())
    bad[-1] ^= 0xFF
    codec = MavlinkCodec()
    msgs = codec.decode(bytes(bad) + V.heartbeat(custom_mode=9))
    assert [m.custom_mode for m in msgs if isinstance(m, Heartbeat)] == [9]
    assert codec.counters["bad_crc"] == 1 and codec.counters["frames"] == 1


def test_truncated_counted() -> None:
    codec = MavlinkCodec()
    frame = V.heartbeat()
    assert codec.decode(frame[:-4]) == []
    assert codec.decode(frame[:5]) == []
    assert codec.counters["truncated"] == 2


def test_unknown_msg_id_counted() -> None:
    frame = bytearray(V.heartbeat())
    frame[7:10] = (0x0F, 0x27, 0x00)  # msg id 9999: not in the dialect
    codec = MavlinkCodec()
    assert codec.decode(bytes(frame) + V.heartbeat()) != []
    assert codec.counters["unknown_msg_id"] == 1 and codec.counters["frames"] == 1


def test_wrong_length_with_valid_crc_counted() -> None:
    from pymavlink.dialects.v20 import ardupilotmega as m2

    payload = bytes(20)  # HEARTBEAT payload is at most 9 bytes
    header = bytes([0xFD, len(payload), 0, 0, 0, 7, 1, 0, 0, 0])
    crc = m2.x25crc(header[1:] + payload + bytes([m2.MAVLink_heartbeat_message.crc_extra])).crc
    frame = header + payload + bytes([crc & 0xFF, crc >> 8])
    codec = MavlinkCodec()
    assert codec.decode(frame) == []
    assert codec.counters["bad_length"] == 1


def test_bad_incompat_flags_counted() -> None:
    frame = bytearray(V.heartbeat())
    frame[2] = 0x80
    codec = MavlinkCodec()
    assert codec.decode(bytes(frame)) == []
    assert codec.counters["bad_header"] == 1


def test_mavlink1_frames_skipped_and_counted() -> None:
    v1 = mavlink1.MAVLink(None, srcSystem=7, srcComponent=1)
    frame1 = bytes(v1.heartbeat_encode(2, 3, 1, 4, 4).pack(v1))
    assert frame1[0] == 0xFE
    codec = MavlinkCodec()
    msgs = codec.decode(frame1 + V.heartbeat())
    assert len(msgs) == 1 and codec.counters["mavlink1"] == 1 and codec.counters["frames"] == 1


def test_fuzz_never_raises_and_counts_bytes() -> None:
    rng = np.random.default_rng(20261213)
    codec = MavlinkCodec()
    valid = V.heartbeat()
    decoded = 0
    for k in range(10_000):
        size = int(rng.integers(0, 120))
        junk = bytearray(rng.integers(0, 256, size=size, dtype=np.uint8).tobytes())
        if k % 3 == 0 and size:  # sprinkle frame starts to reach the deeper checks
            junk[int(rng.integers(0, size))] = 0xFD
        if k % 10 == 0:
            junk += valid
        msgs = codec.decode(bytes(junk))
        decoded += sum(isinstance(m, Heartbeat) and m.system_id == 7 for m in msgs)
    assert decoded >= 1000  # every appended valid frame survives the junk before it
    bad = sum(codec.counters[r] for r in ("not_mavlink", "truncated", "bad_crc", "unknown_msg_id", "bad_header"))
    assert bad > 5000 and codec.counters["skipped_bytes"] > 100_000


def test_several_frames_in_one_datagram_keep_raw_bytes() -> None:
    a, b = V.heartbeat(), V.sys_status(12000)
    frames = MavlinkCodec().decode_frames(a + b)
    assert [f.raw for f in frames] == [a, b] and [f.msg_id for f in frames] == [0, 1]


def test_stream_decoder_reassembles_split_frames() -> None:
    data = b"".join(V.global_position(i, 47.0, 8.0) for i in range(20)) + b"\x00junk"
    codec = MavlinkCodec()
    stream = MavlinkStreamDecoder(codec)
    out = []
    for start in range(0, len(data), 11):
        out += stream.feed(data[start:start + 11])
    assert [f.message.time_boot_ms for f in out] == list(range(20))  # type: ignore[union-attr]
    assert codec.counters["truncated"] == 0 and codec.counters["frames"] == 20
