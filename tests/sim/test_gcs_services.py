"""What a ground station asks at connect (`vehicle_sim.gcs_services`), over real UDP (127.0.0.1,
port 0) in virtual time: PROTOCOL_VERSION, MESSAGE_INTERVAL per peer, DO_SET_HOME moving
HOME_POSITION, MAVFTP answered by a NAK at once, ARMING_CHECK, and capabilities per personality."""

from __future__ import annotations

import asyncio
import math
import struct

import pytest
from conftest import MavClient, fleet_setups
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from virtual_time import loop_clocks, run_in_virtual_time

from mavwire import foreign, x25crc
from vehicle_sim.runner import SimFleet

M = mavlink2
FTP_HEADER = struct.Struct("<HBBBBBxI")


class RawClient(MavClient):
    """A MavClient that also keeps the frames of PROTOCOL_VERSION (300), which pymavlink's dialect lacks."""

    def __init__(self) -> None:
        super().__init__()
        self.raw_300: list[bytes] = []

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        i = 0
        while i + 12 <= len(data) and data[i] == 0xFD:
            n = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
            frame = data[i:i + n]
            if frame[7] | frame[8] << 8 | frame[9] << 16 == 300:
                self.raw_300.append(frame)
            i += n
        super().datagram_received(data, addr)


def _f32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


def _run(body) -> None:
    run_in_virtual_time(asyncio.wait_for(body(), 30.0))


@pytest.mark.parametrize("personality", ["arducopter", "px4"])
def test_request_protocol_version_is_answered_with_a_valid_protocol_version_frame(personality: str) -> None:
    async def body() -> None:
        gcs = await RawClient.open()
        try:
            async with SimFleet(fleet_setups([personality]), gcs=gcs.address, clock=loop_clocks()[1]) as fleet:
                to = fleet.addresses[1]
                await gcs.wait_message(1, "HEARTBEAT")
                assert await gcs.command(to, 1, M.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1) == M.MAV_RESULT_ACCEPTED
                frame = await gcs.wait_for(lambda: gcs.raw_300[-1] if gcs.raw_300 else None, 1.0, "PROTOCOL_VERSION")
                assert x25crc(frame[1:-2] + foreign.FOREIGN_CRC_EXTRA_BYTE[300]) == struct.unpack("<H", frame[-2:])[0]
                payload = frame[10:-2].ljust(22, b"\x00")
                assert struct.unpack("<HHH", payload[:6]) == (200, 100, 200)
                assert frame[5] == 1  # from system 1
        finally:
            gcs.close()

    _run(body)


def test_get_message_interval_reports_the_rate_of_the_peer_that_asks() -> None:
    async def body() -> None:
        async with MavClient.opened() as gcs, MavClient.opened() as other, \
                SimFleet(fleet_setups(["arducopter"]), gcs=gcs.address, clock=loop_clocks()[1]) as fleet:
            to = fleet.addresses[1]
            await gcs.wait_message(1, "HEARTBEAT")
            gpi = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
            assert await gcs.command(to, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, 100_000) == M.MAV_RESULT_ACCEPTED
            other.heartbeat(to)
            assert await other.command(to, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, 250_000) == M.MAV_RESULT_ACCEPTED

            async def interval(client: MavClient, msg_id: int) -> int:
                mark = len(client.history)
                assert await client.command(to, 1, M.MAV_CMD_GET_MESSAGE_INTERVAL, msg_id) == M.MAV_RESULT_ACCEPTED
                reply = await client.wait_message(1, "MESSAGE_INTERVAL", lambda m: m.message_id == msg_id,
                                                  timeout_s=1.0, after=mark)
                return int(reply.interval_us)

            assert await interval(gcs, gpi) == 100_000
            assert await interval(other, gpi) == 250_000
            assert await interval(gcs, M.MAVLINK_MSG_ID_HEARTBEAT) == 1_000_000
            assert await interval(gcs, M.MAVLINK_MSG_ID_ATTITUDE) == -1   # streamable, not streamed
            assert await interval(gcs, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0  # cannot be streamed

    _run(body)


@pytest.mark.parametrize("personality", ["arducopter", "px4"])
def test_do_set_home_moves_home_position_and_arducopters_mission_item_0(personality: str) -> None:
    async def body() -> None:
        async with MavClient.opened() as gcs, \
                SimFleet(fleet_setups([personality]), gcs=gcs.address, clock=loop_clocks()[1]) as fleet:
            to = fleet.addresses[1]
            await gcs.wait_message(1, "HEARTBEAT")
            v = fleet.vehicles[1]
            lat0, lon0 = v.params.home_lat_deg, v.params.home_lon_deg
            mark = len(gcs.history)
            lat, lon = _f32(lat0 + 0.0001), _f32(lon0 - 0.0002)  # ~11 m north, ~15 m west; COMMAND_LONG's float32
            assert await gcs.command(to, 1, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, lat, lon, 431.5) == M.MAV_RESULT_ACCEPTED
            home = await gcs.wait_message(1, "HOME_POSITION", after=mark, timeout_s=1.0)
            assert (home.latitude, home.longitude, home.altitude) == (round(lat * 1e7), round(lon * 1e7), 431500)
            # x, y, z: the new home in local NED of the origin, checked against a flat-earth computation
            r_earth = 6_378_137.0
            assert home.x == pytest.approx(math.radians(lat - lat0) * r_earth, rel=1e-3)
            assert home.y == pytest.approx(math.radians(lon - lon0) * r_earth * math.cos(math.radians(lat0)), rel=1e-3)
            assert 10.0 < home.x < 12.0 and -16.0 < home.y < -14.0
            assert home.z == pytest.approx(v.params.home_alt_m - 431.5, abs=1e-3)
            assert await gcs.command(to, 1, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 0.0, 0.0, 0.0) == M.MAV_RESULT_DENIED
            assert await gcs.command(to, 1, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 91.0, 0.0, 0.0) == M.MAV_RESULT_DENIED
            if personality == "arducopter":
                gcs.send(gcs.mav.mission_request_list_encode(1, 1, M.MAV_MISSION_TYPE_MISSION), to)
                await gcs.wait_message(1, "MISSION_COUNT", timeout_s=1.0)
                gcs.send(gcs.mav.mission_request_int_encode(1, 1, 0, M.MAV_MISSION_TYPE_MISSION), to)
                item0 = await gcs.wait_message(1, "MISSION_ITEM_INT", timeout_s=1.0)
                assert (item0.x, item0.y, item0.z) == (round(lat * 1e7), round(lon * 1e7), pytest.approx(431.5))
            # p1 = 1: the current position (the vehicle stands at its boot home).
            mark = len(gcs.history)
            assert await gcs.command(to, 1, M.MAV_CMD_DO_SET_HOME, 1) == M.MAV_RESULT_ACCEPTED
            home = await gcs.wait_message(1, "HOME_POSITION", after=mark, timeout_s=1.0)
            assert abs(home.latitude - round(lat0 * 1e7)) <= 1 and abs(home.longitude - round(lon0 * 1e7)) <= 1
            assert abs(home.x) < 0.05 and abs(home.y) < 0.05

    _run(body)


@pytest.mark.parametrize(("opcode", "error"), [(4, 10), (3, 10), (5, 4), (0, 7), (200, 7)])
def test_mavftp_requests_are_nacked_at_once(opcode: int, error: int) -> None:
    async def body() -> None:
        async with MavClient.opened() as gcs, \
                SimFleet(fleet_setups(["arducopter"]), gcs=gcs.address, clock=loop_clocks()[1]) as fleet:
            to = fleet.addresses[1]
            await gcs.wait_message(1, "HEARTBEAT")
            loop = asyncio.get_running_loop()
            path = b"@PARAM/param.pck"
            request = FTP_HEADER.pack(41, 0, opcode, len(path), 0, 0, 0) + path
            sent_s = loop.time()
            gcs.send(gcs.mav.file_transfer_protocol_encode(0, 1, 1, list(request.ljust(251, b"\x00"))), to)
            reply = await gcs.wait_message(1, "FILE_TRANSFER_PROTOCOL", timeout_s=1.0)
            assert loop.time() - sent_s < 0.1
            assert (reply.target_system, reply.target_component) == (255, 190)
            seq, session, op, size, req_op, _burst, _off = FTP_HEADER.unpack_from(bytes(reply.payload))
            assert (seq, session, op, size, req_op) == (42, 0, 129, 1, opcode)
            assert reply.payload[12] == error

    _run(body)


def test_mavftp_reset_sessions_is_acked() -> None:
    async def body() -> None:
        async with MavClient.opened() as gcs, \
                SimFleet(fleet_setups(["px4"]), gcs=gcs.address, clock=loop_clocks()[1]) as fleet:
            to = fleet.addresses[1]
            await gcs.wait_message(1, "HEARTBEAT")
            request = FTP_HEADER.pack(7, 0, 2, 0, 0, 0, 0)
            gcs.send(gcs.mav.file_transfer_protocol_encode(0, 1, 1, list(request.ljust(251, b"\x00"))), to)
            reply = await gcs.wait_message(1, "FILE_TRANSFER_PROTOCOL", timeout_s=1.0)
            assert FTP_HEADER.unpack_from(bytes(reply.payload))[:5] == (8, 0, 128, 0, 2)

    _run(body)


def test_arming_check_is_a_parameter_and_0_skips_the_battery_voltage_check() -> None:
    async def body() -> None:
        # BATT_LOW_VOLT above a full pack: the voltage pre-arm check fails until ARMING_CHECK 0.
        params = {"firmware_params": {"BATT_LOW_VOLT": 30.0}}
        async with MavClient.opened() as gcs, \
                SimFleet(fleet_setups(["arducopter"], params=params), gcs=gcs.address, clock=loop_clocks()[1]) as fleet:
            to = fleet.addresses[1]
            await gcs.wait_message(1, "HEARTBEAT")
            gcs.send(gcs.mav.param_request_read_encode(1, 1, b"ARMING_CHECK", -1), to)
            value = await gcs.wait_message(1, "PARAM_VALUE", lambda m: m.param_id == "ARMING_CHECK", timeout_s=1.0)
            assert (value.param_value, value.param_type) == (1.0, M.MAV_PARAM_TYPE_INT32)
            assert 0 <= value.param_index < value.param_count
            assert await gcs.command(to, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) != M.MAV_RESULT_ACCEPTED
            gcs.send(gcs.mav.param_set_encode(1, 1, b"ARMING_CHECK", 0.0, M.MAV_PARAM_TYPE_INT32), to)
            await gcs.wait_message(1, "PARAM_VALUE", lambda m: m.param_id == "ARMING_CHECK" and m.param_value == 0.0,
                                   timeout_s=1.0)
            assert await gcs.command(to, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
            assert fleet.vehicles[1].armed

    _run(body)


@pytest.mark.parametrize(("personality", "encoding"), [
    ("arducopter", M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST),
    ("px4", M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)])
def test_capabilities_advertise_what_is_implemented(personality: str, encoding: int) -> None:
    async def body() -> None:
        async with MavClient.opened() as gcs, \
                SimFleet(fleet_setups([personality]), gcs=gcs.address, clock=loop_clocks()[1]) as fleet:
            to = fleet.addresses[1]
            await gcs.wait_message(1, "HEARTBEAT")
            mark = len(gcs.history)
            assert await gcs.command(to, 1, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
            caps = (await gcs.wait_message(1, "AUTOPILOT_VERSION", timeout_s=1.0, after=mark)).capabilities
            expected = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                        | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                        | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                        | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY | encoding)
            assert caps == expected
            assert not caps & M.MAV_PROTOCOL_CAPABILITY_FTP  # MAVFTP is only NAKed

    _run(body)
