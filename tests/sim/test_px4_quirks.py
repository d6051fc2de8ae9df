"""The PX4 v1.14 personality's commander/navigator behaviour, flown with MAVLink bytes on the
vehicle's own (virtual) clock: the mode a disarm returns to, the arm refused in OFFBOARD without a
setpoint stream (and its EVENT), the takeoff raised to MIS_TAKEOFF_ALT that ends within
NAV_MC_ALT_RAD and switches to AUTO.LOITER by itself (undoing a mode asked in between), the
landing drift, and the messages pymavlink's dialect lacks."""

from __future__ import annotations

import math
import struct
from collections import Counter

import pytest

from mavwire import foreign, scan_frames, x25crc
from vehicle_sim.driver import VehicleDriver
from vehicle_sim.geo import ned_to_latlon
from vehicle_sim.mavframe import mavlink as M
from vehicle_sim.params import VehicleParams
from vehicle_sim.protocol import event_id_of
from vehicle_sim.vehicle import SimVehicle

HOME = (47.3977, 8.5456)
OFFBOARD, LOITER, TAKEOFF = 6 << 16, (4 << 16) | (3 << 24), (4 << 16) | (2 << 24)
ARM = M.MAV_CMD_COMPONENT_ARM_DISARM


def _px4(**kwargs: float) -> VehicleDriver:
    d = VehicleDriver(SimVehicle(VehicleParams(personality="px4", home_lat_deg=HOME[0], home_lon_deg=HOME[1],
                                               **kwargs), seed=3))
    d.run_for(0.5)
    return d


def _cmd(d: VehicleDriver, command: int, *params: float) -> None:
    """Send a command and step once: the vehicle handles it, its ack and texts come back."""
    d.command(command, *params)
    d.run_for(0.1)


def _set_mode(d: VehicleDriver, custom_mode: int) -> None:
    _cmd(d, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, (custom_mode >> 16) & 0xFF,
         (custom_mode >> 24) & 0xFF)


def _stream_setpoints(d: VehicleDriver, seconds: float, alt_m: float) -> None:
    end = d.vehicle.time_s + seconds
    while d.vehicle.time_s < end - 1e-9:
        d.position(0.0, 0.0, -alt_m)
        d.run_for(0.1)


def _offboard_sortie(d: VehicleDriver) -> None:
    """Arm, take off, OFFBOARD with setpoints, land, disarmed by COM_DISARM_LAND."""
    _cmd(d, ARM, 1)
    _cmd(d, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    d.run_for(8.0)
    _stream_setpoints(d, 1.0, 2.5)
    _set_mode(d, OFFBOARD)
    _stream_setpoints(d, 3.0, 2.5)
    assert d.vehicle.autopilot.custom_mode() == OFFBOARD
    _cmd(d, M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, 0)
    d.run_for(12.0)
    assert d.vehicle.landed and not d.vehicle.armed


def test_a_disarm_returns_to_the_last_user_mode_and_arming_there_needs_setpoints() -> None:
    d = _px4()
    _offboard_sortie(d)
    ap = d.vehicle.autopilot
    assert ap.custom_mode() == OFFBOARD            # not AUTO.LAND: LAND prevents arming
    _cmd(d, ARM, 1)
    assert d.acks(ARM)[-1] == (ARM, M.MAV_RESULT_TEMPORARILY_REJECTED)
    assert not d.vehicle.armed
    assert not [t for t in d.texts() if "rming" in t]    # v1.14: the reason is an EVENT only
    assert [e.text for e in d.vehicle.events if e.kind == "rejected_event"] == [
        "check_modes_offboard_signal: No offboard signal"]
    _stream_setpoints(d, 0.6, 2.5)                 # with a setpoint stream OFFBOARD arms
    _cmd(d, ARM, 1)
    assert d.acks(ARM)[-1] == (ARM, M.MAV_RESULT_ACCEPTED)


def test_hold_before_the_arm_arms_a_vehicle_left_in_offboard() -> None:
    d = _px4()
    _offboard_sortie(d)
    _set_mode(d, LOITER)
    _cmd(d, ARM, 1)
    assert d.acks(ARM)[-1] == (ARM, M.MAV_RESULT_ACCEPTED) and d.vehicle.armed


def test_the_refusal_goes_out_as_an_event_410_frame() -> None:
    d = _px4()
    _offboard_sortie(d)
    d.vehicle.advance(d.vehicle.time_s)
    ap = d.vehicle.autopilot
    ap.request_arm(True, False, d.vehicle.time_s, d.vehicle.state)
    frames = b"".join(d.vehicle.advance(d.vehicle.time_s + 0.01))
    c: Counter[str] = Counter()
    kept, _ = scan_frames(frames, lambda raw: raw, c)
    events = [raw for raw in kept if raw[7] | raw[8] << 8 | raw[9] << 16 == foreign.EVENT_ID]
    assert len(events) == 1 and set(c) == {"frames"}, c
    f = foreign.decode_event_payload(events[0][10:10 + events[0][1]])
    assert f.event_id == event_id_of("check_modes_offboard_signal") and f.log_levels & 0x0F == 3   # Error


def test_event_ids_are_px4s_fnv1a_of_the_name() -> None:
    # FNV-1a 32 of "a" is 0xe40c292c (the published test vector); PX4 keeps 24 bits, component 1 on top
    assert event_id_of("a") == (1 << 24) | (0xE40C292C & 0xFFFFFF)


def test_takeoff_is_raised_to_mis_takeoff_alt_and_ends_in_loiter_within_nav_mc_alt_rad() -> None:
    d = _px4()
    _cmd(d, ARM, 1)
    _cmd(d, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 2.0)  # AMSL 2.0, home 0
    assert "Using minimum takeoff altitude: 2.50 m\t" in d.texts()  # mavlink_log_critical, and an event
    switched_alt_m = None
    while d.vehicle.time_s < 20.0:
        d.run_for(0.1)
        if d.vehicle.autopilot.custom_mode() == LOITER and switched_alt_m is None:
            switched_alt_m = -d.vehicle.state.pos_ned_m[2]
    assert switched_alt_m is not None
    # commander switches one cycle after the navigator's finish at 2.5 - 0.8 m (climbing ~1 m/s)
    assert 1.7 <= switched_alt_m <= 1.7 + 0.35
    assert -d.vehicle.state.pos_ned_m[2] == pytest.approx(2.5, abs=0.15)   # it holds the target


def test_an_offboard_acked_as_the_takeoff_ends_is_undone_by_the_switch_to_loiter() -> None:
    d = _px4()
    _cmd(d, ARM, 1)
    _cmd(d, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    ap = d.vehicle.autopilot
    finished = M.MAV_LANDED_STATE_IN_AIR   # the navigator's takeoff is done, commander not yet
    while not (ap.custom_mode() == TAKEOFF and ap.landed_state(d.vehicle.state) == finished) \
            and d.vehicle.time_s < 20.0:
        d.position(0.0, 0.0, -2.5)
        d.run_for(0.02)
    assert -d.vehicle.state.pos_ned_m[2] >= 2.5 - 0.8
    d.position(0.0, 0.0, -2.5)
    _set_mode(d, OFFBOARD)
    assert d.acks(M.MAV_CMD_DO_SET_MODE)[-1] == (M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_ACCEPTED)
    _stream_setpoints(d, 0.5, 2.5)
    assert ap.custom_mode() == LOITER                 # the planned transition won
    _set_mode(d, OFFBOARD)                            # asked again, it stays
    _stream_setpoints(d, 2.0, 2.5)
    assert ap.custom_mode() == OFFBOARD


def test_an_offboard_well_before_the_takeoff_ends_stays() -> None:
    d = _px4()
    _cmd(d, ARM, 1)
    _cmd(d, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    while -d.vehicle.state.pos_ned_m[2] < 1.2 and d.vehicle.time_s < 20.0:
        d.position(0.0, 0.0, -2.0)
        d.run_for(0.05)
    _set_mode(d, OFFBOARD)
    _stream_setpoints(d, 4.0, 2.0)
    assert d.vehicle.autopilot.custom_mode() == OFFBOARD
    assert -d.vehicle.state.pos_ned_m[2] == pytest.approx(2.0, abs=0.15)


@pytest.mark.parametrize("with_position", [False, True])
def test_landing_is_where_it_is_and_drifts_about_a_metre(with_position: bool) -> None:
    """v1.14 Commander lands at the current position whatever NAV_LAND's lat/lon say."""
    d = _px4()
    _cmd(d, ARM, 1)
    _cmd(d, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    d.run_for(8.0)
    _set_mode(d, LOITER)
    d.run_for(2.0)
    start = d.vehicle.state.pos_ned_m
    if with_position:   # NAV_LAND at a point 3 m north of home: ignored
        lat, lon = ned_to_latlon(HOME[0], HOME[1], 3.0, 0.0)
        _cmd(d, M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, lat, lon, 0)
    else:
        _cmd(d, M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, 0)
    assert "Landing at current position\t" in d.texts()
    d.run_for(15.0)
    p = d.vehicle.state.pos_ned_m
    assert d.vehicle.landed
    assert math.hypot(p[0] - start[0], p[1] - start[1]) == pytest.approx(0.9, abs=0.2)


def test_px4_streams_link_node_status_and_event_sequence_beside_each_heartbeat() -> None:
    d = _px4()
    v = d.vehicle
    frames = v.advance(v.time_s + 3.0)
    ids = [f[7] | f[8] << 8 | f[9] << 16 for f in frames]
    assert ids.count(0) >= 3 and ids.count(8) == ids.count(0) == ids.count(411) == ids.count(380)
    for f in frames:
        mid = f[7] | f[8] << 8 | f[9] << 16
        if mid in foreign.FOREIGN_MESSAGES:
            assert x25crc(f[1:-2] + foreign.FOREIGN_CRC_EXTRA_BYTE[mid]) == struct.unpack("<H", f[-2:])[0]
