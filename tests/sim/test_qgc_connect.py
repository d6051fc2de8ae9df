"""QGroundControl's connect sequence, written from the protocol (pymavlink), for 10 vehicles on one
shared port over real UDP (127.0.0.1, port 0) in virtual time: per vehicle, in QGC's order,
heartbeat, AUTOPILOT_VERSION by REQUEST_MESSAGE, the full parameter download (PARAM_REQUEST_LIST,
missing indices asked again by PARAM_REQUEST_READ), mission + fence + rally download, HOME_POSITION
by REQUEST_MESSAGE. Every step must complete; the wall seconds per vehicle are printed."""

from __future__ import annotations

import asyncio
import time

from conftest import MavClient, fleet_setups
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from virtual_time import loop_clocks, run_in_virtual_time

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


def test_qgc_connect_sequence_completes_for_ten_vehicles_on_one_port() -> None:
    personalities = ["arducopter", "px4"] * (N_VEHICLES // 2)

    async def body() -> list[float]:
        async with MavClient.opened() as gcs, \
                SimFleet(fleet_setups(personalities), gcs=gcs.address, shared_port=0, clock=loop_clocks()[1]) as fleet:
            to = fleet.addresses[1]
            assert all(fleet.addresses[i + 1] == to for i in range(N_VEHICLES))  # one shared port
            return list(await asyncio.gather(*(_connect(gcs, to, i + 1, p) for i, p in enumerate(personalities))))

    walls = run_in_virtual_time(asyncio.wait_for(body(), 60.0))
    for sysid, wall_s in enumerate(walls, start=1):
        print(f"QGC connect vehicle {sysid} ({personalities[sysid - 1]}): {wall_s:.3f} s wall")
    assert len(walls) == N_VEHICLES
