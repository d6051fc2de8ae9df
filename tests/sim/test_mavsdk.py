"""MAVSDK (the native `mavsdk` 4.x binding, asyncio API) flies the simulated vehicles over UDP.

MAVSDK cannot bind port 0 (`udpin://127.0.0.1:0` is CONNECTION_URL_INVALID), so each test picks a
free port by binding port 0, reading it and closing the socket, then hands that port to MAVSDK
(`udpin://127.0.0.1:PORT`) and to the simulator as the ground station address. The simulator's own
sockets stay on port 0.

On the real clock (``realtime``): MAVSDK runs its own threads and timers, which a virtual-time
loop cannot hold back.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import AsyncIterator, Callable
from typing import Any, TypeVar

import pytest
from conftest import fleet_setups, free_udp_port
from mavsdk.asyncio import Autopilot, ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from vehicle_sim.fleet_config import EARTH_RADIUS_M
from vehicle_sim.runner import SimFleet

T = TypeVar("T")
SPEEDUP = 2.0  # MAVSDK streams offboard setpoints at 20 Hz real: 10 Hz vehicle time, above PX4's 2 Hz

pytestmark = pytest.mark.realtime


async def first(stream: AsyncIterator[T], condition: Callable[[T], bool], timeout_s: float = 15.0) -> T:
    """The first item of a MAVSDK subscription that satisfies `condition`."""

    async def scan() -> T:
        async for item in stream:
            if condition(item):
                return item
        raise AssertionError("stream ended")

    try:
        return await asyncio.wait_for(scan(), timeout_s)
    finally:
        await stream.aclose()  # type: ignore[attr-defined]


def _north_east_m(lat_deg: float, lon_deg: float, lat0_deg: float, lon0_deg: float) -> tuple[float, float]:
    north = math.radians(lat_deg - lat0_deg) * EARTH_RADIUS_M
    east = math.radians(lon_deg - lon0_deg) * EARTH_RADIUS_M * math.cos(math.radians(lat0_deg))
    return north, east


def _mavsdk() -> Mavsdk:
    return Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))


def _destroy(*plugins: Any) -> None:
    """Release plugins here, before Mavsdk is destroyed. Left to the GC, a plugin's __del__ can run
    in an executor thread (its last reference is a run_in_executor lambda) while Mavsdk.destroy()
    runs in this one, and libmavsdk aborts the process."""
    for plugin in plugins:
        plugin.destroy()


async def _fly_offboard(system: Any, personality: str) -> None:
    telemetry, action, offboard = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
    try:
        await _fly_offboard_with(telemetry, action, offboard)
    finally:
        _destroy(telemetry, action, offboard)


async def _fly_offboard_with(telemetry: Any, action: Any, offboard: Any) -> None:
    await telemetry.set_rate_position(10.0)
    await telemetry.set_rate_battery(5.0)
    start = await first(telemetry.subscribe_position(), lambda p: not math.isnan(p.latitude_deg))
    assert start.relative_altitude_m == pytest.approx(0.0, abs=0.2)
    battery = await first(telemetry.subscribe_battery(), lambda b: not math.isnan(b.voltage_v))
    assert 12.0 < battery.voltage_v < 12.7
    assert 90.0 <= battery.remaining_percent <= 100.0

    await action.set_takeoff_altitude(2.0)
    await action.arm()
    await first(telemetry.subscribe_armed(), bool)
    await action.takeoff()
    await first(telemetry.subscribe_position(), lambda p: p.relative_altitude_m >= 1.6, timeout_s=20.0)

    await offboard.set_velocity_ned(VelocityNedYaw(1.0, 0.0, 0.0, 0.0))
    await offboard.start()
    assert await offboard.is_active()
    origin = await first(telemetry.subscribe_position(), lambda p: True)
    moved = await first(
        telemetry.subscribe_position(),
        lambda p: _north_east_m(p.latitude_deg, p.longitude_deg, origin.latitude_deg, origin.longitude_deg)[0] >= 2.0,
        timeout_s=20.0)
    north_m, east_m = _north_east_m(moved.latitude_deg, moved.longitude_deg, origin.latitude_deg, origin.longitude_deg)
    assert abs(east_m) < 0.3 and moved.relative_altitude_m == pytest.approx(2.0, abs=0.4)

    await offboard.set_velocity_ned(VelocityNedYaw(0.0, -1.0, 0.0, 0.0))
    turn = await first(telemetry.subscribe_position(), lambda p: True)
    await first(
        telemetry.subscribe_position(),
        lambda p: _north_east_m(p.latitude_deg, p.longitude_deg, turn.latitude_deg, turn.longitude_deg)[1] <= -1.5,
        timeout_s=20.0)

    await offboard.stop()
    await action.land()
    await first(telemetry.subscribe_armed(), lambda armed: not armed, timeout_s=30.0)
    landed = await telemetry.position()
    assert landed.relative_altitude_m < 0.2


@pytest.mark.parametrize("personality", ["arducopter", "px4"])
def test_mavsdk_reads_telemetry_arms_and_flies_offboard(personality: str) -> None:
    async def body() -> None:
        port = free_udp_port()  # MAVSDK needs a fixed port: bind 0, read it, close, pass it on
        async with _mavsdk() as mavsdk:
            await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            fleet = SimFleet(fleet_setups([personality]), gcs=("127.0.0.1", port), speedup=SPEEDUP)
            async with fleet:
                system = await mavsdk.first_autopilot(timeout_s=10.0)
                assert system is not None, "MAVSDK did not discover the simulated autopilot"
                assert await system.get_system_id() == 1
                expected = Autopilot.ARDUPILOT if personality == "arducopter" else Autopilot.PX4
                assert await system.autopilot_type() == expected
                await _fly_offboard(system, personality)

    asyncio.run(asyncio.wait_for(body(), 80.0))


def test_mavsdk_tells_vehicles_on_one_port_apart_by_system_id() -> None:
    async def body() -> None:
        port = free_udp_port()  # see the module docstring
        async with _mavsdk() as mavsdk:
            await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            fleet = SimFleet(fleet_setups(["arducopter", "px4", "arducopter"]), gcs=("127.0.0.1", port),
                             shared_port=0, speedup=SPEEDUP)
            async with fleet:
                systems: dict[int, Any] = {}

                async def discover() -> None:
                    while len(systems) < 3:
                        for system in await mavsdk.get_systems():
                            if await system.has_autopilot():
                                systems[await system.get_system_id()] = system
                        if len(systems) < 3:
                            await first(mavsdk.on_new_system(), lambda _: True, timeout_s=10.0)

                await asyncio.wait_for(discover(), 15.0)
                assert set(systems) == {1, 2, 3}
                telemetry = {sid: TelemetryAsync(s) for sid, s in systems.items()}
                action = ActionAsync(systems[2])
                try:
                    await _check_three_apart(fleet, telemetry, action)
                finally:
                    _destroy(action, *telemetry.values())

    asyncio.run(asyncio.wait_for(body(), 60.0))


async def _check_three_apart(fleet: SimFleet, telemetry: dict[int, Any], action: Any) -> None:
    """Vehicle 2 arms on the shared port; 1 and 3 ignore it; MAVSDK sees three vehicles apart."""
    for t in telemetry.values():
        await t.set_rate_position(5.0)  # ArduCopter streams nothing unless asked
    await action.arm()
    await first(telemetry[2].subscribe_armed(), bool)
    # The others received the same datagram on the shared port and ignored it.
    for sid in (1, 3):
        assert not await first(telemetry[sid].subscribe_armed(), lambda _: True)
    assert fleet.vehicles[2] is not fleet.vehicles[1]
    positions = {sid: await first(t.subscribe_position(), lambda p: not math.isnan(p.longitude_deg))
                 for sid, t in telemetry.items()}
    # Homes are 2 m apart eastwards (fleet_setups): MAVSDK sees three different vehicles.
    east_1 = _north_east_m(positions[1].latitude_deg, positions[1].longitude_deg,
                           positions[2].latitude_deg, positions[2].longitude_deg)[1]
    assert east_1 == pytest.approx(-2.0, abs=0.3)


def _fence_square(lat0_deg: float, lon0_deg: float, half_m: float) -> list[Any]:
    """A square polygon inclusion fence around (lat0, lon0) as MAVSDK raw items (MISSION_ITEM_INT)."""
    from mavsdk.plugins.mission_raw import MissionItem

    items = []
    for seq, (north, east) in enumerate(((-half_m, -half_m), (-half_m, half_m), (half_m, half_m), (half_m, -half_m))):
        lat = lat0_deg + math.degrees(north / EARTH_RADIUS_M)
        lon = lon0_deg + math.degrees(east / (EARTH_RADIUS_M * math.cos(math.radians(lat0_deg))))
        items.append(MissionItem(seq, 5, 5001, 0, 1, 4.0, 0.0, 0.0, 0.0, round(lat * 1e7), round(lon * 1e7), 0.0, 1))
    return items


@pytest.mark.parametrize("personality", ["arducopter", "px4"])
def test_mavsdk_mission_raw_uploads_and_downloads_a_fence(personality: str) -> None:
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

    async def body() -> None:
        port = free_udp_port()  # see the module docstring
        async with _mavsdk() as mavsdk:
            await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            setups = fleet_setups([personality])
            fleet = SimFleet(setups, gcs=("127.0.0.1", port), speedup=SPEEDUP)
            async with fleet:
                system = await mavsdk.first_autopilot(timeout_s=10.0)
                assert system is not None
                mission_raw = MissionRawAsync(system)
                try:
                    home = setups[0].params
                    items = _fence_square(home.home_lat_deg, home.home_lon_deg, 20.0)
                    await mission_raw.upload_geofence(items)
                    got = await mission_raw.download_geofence()
                    key = [(i.seq, i.frame, i.command, i.param1, i.x, i.y) for i in items]
                    assert [(i.seq, i.frame, i.command, i.param1, i.x, i.y) for i in got] == key
                    plan = fleet.vehicles[1].failsafes.fence_plan
                    assert plan is not None and len(plan.inclusion_polygons) == 1
                    # A mission (ArduPilot's item 0 is home) up, down and cleared by MISSION_CLEAR_ALL.
                    wp = _fence_square(home.home_lat_deg, home.home_lon_deg, 10.0)
                    for item in wp:
                        item.command, item.frame, item.param1, item.z, item.mission_type = 16, 6, 0.0, 5.0, 0
                    wp[0].current = 1                                 # MAVSDK wants one current item
                    await mission_raw.upload_mission(wp)
                    down = await mission_raw.download_mission()
                    first = 1 if personality == "arducopter" else 0   # ArduPilot's home replaces item 0
                    assert [(i.seq, i.x, i.y, i.z) for i in down][first:] == [(i.seq, i.x, i.y, i.z) for i in wp][first:]
                    await mission_raw.clear_mission()
                    assert len(await mission_raw.download_mission()) == first
                finally:
                    _destroy(mission_raw)

    asyncio.run(asyncio.wait_for(body(), 60.0))


MISSION_SPEEDUP = 4.0  # no setpoint stream to keep up: the mission flies on its own


async def _ask_ardupilot_streams(system: Any) -> None:
    """ArduCopter 4.5 streams nothing but HEARTBEAT until asked (its SRn_ defaults are 0,
    ArduCopter/GCS_Mavlink.cpp) and MAVSDK does not ask: ask as MAVProxy and QGC do,
    REQUEST_DATA_STREAM(ALL, 2 Hz), through MAVSDK's own MavlinkDirect."""
    import json

    from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
    from mavsdk.plugins.mavlink_direct import MavlinkMessage

    direct = MavlinkDirectAsync(system)
    try:
        fields = {"target_system": 1, "target_component": 1, "req_stream_id": 0, "req_message_rate": 2, "start_stop": 1}
        await direct.send_message(MavlinkMessage(message_name="REQUEST_DATA_STREAM", system_id=245, component_id=190,
                                                 target_system_id=1, target_component_id=1,
                                                 fields_json=json.dumps(fields)))
    finally:
        _destroy(direct)


@pytest.mark.parametrize("personality", ["arducopter", "px4"])
def test_mavsdk_health_all_ok_on_a_fresh_vehicle(personality: str) -> None:
    """PX4 streams its defaults and is healthy unasked; ArduCopter once its streams are asked for."""
    async def body() -> None:
        port = free_udp_port()  # see the module docstring
        async with _mavsdk() as mavsdk:
            await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            async with SimFleet(fleet_setups([personality]), gcs=("127.0.0.1", port), speedup=SPEEDUP):
                system = await mavsdk.first_autopilot(timeout_s=10.0)
                assert system is not None
                telemetry = TelemetryAsync(system)
                try:
                    if personality == "arducopter":
                        await asyncio.sleep(3.0)
                        assert not await telemetry.health_all_ok()  # HEARTBEAT alone tells nothing
                        await _ask_ardupilot_streams(system)
                    assert await first(telemetry.subscribe_health_all_ok(), bool, timeout_s=20.0)
                    health = await telemetry.health()
                    assert health.is_armable and health.is_global_position_ok and health.is_home_position_ok
                finally:
                    _destroy(telemetry)

    asyncio.run(asyncio.wait_for(body(), 60.0))


def _mission_plan(lat0_deg: float, lon0_deg: float, personality: str) -> Any:
    """Takeoff to 4 m at home, two waypoints 8 m out (the second held 1 s), then down: PX4 lands at
    the second (NAV_LAND, reported reached once landed); ArduCopter returns home (its NAV_LAND
    disarms without MISSION_ITEM_REACHED, so MAVSDK would never see the end; its RTL is reported).
    ArduPilot takes the first uploaded item as home, and MAVSDK's Mission plugin does not add one
    (mavlink/MAVSDK-Python#703): a placeholder at home comes first, as ArduPilot users do."""
    from mavsdk.plugins.mission import MissionItem, MissionPlan

    def at(north: float, east: float, action: Any = None, loiter_s: float | None = None, speed: float = 4.0) -> Any:
        lat = lat0_deg + math.degrees(north / EARTH_RADIUS_M)
        lon = lon0_deg + math.degrees(east / (EARTH_RADIUS_M * math.cos(math.radians(lat0_deg))))
        return MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=4.0, speed_m_s=speed,
                           is_fly_through=False, loiter_time_s=loiter_s, acceptance_radius_m=1.0,
                           vehicle_action=action)

    items = [at(0.0, 0.0, MissionItem.VehicleAction.TAKEOFF), at(8.0, 0.0), at(8.0, 8.0, loiter_s=1.0)]
    if personality == "arducopter":
        return MissionPlan([at(0.0, 0.0, speed=math.nan), *items])
    return MissionPlan([*items, at(8.0, 8.0, MissionItem.VehicleAction.LAND)])


@pytest.mark.parametrize("personality", ["arducopter", "px4"])
def test_mavsdk_mission_uploads_starts_and_progresses_to_the_end(personality: str) -> None:
    from mavsdk.asyncio.plugins.mission import MissionAsync
    from mavsdk.asyncio.plugins.param import ParamAsync

    async def body() -> None:
        port = free_udp_port()  # see the module docstring
        async with _mavsdk() as mavsdk:
            await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            setups = fleet_setups([personality])
            async with SimFleet(setups, gcs=("127.0.0.1", port), speedup=MISSION_SPEEDUP) as fleet:
                system = await mavsdk.first_autopilot(timeout_s=10.0)
                assert system is not None
                mission, action, telemetry, param = (MissionAsync(system), ActionAsync(system),
                                                     TelemetryAsync(system), ParamAsync(system))
                try:
                    if personality == "arducopter":
                        await _ask_ardupilot_streams(system)  # MISSION_CURRENT is in EXTENDED_STATUS
                        # No throttle stick: ArduCopter takes off in AUTO only with AUTO_OPTIONS bit 1.
                        await param.set_param_int("AUTO_OPTIONS", 2)
                    home = setups[0].params
                    plan = _mission_plan(home.home_lat_deg, home.home_lon_deg, personality)
                    await mission.set_return_to_launch_after_mission(personality == "arducopter")
                    await mission.upload_mission(plan)
                    assert await first(telemetry.subscribe_health_all_ok(), bool, timeout_s=20.0)
                    await action.arm()
                    await mission.start_mission()
                    progress = await first(mission.subscribe_mission_progress(),
                                           lambda p: p.total > 0 and p.current == p.total, timeout_s=60.0)
                    assert progress.total == len(plan.mission_items)
                    assert await mission.is_mission_finished()
                    await first(telemetry.subscribe_armed(), lambda armed: not armed, timeout_s=30.0)
                    vehicle = fleet.vehicles[1]
                    p = vehicle.state.pos_ned_m
                    end = (0.0, 0.0) if personality == "arducopter" else (8.0, 8.0)
                    assert vehicle.landed and math.hypot(p[0] - end[0], p[1] - end[1]) < 2.0
                finally:
                    _destroy(mission, action, telemetry, param)

    asyncio.run(asyncio.wait_for(body(), 120.0))
