"""SimVehicle's MAVLink protocol surface: acks, addressing, garbage, params, streams, determinism."""

from __future__ import annotations

import math
import struct
from typing import Any

import pytest
from pymavlink import mavutil

from vehicle_sim import fastpaths
from vehicle_sim.driver import VehicleDriver
from vehicle_sim.mavframe import FrameEncoder, new_parser
from vehicle_sim.mavframe import mavlink as M
from vehicle_sim.params import BatteryParams, DynamicsParams, VehicleParams
from vehicle_sim.vehicle import SimVehicle

ACCEPTED = M.MAV_RESULT_ACCEPTED


def _driver(personality: str = "arducopter", seed: int = 5, **kwargs: Any) -> VehicleDriver:
    return VehicleDriver(SimVehicle(VehicleParams(personality=personality, **kwargs), seed=seed))


def _last_ack(d: VehicleDriver, command: int) -> int:
    acks = d.acks(command)
    assert acks, f"no COMMAND_ACK for {command}"
    return acks[-1][1]


@pytest.mark.parametrize("personality", ["arducopter", "px4"])
def test_every_command_is_acked_with_a_realistic_result(personality: str) -> None:
    d = _driver(personality)
    refuse = M.MAV_RESULT_FAILED if personality == "arducopter" else M.MAV_RESULT_TEMPORARILY_REJECTED
    d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0)                  # disarmed
    d.command(31337)                                                          # no such command
    d.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 99, 0)  # no such mode
    d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 100_000)                  # not streamable
    d.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    d.run_for(0.2)
    takeoff = _last_ack(d, M.MAV_CMD_NAV_TAKEOFF)
    assert takeoff in (M.MAV_RESULT_DENIED, M.MAV_RESULT_FAILED)
    assert _last_ack(d, 31337) == M.MAV_RESULT_UNSUPPORTED
    assert _last_ack(d, M.MAV_CMD_DO_SET_MODE) == (M.MAV_RESULT_FAILED if personality == "arducopter"  # "No such mode 99"
                                                   else M.MAV_RESULT_DENIED)
    assert _last_ack(d, M.MAV_CMD_SET_MESSAGE_INTERVAL) == M.MAV_RESULT_DENIED
    assert _last_ack(d, M.MAV_CMD_REQUEST_MESSAGE) == ACCEPTED
    version = d.last("AUTOPILOT_VERSION")
    assert version.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert d.vehicle.counters.rejected_commands == 4
    ack = d.by_type["COMMAND_ACK"][0]
    assert (ack.target_system, ack.target_component) == (255, 190)

    # Disarm in flight is refused, as the firmware would.
    if personality == "arducopter":
        d.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 2.0)
    d.run_for(5.0)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    d.run_for(0.2)
    assert _last_ack(d, M.MAV_CMD_COMPONENT_ARM_DISARM) == refuse
    assert d.vehicle.armed


@pytest.mark.parametrize("personality", ["arducopter", "px4"])
def test_arming_on_an_empty_battery_is_refused(personality: str) -> None:
    d = _driver(personality)
    v = d.vehicle
    v.battery = type(v.battery)(v.battery.used_as + 0.97 * v.params.battery.capacity_as,
                                v.battery.voltage_v, 0.0, 0.0, False)
    d.run_for(0.5)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.run_for(0.2)
    assert _last_ack(d, M.MAV_CMD_COMPONENT_ARM_DISARM) != ACCEPTED
    assert not v.armed
    assert any("batt" in t.lower() for t in d.texts())


def test_set_mode_message_and_mode_names_for_pymavlink() -> None:
    d = _driver("arducopter")
    for number, name in [(4, "GUIDED"), (5, "LOITER"), (17, "BRAKE"), (0, "STABILIZE")]:
        d.send(d.enc.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number))
        d.run_for(1.0)
        assert _last_ack(d, M.MAV_CMD_DO_SET_MODE) == ACCEPTED
        assert mavutil.mode_string_v10(d.last("HEARTBEAT")) == name
    px4 = _driver("px4")
    for main, sub, name in [(3, 0, "POSCTL"), (4, 3, "LOITER")]:
        px4.send(px4.enc.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, (main << 16) | (sub << 24)))
        px4.run_for(1.0)
        hb = px4.last("HEARTBEAT")
        assert hb.custom_mode == (main << 16) | (sub << 24)
        assert mavutil.interpret_px4_mode(hb.base_mode, hb.custom_mode) == name


def test_messages_for_other_systems_are_ignored() -> None:
    d = _driver("arducopter", system_id=3)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target_system=4)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target_system=3, target_component=42)
    d.run_for(0.5)
    assert not d.vehicle.armed
    assert d.acks() == []
    assert d.vehicle.counters.ignored_messages == 2
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target_system=0, target_component=0)   # broadcast
    d.run_for(0.2)
    assert d.vehicle.armed
    assert d.last("HEARTBEAT").get_srcSystem() == 3


def test_garbage_bytes_are_skipped_and_counted() -> None:
    d = _driver()
    noise = b"boot: bootloader v1.2 \x00\xff\x13 garbage"
    d.send_bytes(noise)
    arm = d.enc.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(d.enc)
    d.send_bytes(b"\x01\x02junk" + arm)
    corrupt = bytearray(arm)
    corrupt[-1] ^= 0xFF
    d.send_bytes(bytes(corrupt))
    d.send_bytes(b"")
    d.run_for(0.5)
    assert d.vehicle.armed
    assert d.vehicle.counters.garbage_bytes >= len(noise) + 6
    assert d.vehicle.counters.received_messages == 1


def test_mavlink1_frames_are_understood() -> None:
    d = _driver()
    v1 = new_parser(255, 190)
    msg = v1.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    d.send_bytes(msg.pack(v1, force_mavlink1=True))
    d.run_for(0.2)
    assert d.vehicle.armed


@pytest.mark.parametrize("personality, name, value", [
    ("arducopter", "WPNAV_SPEED", 300.0), ("arducopter", "BATT_LOW_VOLT", 10.8),
    ("px4", "MPC_XY_VEL_MAX", 2.0), ("px4", "COM_OF_LOSS_T", 2.5), ("px4", "COM_LOW_BAT_ACT", 2),
])
def test_param_get_set(personality: str, name: str, value: float) -> None:
    d = _driver(personality)
    d.send(d.enc.param_request_list_encode(1, 1))
    d.run_for(0.2)
    listed = d.by_type["PARAM_VALUE"]
    assert len(listed) == listed[0].param_count >= 10
    assert [p.param_index for p in listed] == list(range(len(listed)))
    is_int = isinstance(value, int)
    raw = struct.unpack("<f", struct.pack("<i", value))[0] if (is_int and personality == "px4") else float(value)
    ptype = M.MAV_PARAM_TYPE_INT32 if is_int else M.MAV_PARAM_TYPE_REAL32
    d.send(d.enc.param_set_encode(1, 1, name.encode(), raw, ptype))
    d.run_for(0.2)
    d.send(d.enc.param_request_read_encode(1, 1, name.encode(), -1))
    d.run_for(0.2)
    reply = d.last("PARAM_VALUE")
    assert reply.param_id == name
    got = reply.param_value
    if is_int and personality == "px4":
        got = struct.unpack("<i", struct.pack("<f", got))[0]
    assert got == pytest.approx(value, rel=1e-6)


def test_param_changes_behaviour() -> None:
    d = _driver("arducopter")
    d.send(d.enc.param_set_encode(1, 1, b"WPNAV_SPEED", 100.0, M.MAV_PARAM_TYPE_REAL32))
    d.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0)
    d.run_for(6.0)
    d.run_for(4.0, lambda drv: drv.velocity(3.0, 0.0, 0.0))
    assert d.vehicle.state.vel_ned_m_s[0] == pytest.approx(1.0, abs=0.02)   # WPNAV_SPEED 100 cm/s


def test_message_interval_and_data_stream_rates() -> None:
    d = _driver()
    d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 200_000)   # 5 Hz
    d.run_for(0.05)
    t0 = d.now_s
    d.run_for(10.0)
    assert len(d.by_type["GLOBAL_POSITION_INT"]) == pytest.approx(50, abs=1)
    assert len(d.by_type["HEARTBEAT"]) == pytest.approx(10, abs=1)
    stamps = [m.time_boot_ms for m in d.by_type["GLOBAL_POSITION_INT"]]
    assert all(b - a == 200 for a, b in zip(stamps, stamps[1:]))
    assert stamps[0] >= t0 * 1000 - 1
    d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, -1)
    d.send(d.enc.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_EXTRA3, 4, 1))
    n_before = len(d.by_type["GLOBAL_POSITION_INT"])
    d.run_for(5.0)
    assert len(d.by_type["GLOBAL_POSITION_INT"]) - n_before <= 1
    assert len(d.by_type["BATTERY_STATUS"]) == pytest.approx(20, abs=1)
    batt = d.last("BATTERY_STATUS")
    assert batt.voltages[3:] == [65535] * 7
    assert all(4000 < c < 4250 for c in batt.voltages[:3])
    assert batt.battery_remaining == 100 and batt.current_battery > 0
    assert d.vehicle.stream_rates_hz()[M.MAVLINK_MSG_ID_BATTERY_STATUS] == pytest.approx(4.0)


def test_px4_streams_by_default_arducopter_only_heartbeats() -> None:
    ap, px4 = _driver("arducopter"), _driver("px4")
    ap.run_for(3.0)
    px4.run_for(3.0)
    assert set(ap.by_type) == {"HEARTBEAT"}
    assert {"GLOBAL_POSITION_INT", "SYS_STATUS", "HOME_POSITION", "EXTENDED_SYS_STATE"} <= set(px4.by_type)


def test_reboot_resets_boot_time_and_streams() -> None:
    d = _driver()
    d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 100_000)
    d.run_for(5.0)
    assert d.last("LOCAL_POSITION_NED").time_boot_ms > 4500
    d.send(d.enc.param_set_encode(1, 1, b"SYSID_THISMAV", 9.0, M.MAV_PARAM_TYPE_INT8))
    d.command(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1)
    d.run_for(0.5)
    assert _last_ack(d, M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN) == ACCEPTED
    n = len(d.by_type["LOCAL_POSITION_NED"])
    d.run_for(2.0)
    assert len(d.by_type["LOCAL_POSITION_NED"]) == n           # streams back to defaults
    hb = d.last("HEARTBEAT")
    assert hb.get_srcSystem() == 9
    assert d.vehicle.counters.reboots == 1
    d.vehicle.reboot(d.now_s)
    d.run_for(1.0)
    assert d.vehicle.counters.reboots == 2


def _scripted_run(seed: int) -> list[bytes]:
    params = VehicleParams(personality="px4", battery=BatteryParams(cell_noise_v=0.004),
                           dynamics=DynamicsParams(gust_std_m_s=0.3, position_noise_m_sqrt_s=0.02))
    d = VehicleDriver(SimVehicle(params, seed=seed))
    d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_BATTERY_STATUS, 100_000)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    d.run_for(6.0)
    d.run_for(1.0, lambda drv: drv.velocity(0.5, 0.2, 0.0))
    d.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
    d.run_for(5.0, lambda drv: drv.velocity(0.5, 0.2, 0.0))
    d.run_for(3.0)
    return d.frames


def test_same_seed_same_bytes() -> None:
    a, b, c = _scripted_run(11), _scripted_run(11), _scripted_run(12)
    assert len(a) > 300
    assert a == b
    assert a != c


@pytest.mark.parametrize("fast", [True, False])
def test_frame_encoder_matches_pymavlink_bytes(fast: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(fastpaths, "ENABLED", fast)  # off: the encoder's own pymavlink reference
    enc = FrameEncoder(7, 1)
    ref = new_parser(7, 1)
    cases = [
        ("heartbeat", M.MAVLink_heartbeat_message, (2, 3, 81, 4, 3, 3)),
        ("battery_status", M.MAVLink_battery_status_message,
         (0, 1, 1, 2500, [4100, 4101, 4102] + [65535] * 7, 512, 100, 20, 95, 0, 1, [0, 0, 0, 0], 0, 0)),
        ("statustext", M.MAVLink_statustext_message, (6, b"Battery swapped", 0, 0)),
        ("global_position_int", M.MAVLink_global_position_int_message, (1, 473977000, 85456000, 2000, 2000, 0, -5, 0, 0)),
        ("command_ack", M.MAVLink_command_ack_message, (400, 0, 0, 0, 255, 190)),
        ("param_value", M.MAVLink_param_value_message, (b"WPNAV_SPEED", 500.0, 9, 14, 2)),
    ]
    for _ in range(260):   # wraps the sequence number
        for name, cls, fields in cases:
            ours = enc.encode(cls, *fields)
            theirs = getattr(ref, f"{name}_encode")(*fields).pack(ref)
            ref.seq = (ref.seq + 1) % 256
            assert ours == theirs


def test_shared_port_each_vehicle_takes_only_its_own_traffic() -> None:
    fleet = {sid: SimVehicle(VehicleParams(system_id=sid, personality=p), seed=sid)
             for sid, p in [(1, "arducopter"), (2, "px4")]}
    gcs = new_parser(255, 190)
    rx = new_parser()
    datagrams = [gcs.command_long_encode(2, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(gcs),
                 gcs.set_position_target_local_ned_encode(0, 1, 1, 1, 0x0DC7, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0).pack(gcs),
                 gcs.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0).pack(gcs)]
    half = datagrams[0][:7]
    acks: dict[int, list[int]] = {1: [], 2: []}
    for sid, vehicle in fleet.items():
        vehicle.receive(half, 0.0)                     # a cut frame: garbage, the next datagram is whole
        for data in datagrams:
            vehicle.receive(data, 0.0)
        for frame in vehicle.advance(0.5):
            for m in rx.parse_buffer(frame) or []:
                if m.get_type() == "COMMAND_ACK":
                    acks[sid].append(m.command)
    assert not fleet[1].armed and fleet[2].armed
    assert acks == {1: [M.MAV_CMD_REQUEST_MESSAGE], 2: [M.MAV_CMD_COMPONENT_ARM_DISARM]}
    assert fleet[1].counters.ignored_messages == 1      # the arm for system 2
    assert fleet[2].counters.ignored_messages == 2      # the setpoint and REQUEST_MESSAGE for system 1
    assert fleet[1].counters.rejected_commands == 1     # a setpoint outside GUIDED
    assert all(v.counters.garbage_bytes == len(half) for v in fleet.values())


def test_timesync_is_answered_and_px4_ignores_request_data_stream() -> None:
    d = _driver("px4", stream_rates_hz={})
    d.send(d.enc.timesync_encode(0, 123456789))
    d.send(d.enc.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_ALL, 10, 1))
    d.run_for(2.0)
    reply = d.last("TIMESYNC")
    assert reply.ts1 == 123456789 and reply.tc1 > 0
    # beside each HEARTBEAT PX4 sends LINK_NODE_STATUS, CURRENT_EVENT_SEQUENCE, TIME_ESTIMATE_TO_TARGET
    assert set(d.by_type) == {"HEARTBEAT", "TIMESYNC", "UNKNOWN_8", "UNKNOWN_411", "UNKNOWN_380"}


@pytest.mark.parametrize("raw", [math.inf, -math.inf, math.nan])
def test_a_non_finite_param_set_is_refused_with_the_value_kept(raw: float) -> None:
    """An integer parameter cannot take inf (it used to raise OverflowError in the vehicle); none
    takes NaN or inf: the PARAM_VALUE reply carries the value kept, and the vehicle streams on."""
    d = _driver("arducopter")
    d.run_for(0.5)
    d.send(d.enc.param_set_encode(1, 1, b"FS_GCS_ENABLE", raw, M.MAV_PARAM_TYPE_INT8))
    d.run_for(0.3)
    reply = d.last("PARAM_VALUE")
    assert reply.param_id == "FS_GCS_ENABLE" and reply.param_value == 0.0
    before = d.last("HEARTBEAT")
    d.run_for(1.5)
    assert d.last("HEARTBEAT") is not before
