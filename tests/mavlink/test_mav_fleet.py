"""Fleet records and snapshots: projection, voltage sources, slope, lost/back, roaming, reboot."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mav_helpers import PX4, VehicleEncoder

from gcs.common.geo import EARTH_RADIUS_M, GeoOrigin
from gcs.mavlink.autopilots import AutopilotKind, px4_custom_mode
from gcs.mavlink.codec import MavlinkCodec
from gcs.mavlink.messages import LandedState
from gcs.station.fleet import Fleet, VehicleSpec

ORIGIN = GeoOrigin(47.3977, 8.5456, 488.0)
SRC_A, SRC_B = ("udp", ("127.0.0.1", 14551)), ("udp", ("127.0.0.1", 14999))


def feed(fleet: Fleet, data: bytes, now_s: float, source: object = SRC_A) -> list[bool]:
    return [fleet.apply(m, source, now_s) for m in MavlinkCodec().decode(data)]


def test_global_position_projection_closed_form() -> None:
    fleet = Fleet([2, 1], ORIGIN)
    v = VehicleEncoder(2)
    lat, lon = 47.3977 + 2.0e-5, 8.5456 - 3.0e-5
    feed(fleet, v.heartbeat() + v.global_position(5000, lat, lon, relative_alt_m=2.25, vel_cm_s=(100, -50, 10)), 1.0)
    snap = fleet.snapshot(1.5)
    assert list(snap.system_ids) == [1, 2]
    row = snap.index_of(2)
    north = math.radians(round(lat * 1e7) * 1e-7 - ORIGIN.lat_deg) * EARTH_RADIUS_M
    east = math.radians(round(lon * 1e7) * 1e-7 - ORIGIN.lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(ORIGIN.lat_deg))
    np.testing.assert_allclose(snap.positions_ned_m[row], [north, east], atol=1e-6)
    assert snap.altitude_m[row] == pytest.approx(2.25)
    np.testing.assert_allclose(snap.vel_ned_m_s[row], [1.0, -0.5, 0.1])
    assert snap.has_position.tolist() == [False, True]
    assert np.all(np.isnan(snap.positions_ned_m[snap.index_of(1)]))
    assert snap.position_age_s[row] == pytest.approx(0.5) and snap.position_age_s[0] == math.inf
    assert snap.vehicle_time_s[row] == pytest.approx(5.5)
    with pytest.raises(KeyError, match="system id 9"):
        snap.index_of(9)


def test_local_position_with_configured_origin() -> None:
    fleet = Fleet([VehicleSpec(3, local_origin_ned_m=(10.0, -5.0, 0.0))], ORIGIN)
    v = VehicleEncoder(3)
    feed(fleet, v.heartbeat() + v.local_position(10, (1.0, 2.0, -3.0), (0.2, 0.1, 0.0))
         + v.global_position(10, 47.0, 8.0), 0.0)
    snap = fleet.snapshot(0.0)
    np.testing.assert_allclose(snap.positions_ned_m[0], [11.0, -3.0])
    assert snap.altitude_m[0] == pytest.approx(3.0)


def test_voltage_battery_status_preferred_sys_status_fallback() -> None:
    fleet = Fleet([1], ORIGIN, battery_stale_s=5.0)
    v = VehicleEncoder(1)
    feed(fleet, v.heartbeat() + v.sys_status(11500), 0.0)
    assert fleet.snapshot(0.0).voltages_v[0] == pytest.approx(11.5)
    assert fleet.records[1].voltage_source == "sys_status"
    feed(fleet, v.battery([3900, 3900, 3900]) + v.sys_status(11500), 1.0)
    assert fleet.snapshot(1.0).voltages_v[0] == pytest.approx(11.7)
    feed(fleet, v.battery([]), 2.0)  # BATTERY_STATUS without any valid cell: keeps 11.7
    feed(fleet, v.sys_status(11400), 3.0)
    assert fleet.snapshot(3.0).voltages_v[0] == pytest.approx(11.7)
    feed(fleet, v.sys_status(11300), 7.0)  # no battery voltage for > 5 s: fall back
    assert fleet.snapshot(7.0).voltages_v[0] == pytest.approx(11.3)
    assert fleet.snapshot(7.5).voltage_age_s[0] == pytest.approx(0.5)


def test_voltage_slope_in_vehicle_time() -> None:
    fleet = Fleet([1], ORIGIN)
    v = VehicleEncoder(1)
    feed(fleet, v.heartbeat(), 0.0)
    slope = -0.002
    for k in range(200):
        t_vehicle_ms = 100_000 + 100 * k
        # the ground receives at half the vehicle rate of time: slopes must use vehicle time
        now_s = 0.05 * k
        mv = round(12000 + slope * 1000 * (t_vehicle_ms / 1000.0 - 100.0))
        feed(fleet, v.global_position(t_vehicle_ms, 47.0, 8.0) + v.battery([mv]), now_s)
    assert fleet.snapshot(10.0).voltage_slopes_v_s[0] == pytest.approx(slope, rel=0.05)


def test_heartbeat_lost_and_back() -> None:
    fleet = Fleet([1, 2], ORIGIN, heartbeat_timeout_s=3.0)
    a, b = VehicleEncoder(1), VehicleEncoder(2)
    feed(fleet, a.heartbeat(armed=True), 0.0)
    feed(fleet, b.heartbeat(), 0.0, source=SRC_B)
    assert fleet.snapshot(0.5).alive.tolist() == [True, True]
    feed(fleet, a.heartbeat(armed=True), 2.5)
    assert fleet.watchdog(3.0) == []
    lost = fleet.watchdog(3.1)
    assert [(e.kind, e.system_id) for e in lost] == [("lost", 2)]
    snap = fleet.snapshot(3.1)
    assert snap.alive.tolist() == [True, False] and snap.heartbeat_age_s[1] == pytest.approx(3.1)
    feed(fleet, b.heartbeat(), 8.0, source=SRC_B)
    assert fleet.snapshot(8.0).alive.tolist() == [False, True]
    kinds = [(e.kind, e.system_id) for e in fleet.take_events()]
    assert kinds == [("connected", 1), ("connected", 2), ("lost", 2), ("back", 2)]


def test_roaming_rejected_unless_allowed_or_lost() -> None:
    fleet = Fleet([1], ORIGIN)
    v = VehicleEncoder(1)
    feed(fleet, v.heartbeat() + v.sys_status(12000), 0.0, source=SRC_A)
    assert feed(fleet, v.sys_status(9000), 0.5, source=SRC_B) == [False]
    assert fleet.snapshot(0.5).voltages_v[0] == pytest.approx(12.0)
    assert fleet.counters["roaming_rejected"] == 1
    assert feed(fleet, v.heartbeat(), 10.0, source=SRC_B) == [True]  # lost, so it may rebind
    assert fleet.records[1].source == SRC_B
    roaming = Fleet([1], ORIGIN, allow_roaming=True)
    feed(roaming, v.heartbeat(), 0.0, source=SRC_A)
    assert feed(roaming, v.sys_status(9000), 0.5, source=SRC_B) == [True]


def test_unknown_ids_components_and_auto_add() -> None:
    fleet = Fleet([1], ORIGIN)
    assert feed(fleet, VehicleEncoder(5).heartbeat(), 0.0) == [False]
    assert fleet.counters["unknown_system"] == 1
    gimbal = VehicleEncoder(1, component_id=154)
    feed(fleet, VehicleEncoder(1).heartbeat(custom_mode=4), 0.0)
    assert feed(fleet, gimbal.heartbeat(autopilot=8), 0.1) == [False]
    assert feed(fleet, gimbal.sys_status(5000), 0.1) == [False]
    auto = Fleet([], ORIGIN, auto_add=True)
    feed(auto, VehicleEncoder(9).heartbeat(), 0.0)
    assert list(auto.snapshot(0.0).system_ids) == [9]
    with pytest.raises(ValueError, match="duplicate"):
        auto.add(VehicleSpec(9))


def test_modes_armed_landed_and_personality() -> None:
    fleet = Fleet([1, 2], ORIGIN)
    a, b = VehicleEncoder(1), VehicleEncoder(2)
    feed(fleet, a.heartbeat(custom_mode=4, armed=True) + a.extended_sys_state(2), 0.0)
    feed(fleet, b.heartbeat(custom_mode=px4_custom_mode(4, 6), autopilot=PX4), 0.0, source=SRC_B)
    snap = fleet.snapshot(0.0)
    assert snap.mode_names == ("GUIDED", "LAND")
    assert snap.autopilot_kinds == (AutopilotKind.ARDUCOPTER, AutopilotKind.PX4)
    assert snap.armed.tolist() == [True, False]
    assert snap.landed_state.tolist() == [int(LandedState.IN_AIR), 0]
    assert snap.landed.tolist() == [False, True]  # no landed state known: disarmed counts as landed


def test_reboot_resets_slope_and_counts() -> None:
    fleet = Fleet([1], ORIGIN)
    v = VehicleEncoder(1)
    feed(fleet, v.heartbeat(), 0.0)
    feed(fleet, v.global_position(600_000, 47.0, 8.0), 0.1)
    feed(fleet, v.global_position(1_000, 47.0, 8.0), 0.2)
    assert fleet.records[1].reboots == 1
    assert [e.kind for e in fleet.take_events()] == ["connected", "reboot"]


def test_statustext_event() -> None:
    fleet = Fleet([1], ORIGIN)
    v = VehicleEncoder(1)
    feed(fleet, v.heartbeat() + v.statustext("battery swapped"), 0.0)
    events = [e for e in fleet.take_events() if e.kind == "statustext"]
    assert events and events[0].detail == "battery swapped"
