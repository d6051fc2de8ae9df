"""Flying an uploaded mission (ArduCopter AUTO, PX4 AUTO.MISSION), driven with pymavlink-encoded
messages on the virtual clock: each NAV command as the firmware flies it, MISSION_ITEM_REACHED and
MISSION_CURRENT, the mission's end, MISSION_START, the refusals, MISSION_SET_CURRENT in flight and
DO_SET_HOME moving where RTL lands."""

from __future__ import annotations

import math
from typing import Any

import pytest

from vehicle_sim.driver import VehicleDriver
from vehicle_sim.geo import ned_to_latlon
from vehicle_sim.mavframe import mavlink as M
from vehicle_sim.params import VehicleParams
from vehicle_sim.vehicle import SimVehicle

HOME = (47.3977, 8.5456, 488.0)
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
AP_AUTO, PX4_MISSION = 3, (4 << 16) | (4 << 24)


def _driver(personality: str, **firmware: float) -> VehicleDriver:
    params = VehicleParams(personality=personality, home_lat_deg=HOME[0], home_lon_deg=HOME[1], home_alt_m=HOME[2],
                           firmware_params=firmware or None)
    d = VehicleDriver(SimVehicle(params, seed=3), dt_s=0.05)
    d.run_for(0.2)
    return d


def _item(command: int, north: float = 0.0, east: float = 0.0, alt: float = 0.0, p1: float = 0.0,
          p2: float = 0.0, here: bool = False) -> tuple[int, int, int, float, float, float]:
    """(command, x, y, z, p1, p2); `here`: lat/lon 0/0 (the vehicle's position)."""
    if here:
        return command, 0, 0, alt, p1, p2
    lat, lon = ned_to_latlon(HOME[0], HOME[1], north, east)
    return command, round(lat * 1e7), round(lon * 1e7), alt, p1, p2


def _upload(d: VehicleDriver, items: list[tuple[int, int, int, float, float, float]]) -> None:
    """Upload `items` (ArduCopter: after a home item 0) answering each request; ACCEPTED."""
    if d.vehicle.autopilot.personality.name == "arducopter":
        items = [_item(M.MAV_CMD_NAV_WAYPOINT), *items]
    mark = len(d.messages)
    d.send(d.enc.mission_count_encode(1, 1, len(items), 0))
    sent = 0
    for _ in range(400):
        d.step()
        news = d.messages[mark:]
        acks = [m for m in news if m.get_type() == "MISSION_ACK"]
        if acks:
            assert acks[-1].type == M.MAV_MISSION_ACCEPTED
            return
        asked = [m.seq for m in news if m.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT")]
        if len(asked) > sent:
            seq = asked[-1]
            cmd, x, y, z, p1, p2 = items[seq]
            d.send(d.enc.mission_item_int_encode(1, 1, seq, REL, cmd, 0, 1, p1, p2, 0, 0, x, y, z, 0))
            sent = len(asked)
    raise AssertionError("no MISSION_ACK")


def _reached(d: VehicleDriver, mark: int = 0) -> list[int]:
    return [m.seq for m in d.messages[mark:] if m.get_type() == "MISSION_ITEM_REACHED"]


def _run_until(d: VehicleDriver, condition: Any, limit_s: float) -> None:
    end = d.now_s + limit_s
    while not condition():
        assert d.now_s < end, "condition not met in time"
        d.step()


def _start(d: VehicleDriver) -> None:
    """QGC's start: ArduCopter GUIDED, arm, MISSION_START; PX4 AUTO.MISSION, arm."""
    if d.vehicle.autopilot.personality.name == "arducopter":
        d.command(M.MAV_CMD_DO_SET_MODE, 1, 4)
        d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        d.command(M.MAV_CMD_MISSION_START)
    else:
        d.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 4)
        d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.run_for(0.2)
    assert all(result == M.MAV_RESULT_ACCEPTED for _, result in d.acks()), d.acks()


def _north_east(d: VehicleDriver) -> tuple[float, float]:
    p = d.vehicle.state.pos_ned_m
    return p[0], p[1]


def test_arducopter_flies_takeoff_waypoint_loiter_and_land_as_mode_auto_does() -> None:
    d = _driver("arducopter")
    _upload(d, [_item(M.MAV_CMD_NAV_TAKEOFF, alt=6.0), _item(M.MAV_CMD_NAV_WAYPOINT, 15.0, 0.0, 6.0, p1=2.0),
                _item(M.MAV_CMD_NAV_LOITER_TIME, 15.0, 10.0, 8.0, p1=3.0), _item(M.MAV_CMD_NAV_LAND, 5.0, 10.0)])
    assert d.vehicle.autopilot.mission.current_fields(False) == (0, 4, M.MISSION_STATE_NOT_STARTED, 0)
    _start(d)
    assert d.vehicle.mode_name == "AUTO"
    _run_until(d, lambda: _reached(d) == [1], 20.0)
    assert -d.vehicle.state.pos_ned_m[2] == pytest.approx(6.0, abs=0.15)  # the takeoff's altitude
    # WAYPOINT: reached within WPNAV_RADIUS (2 m, 3D), then held param1 = 2 s before it counts.
    _run_until(d, lambda: math.dist(_north_east(d), (15.0, 0.0)) <= 2.0, 20.0)
    t_in = d.now_s
    _run_until(d, lambda: _reached(d) == [1, 2], 10.0)
    assert d.now_s - t_in == pytest.approx(2.0, abs=0.3)
    assert "Reached command #2" in d.texts()
    _run_until(d, lambda: _reached(d) == [1, 2, 3], 20.0)
    assert math.dist(_north_east(d), (15.0, 10.0)) < 2.0 and "Reached command #3" in d.texts()
    fields = d.vehicle.autopilot.mission.current_fields(True)
    assert fields == (4, 4, M.MISSION_STATE_ACTIVE, 1)
    # NAV_LAND with a lat/lon: there at the current altitude first, then down; the touchdown
    # disarms, reports nothing, and the disarm resets the mission to its first item.
    _run_until(d, lambda: d.vehicle.autopilot.is_landing(), 20.0)
    assert math.dist(_north_east(d), (5.0, 10.0)) < 2.0 and -d.vehicle.state.pos_ned_m[2] > 7.0
    _run_until(d, lambda: not d.vehicle.armed, 30.0)
    assert d.vehicle.landed and math.dist(_north_east(d), (5.0, 10.0)) < 2.0
    assert _reached(d) == [1, 2, 3] and d.vehicle.mode_name == "AUTO"
    assert d.vehicle.autopilot.mission.wire_seq == 1  # still running, back at its first item


def test_arducopter_mission_ending_in_the_air_holds_in_auto_and_rtl_lands_at_the_set_home() -> None:
    d = _driver("arducopter")
    _upload(d, [_item(M.MAV_CMD_NAV_TAKEOFF, alt=4.0), _item(M.MAV_CMD_NAV_WAYPOINT, 8.0, -6.0, 4.0)])
    _start(d)
    _run_until(d, lambda: _reached(d) == [1, 2], 30.0)
    mission = d.vehicle.autopilot.mission
    assert mission.state == M.MISSION_STATE_COMPLETE and d.vehicle.mode_name == "AUTO"
    d.run_for(5.0)
    assert math.dist(_north_east(d), (8.0, -6.0)) < 2.5 and d.vehicle.armed  # holding
    # DO_SET_HOME 20 m east of the boot origin: RTL returns there.
    lat, lon = ned_to_latlon(HOME[0], HOME[1], 0.0, 20.0)
    d.command(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, lat, lon, HOME[2])
    d.command(M.MAV_CMD_DO_SET_MODE, 1, 6)
    _run_until(d, lambda: not d.vehicle.armed, 90.0)
    assert math.dist(_north_east(d), (0.0, 20.0)) < 0.5


def test_arducopter_auto_entered_on_the_ground_waits_for_auto_armed_unless_auto_options() -> None:
    d = _driver("arducopter")
    d.command(M.MAV_CMD_DO_SET_MODE, 1, AP_AUTO)
    d.run_for(0.2)
    assert d.acks(M.MAV_CMD_DO_SET_MODE)[-1][1] == M.MAV_RESULT_FAILED  # no mission
    assert "Mode change to AUTO failed: init failed" in d.texts()
    _upload(d, [_item(M.MAV_CMD_NAV_WAYPOINT, 5.0, 0.0, 5.0)])
    d.command(M.MAV_CMD_DO_SET_MODE, 1, 4)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.command(M.MAV_CMD_DO_SET_MODE, 1, AP_AUTO)
    d.run_for(0.2)
    assert d.acks(M.MAV_CMD_DO_SET_MODE)[-1][1] == M.MAV_RESULT_FAILED
    assert "Auto: Missing Takeoff Cmd" in d.texts()

    for auto_options, flies in ((0, False), (2, True)):
        d = _driver("arducopter", AUTO_OPTIONS=auto_options, DISARM_DELAY=5)
        _upload(d, [_item(M.MAV_CMD_NAV_TAKEOFF, alt=3.0), _item(M.MAV_CMD_NAV_WAYPOINT, 5.0, 0.0, 3.0)])
        d.command(M.MAV_CMD_DO_SET_MODE, 1, 4)
        d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        d.command(M.MAV_CMD_DO_SET_MODE, 1, AP_AUTO)  # a mode change, not MISSION_START
        d.run_for(8.0)
        assert d.vehicle.mode_name == "AUTO"
        if flies:
            assert _reached(d)[:1] == [1] and d.vehicle.armed
        else:  # not auto armed, no throttle stick: idle on the ground until DISARM_DELAY disarms
            assert _reached(d) == [] and not d.vehicle.armed and d.vehicle.landed
    # Do commands before the takeoff are skipped by starts_with_takeoff_cmd: MISSION_START flies.
    d = _driver("arducopter")
    _upload(d, [_item(M.MAV_CMD_DO_CHANGE_SPEED, here=True, p2=3.0), _item(M.MAV_CMD_NAV_TAKEOFF, alt=3.0)])
    _start(d)
    _run_until(d, lambda: _reached(d) == [1, 2], 10.0)
    assert d.vehicle.autopilot.settings["speed_xy_m_s"] == 3.0 and -d.vehicle.state.pos_ned_m[2] > 2.8
    d = _driver("arducopter")
    _upload(d, [_item(M.MAV_CMD_NAV_TAKEOFF, alt=3.0)])
    d.command(M.MAV_CMD_DO_SET_MODE, 1, AP_AUTO)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)  # AUTO_OPTIONS bit 0 unset: not armable
    d.run_for(0.2)
    assert d.acks(M.MAV_CMD_COMPONENT_ARM_DISARM)[-1][1] == M.MAV_RESULT_FAILED
    assert "Arm: Mode not armable" in d.texts()


def test_arducopter_mission_set_current_in_flight_jumps_to_that_item() -> None:
    d = _driver("arducopter")
    _upload(d, [_item(M.MAV_CMD_NAV_TAKEOFF, alt=4.0), _item(M.MAV_CMD_NAV_WAYPOINT, 30.0, 0.0, 4.0),
                _item(M.MAV_CMD_NAV_WAYPOINT, 30.0, 30.0, 4.0), _item(M.MAV_CMD_NAV_WAYPOINT, 0.0, -10.0, 4.0)])
    _start(d)
    _run_until(d, lambda: _reached(d) == [1], 20.0)
    d.run_for(1.0)
    d.send(d.enc.mission_set_current_encode(1, 1, 4))
    d.run_for(0.1)
    assert d.last("MISSION_CURRENT").seq == 4
    _run_until(d, lambda: len(_reached(d)) == 2, 30.0)
    assert _reached(d) == [1, 4] and math.dist(_north_east(d), (0.0, -10.0)) < 2.0


def test_px4_flies_its_mission_with_an_inserted_takeoff_and_loiters_at_the_end() -> None:
    d = _driver("px4")
    takeoff_m = d.vehicle.autopilot.settings["takeoff_alt_m"]
    # The first waypoint lower than MIS_TAKEOFF_ALT: PX4 climbs to MIS_TAKEOFF_ALT first.
    _upload(d, [_item(M.MAV_CMD_NAV_WAYPOINT, 12.0, 0.0, 1.0), _item(M.MAV_CMD_NAV_WAYPOINT, 12.0, 12.0, 4.0, p2=5.0),
                _item(M.MAV_CMD_NAV_LOITER_TIME, 0.0, 12.0, 4.0, p1=2.0)])
    _start(d)
    assert d.vehicle.mode_name == "AUTO.MISSION" and "Executing Mission" in d.texts()
    assert f"Takeoff to {takeoff_m:.1f} meters above home" in d.texts()
    _run_until(d, lambda: d.vehicle.autopilot.nav_busy() is False and -d.vehicle.state.pos_ned_m[2] > 1.5, 20.0)
    assert -d.vehicle.state.pos_ned_m[2] == pytest.approx(takeoff_m, abs=0.9)
    assert _reached(d) == []  # the inserted takeoff is not an item
    _run_until(d, lambda: 0 in _reached(d), 20.0)
    # The second waypoint's own acceptance radius (param2 = 5 m): reached 5 m out, not 2 m.
    _run_until(d, lambda: 1 in _reached(d), 20.0)
    assert 2.5 < math.dist(_north_east(d), (12.0, 12.0)) <= 5.0
    _run_until(d, lambda: "Mission finished, loitering" in d.texts(), 30.0)
    assert set(_reached(d)) == {0, 1, 2} and d.vehicle.mode_name == "AUTO.LOITER"
    d.run_for(4.0)
    assert math.dist(_north_east(d), (0.0, 12.0)) < 2.0 and d.vehicle.armed
    # MISSION_CURRENT (seq only) at 10 Hz, the last reached item repeated 10 more times.
    assert sum(1 for m in d.messages if m.get_type() == "MISSION_ITEM_REACHED" and m.seq == 2) == 11
    assert d.last("MISSION_CURRENT").seq == 2 and d.last("MISSION_CURRENT").total == 0


def test_px4_mission_landing_and_return_leave_it_as_commander_does() -> None:
    d = _driver("px4")
    _upload(d, [_item(M.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 5.0), _item(M.MAV_CMD_NAV_LAND, 10.0, 0.0)])
    _start(d)
    _run_until(d, lambda: not d.vehicle.armed, 60.0)
    assert "Mission finished, landed" in d.texts() and set(_reached(d)) == {0, 1}
    drift = d.vehicle.autopilot.settings["land_drift_m"]
    assert math.dist(_north_east(d), (10.0, 0.0)) == pytest.approx(drift, abs=0.3)
    d = _driver("px4")
    lat, lon = ned_to_latlon(HOME[0], HOME[1], -10.0, 0.0)
    d.command(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, lat, lon, HOME[2])
    _upload(d, [_item(M.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 5.0), _item(M.MAV_CMD_NAV_RETURN_TO_LAUNCH, here=True)])
    _start(d)
    _run_until(d, lambda: d.vehicle.mode_name == "AUTO.RTL", 30.0)
    assert set(_reached(d)) == {0}  # the return is commander's, not the mission's
    _run_until(d, lambda: not d.vehicle.armed, 90.0)
    assert math.dist(_north_east(d), (-10.0, 0.0)) < 0.5  # at the home DO_SET_HOME set


def test_px4_refuses_mission_mode_and_mission_start_without_a_mission() -> None:
    d = _driver("px4")
    d.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 4)
    d.command(M.MAV_CMD_MISSION_START)
    d.run_for(0.2)
    assert d.acks() == [(M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_TEMPORARILY_REJECTED),
                        (M.MAV_CMD_MISSION_START, M.MAV_RESULT_DENIED)]
    assert "Switching to Mission is currently not available" in d.texts()
    assert "Mission start denied! No valid mission" in d.texts()
    # With a mission, MISSION_START switches to AUTO.MISSION and arms (PX4's Commander).
    _upload(d, [_item(M.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 4.0)])
    d.command(M.MAV_CMD_MISSION_START)
    d.run_for(0.2)
    assert d.acks(M.MAV_CMD_MISSION_START)[-1][1] == M.MAV_RESULT_ACCEPTED
    assert d.vehicle.armed and d.vehicle.mode_name == "AUTO.MISSION"
    assert d.vehicle.autopilot.custom_mode() == PX4_MISSION
