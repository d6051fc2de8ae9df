"""QGroundControl's connect sequence and a flown plan, written from the protocol (pymavlink), for 10
vehicles on one shared port over real UDP (127.0.0.1, port 0) in virtual time: per vehicle, in
QGC's order, heartbeat, AUTOPILOT_VERSION by REQUEST_MESSAGE, the full parameter download
(PARAM_REQUEST_LIST, missing indices asked again by PARAM_REQUEST_READ), mission + fence + rally
download, HOME_POSITION by REQUEST_MESSAGE; then a plan upload (ArduPilot: home as item 0) and its
flight to completion as QGC starts it (ArduPilot: GUIDED, arm, MAV_CMD_MISSION_START; PX4: Mission
mode, arm): every item reached (PX4's final return is commander's AUTO.RTL), landed at home,
disarmed. Every step must complete; the wall seconds per vehicle are printed (speed is
benchmarks/sim.py's, never asserted)."""

from __future__ import annotations

import asyncio
import math
import time

from conftest import MavClient, fleet_setups
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from virtual_time import loop_clocks, run_in_virtual_time

from vehicle_sim.geo import ned_to_latlon
from vehicle_sim.params import VehicleParams
from vehicle_sim.runner import SimFleet

M = mavlink2
N_VEHICLES = 10
PLANS = (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY)


async def _download_params(gcs: MavClient, to: tuple[str, int], sysid: int) -> dict[str, float]:
    mark = len(gcs.history)
    gcs.send(gcs.mav.param_request_list_encode(sysid, 1), to)
    first = await gcs.wait_message(sysid, "PARAM_VALUE", after=mark, timeout_s=2.0)
    count = int(first.param_count)

    def got() -> dict[int, object]:
        return {m.param_index: m for _, m in gcs.history[mark:]
                if m.get_srcSystem() == sysid and m.get_type() == "PARAM_VALUE"}

    for _attempt in range(5):
        try:
            await gcs.wait_for(lambda: len(got()) >= count, 1.0, f"{count} params of {sysid}")
            break
        except AssertionError:
            for index in set(range(count)) - set(got()):  # QGC asks again for what is missing
                gcs.send(gcs.mav.param_request_read_encode(sysid, 1, b"", index), to)
    values = got()
    assert sorted(values) == list(range(count))
    return {m.param_id: m.param_value for m in values.values()}  # type: ignore[attr-defined]


async def _download_plan(gcs: MavClient, to: tuple[str, int], sysid: int, plan: int) -> list[object]:
    mark = len(gcs.history)
    gcs.send(gcs.mav.mission_request_list_encode(sysid, 1, plan), to)
    count = await gcs.wait_message(sysid, "MISSION_COUNT", lambda m: m.mission_type == plan, 1.0, after=mark)
    items = []
    for seq in range(count.count):
        mark = len(gcs.history)
        gcs.send(gcs.mav.mission_request_int_encode(sysid, 1, seq, plan), to)
        items.append(await gcs.wait_message(sysid, "MISSION_ITEM_INT",
                                            lambda m, s=seq: m.seq == s and m.mission_type == plan, 1.0, after=mark))
    gcs.send(gcs.mav.mission_ack_encode(sysid, 1, M.MAV_MISSION_ACCEPTED, plan), to)
    return items


async def _connect(gcs: MavClient, to: tuple[str, int], sysid: int, personality: str) -> float:
    wall0 = time.perf_counter()
    await gcs.wait_message(sysid, "HEARTBEAT", after=0)
    mark = len(gcs.history)
    assert await gcs.command(to, sysid, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
    version = await gcs.wait_message(sysid, "AUTOPILOT_VERSION", timeout_s=1.0, after=mark)
    assert version.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    params = await _download_params(gcs, to, sysid)
    assert ("SYSID_THISMAV" if personality == "arducopter" else "MAV_SYS_ID") in params
    mission, fence, rally = [await _download_plan(gcs, to, sysid, plan) for plan in PLANS]
    assert len(mission) == (1 if personality == "arducopter" else 0) and fence == [] and rally == []  # home only
    mark = len(gcs.history)
    assert await gcs.command(to, sysid, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION) == 0
    home = await gcs.wait_message(sysid, "HOME_POSITION", timeout_s=1.0, after=mark)
    assert home.latitude != 0
    return time.perf_counter() - wall0


def _plan(home: VehicleParams, personality: str) -> list[object]:
    """A QGC plan around the vehicle's home: takeoff to 5 m, two waypoints (the first held 1 s), a
    2 s loiter, return to launch (ArduPilot: home first, as QGC uploads it)."""
    def item(command: int, north: float, east: float, alt: float, p1: float = 0.0) -> object:
        lat, lon = ned_to_latlon(home.home_lat_deg, home.home_lon_deg, north, east)
        return M.MAVLink_mission_item_int_message(0, 0, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command, 0, 1,
                                                  p1, 0, 0, math.nan, round(lat * 1e7), round(lon * 1e7), alt, 0)
    items = [item(M.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 5.0), item(M.MAV_CMD_NAV_WAYPOINT, 12.0, 0.0, 5.0, p1=1.0),
             item(M.MAV_CMD_NAV_LOITER_TIME, 12.0, 12.0, 6.0, p1=2.0), item(M.MAV_CMD_NAV_WAYPOINT, 0.0, 12.0, 5.0),
             item(M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0.0, 0.0, 0.0)]
    return [item(M.MAV_CMD_NAV_WAYPOINT, 0.0, 0.0, 0.0), *items] if personality == "arducopter" else items


async def _fly_plan(gcs: MavClient, to: tuple[str, int], sysid: int, personality: str, home: VehicleParams) -> float:
    """Upload the plan, start it as QGC does and wait until every item is reached and the vehicle
    is back on the ground, disarmed; the wall seconds it took."""
    wall0 = time.perf_counter()
    items = _plan(home, personality)
    assert await gcs.upload_plan(to, sysid, items) == M.MAV_MISSION_ACCEPTED
    mark = len(gcs.history)
    if personality == "arducopter":  # APMFirmwarePlugin::startMission on the ground
        assert await gcs.command(to, sysid, M.MAV_CMD_DO_SET_MODE, 1, 4) == 0  # GUIDED
        assert await gcs.command(to, sysid, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        assert await gcs.command(to, sysid, M.MAV_CMD_MISSION_START) == 0
        expected = set(range(1, len(items)))            # every item, RTL's when it has landed
    else:                                                # PX4FirmwarePlugin::startMission
        assert await gcs.command(to, sysid, M.MAV_CMD_DO_SET_MODE, 1, 4, 4) == 0  # AUTO.MISSION
        assert await gcs.command(to, sysid, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        expected = set(range(len(items) - 1))           # the return is commander's AUTO.RTL

    seen, cursor = set(), mark

    def all_reached() -> bool:  # reads each message once (the history is long)
        nonlocal cursor
        history = gcs.history
        for _, m in history[cursor:]:
            if m.get_srcSystem() == sysid and m.get_type() == "MISSION_ITEM_REACHED":
                seen.add(m.seq)
        cursor = len(history)
        return seen == expected

    await gcs.wait_for(all_reached, 120.0, f"the plan of {sysid} flown")
    await gcs.wait_message(sysid, "HEARTBEAT", lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED,
                           timeout_s=60.0)
    ext = await gcs.wait_message(sysid, "EXTENDED_SYS_STATE", timeout_s=5.0)
    assert ext.landed_state == M.MAV_LANDED_STATE_ON_GROUND
    position = await gcs.wait_message(sysid, "GLOBAL_POSITION_INT", timeout_s=5.0)
    north = math.radians(position.lat / 1e7 - home.home_lat_deg) * 6378137.0
    east = math.radians(position.lon / 1e7 - home.home_lon_deg) * 6378137.0 * math.cos(math.radians(home.home_lat_deg))
    assert math.hypot(north, east) < 1.0  # back at home
    return time.perf_counter() - wall0


async def _connect_and_fly(gcs: MavClient, to: tuple[str, int], sysid: int, personality: str,
                           home: VehicleParams) -> tuple[float, float]:
    connect_s = await _connect(gcs, to, sysid, personality)
    # What QGC asks next: its stream rates (APMFirmwarePlugin::initializeStreamRates; PX4 streams
    # its defaults), then the plan.
    if personality == "arducopter":
        for stream, hz in ((M.MAV_DATA_STREAM_EXTENDED_STATUS, 2), (M.MAV_DATA_STREAM_POSITION, 3),
                           (M.MAV_DATA_STREAM_EXTRA1, 10), (M.MAV_DATA_STREAM_EXTRA2, 10),
                           (M.MAV_DATA_STREAM_EXTRA3, 3), (M.MAV_DATA_STREAM_RC_CHANNELS, 2)):
            gcs.send(gcs.mav.request_data_stream_encode(sysid, 1, stream, hz, 1), to)
    return connect_s, await _fly_plan(gcs, to, sysid, personality, home)


def test_qgc_connect_sequence_and_a_flown_plan_complete_for_ten_vehicles_on_one_port() -> None:
    personalities = ["arducopter", "px4"] * (N_VEHICLES // 2)

    async def body() -> list[tuple[float, float]]:
        async with MavClient.opened() as gcs, \
                SimFleet(fleet_setups(personalities), gcs=gcs.address, shared_port=0, clock=loop_clocks()[1]) as fleet:
            to = fleet.addresses[1]
            assert all(fleet.addresses[i + 1] == to for i in range(N_VEHICLES))  # one shared port
            return list(await asyncio.gather(*(
                _connect_and_fly(gcs, to, i + 1, p, fleet.vehicles[i + 1].params) for i, p in enumerate(personalities))))

    walls = run_in_virtual_time(asyncio.wait_for(body(), 300.0))
    for sysid, (connect_s, fly_s) in enumerate(walls, start=1):
        print(f"QGC vehicle {sysid} ({personalities[sysid - 1]}): connect {connect_s:.3f} s, "
              f"plan upload and flight {fly_s:.3f} s wall")
    assert len(walls) == N_VEHICLES
