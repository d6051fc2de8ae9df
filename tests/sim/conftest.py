"""Helpers for the simulator's UDP tests: a small asyncio ground station built on pymavlink's codec.

`MavClient` binds 127.0.0.1 port 0 (the OS picks a free port; `address` tells which), parses
every datagram with pymavlink's MAVLink 2 parser (ardupilotmega dialect, a superset of common),
keeps the messages per vehicle, and waits for conditions with a timeout instead of sleeping. Its
times are the event loop's (`loop.time()`): vehicle seconds on a `virtual_time` loop beside a fleet
on `loop_clocks()`, real seconds on an ordinary loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
from collections import defaultdict
from collections.abc import AsyncIterator, Callable
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from vehicle_sim.fleet import VehicleSetup, setups_from_config
from vehicle_sim.fleet_config import parse_fleet_config

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = 190
VELOCITY_ONLY_MASK = 0x0DC7  # SPEC §7: velocity only, yaw and yaw rate ignored
MAV_FRAME_LOCAL_NED = 1

ARDUCOPTER_MODES = {"STABILIZE": 0, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9, "BRAKE": 17}
PX4_OFFBOARD = 6 << 16
PX4_AUTO_LOITER = (4 << 16) | (3 << 24)
PX4_AUTO_LAND = (4 << 16) | (6 << 24)
PX4_AUTO_TAKEOFF = (4 << 16) | (2 << 24)


ORIGIN = {"lat_deg": 47.3977, "lon_deg": 8.5456, "alt_m": 0.0}


def fleet_setups(personalities: list[str], faults: list[dict] | None = None,
                 params: dict | None = None, seed: int = 1) -> list[VehicleSetup]:
    """Vehicles 1..N with the given personalities, homes 2 m apart, built through the fleet YAML path."""
    vehicles = []
    for index, personality in enumerate(personalities):
        vehicle: dict[str, Any] = {"system_id": index + 1, "personality": personality,
                                   "home": {"ned_m": [0.0, 2.0 * index]}}
        if faults is not None and faults[index]:
            vehicle["faults"] = faults[index]
        if params:
            vehicle["params"] = params
        vehicles.append(vehicle)
    return setups_from_config(parse_fleet_config({"origin": ORIGIN, "seed": seed, "vehicles": vehicles}))


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A port that was free a moment ago: bind port 0, read the port, close the socket."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


class MavClient(asyncio.DatagramProtocol):
    """A minimal ground station on one UDP socket."""

    def __init__(self) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=GCS_SYSTEM_ID, srcComponent=GCS_COMPONENT_ID)
        self.mav.robust_parsing = True
        self.transport: asyncio.DatagramTransport | None = None
        self.messages: dict[int, dict[str, Any]] = defaultdict(dict)  # sysid -> type -> last message
        self.history: list[tuple[float, Any]] = []  # (arrival time on the loop's clock, message)
        self.sources: dict[int, tuple[str, int]] = {}  # sysid -> address its datagrams come from
        self.raw_datagrams = 0
        self._changed = asyncio.Event()

    @classmethod
    async def open(cls, host: str = "127.0.0.1", port: int = 0) -> MavClient:
        loop = asyncio.get_running_loop()
        client = cls()
        await loop.create_datagram_endpoint(lambda: client, local_addr=(host, port))
        return client

    @classmethod
    @contextlib.asynccontextmanager
    async def opened(cls, host: str = "127.0.0.1", port: int = 0) -> AsyncIterator[MavClient]:
        """`open`, and close the socket however the block ends (a test that fails or times out
        must not leave it to the garbage collector: a ResourceWarning would fail a later test)."""
        client = await cls.open(host, port)
        try:
            yield client
        finally:
            client.close()

    @property
    def address(self) -> tuple[str, int]:
        assert self.transport is not None
        host, port = self.transport.get_extra_info("sockname")[:2]
        return host, port

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()

    # -- receiving

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.raw_datagrams += 1
        for msg in self.mav.parse_buffer(data) or []:
            if msg.get_type() == "BAD_DATA" or msg.get_type().startswith("UNKNOWN_"):
                continue  # UNKNOWN_<id>: PX4's messages pymavlink's dialect lacks (no header kept)
            sysid = msg.get_srcSystem()
            self.messages[sysid][msg.get_type()] = msg
            self.sources[sysid] = addr
            self.history.append((self._now(), msg))
        self._changed.set()

    @staticmethod
    def _now() -> float:
        return asyncio.get_running_loop().time()

    def last(self, sysid: int, msg_type: str) -> Any:
        return self.messages.get(sysid, {}).get(msg_type)

    def of_type(self, sysid: int, msg_type: str) -> list[Any]:
        return [m for _, m in self.history if m.get_srcSystem() == sysid and m.get_type() == msg_type]

    async def wait_for(self, condition: Callable[[], Any], timeout_s: float = 10.0, what: str = "") -> Any:
        """Wait until `condition()` is truthy (re-checked on every datagram); return its value."""
        deadline = self._now() + timeout_s
        while True:
            value = condition()
            if value:
                return value
            remaining = deadline - self._now()
            if remaining <= 0:
                raise AssertionError(f"timed out after {timeout_s} s waiting for {what or condition}")
            self._changed.clear()
            try:
                await asyncio.wait_for(self._changed.wait(), min(remaining, 0.2))
            except asyncio.TimeoutError:
                pass

    async def wait_message(self, sysid: int, msg_type: str, predicate: Callable[[Any], bool] = lambda m: True,
                           timeout_s: float = 10.0, after: int | None = None) -> Any:
        """Wait for a message of `msg_type` from `sysid` (newer than history index `after`)."""
        cursor = len(self.history) if after is None else after

        def found() -> Any:  # reads each message once: a long wait on a busy port stays linear
            nonlocal cursor
            history = self.history
            for i in range(cursor, len(history)):
                msg = history[i][1]
                if msg.get_srcSystem() == sysid and msg.get_type() == msg_type and predicate(msg):
                    return msg
            cursor = len(history)
            return None

        return await self.wait_for(found, timeout_s, f"{msg_type} from {sysid}")

    # -- sending

    def send(self, msg: Any, to: tuple[str, int]) -> None:
        assert self.transport is not None
        self.transport.sendto(msg.pack(self.mav), to)

    def heartbeat(self, to: tuple[str, int]) -> None:
        self.send(self.mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0), to)

    def command_long(self, to: tuple[str, int], sysid: int, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(self.mav.command_long_encode(sysid, 1, command, 0, *p), to)

    async def command(self, to: tuple[str, int], sysid: int, command: int, *params: float,
                      timeout_s: float = 5.0) -> int:
        """Send COMMAND_LONG (resending every 0.5 s) until its COMMAND_ACK; return the result."""
        deadline = self._now() + timeout_s
        while True:
            mark = len(self.history)
            self.command_long(to, sysid, command, *params)
            try:
                ack = await self.wait_message(sysid, "COMMAND_ACK", lambda m: m.command == command,
                                              timeout_s=min(0.5, max(0.05, deadline - self._now())),
                                              after=mark)
                return int(ack.result)
            except AssertionError:
                if self._now() > deadline:
                    raise

    def request_interval(self, to: tuple[str, int], sysid: int, msg_id: int, rate_hz: float) -> None:
        self.command_long(to, sysid, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate_hz)

    def request_telemetry(self, to: tuple[str, int], sysid: int, rate_hz: float = 10.0) -> None:
        for msg_id in (mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                       mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS, mavlink2.MAVLINK_MSG_ID_SYS_STATUS,
                       mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE):
            self.request_interval(to, sysid, msg_id, rate_hz)

    async def upload_plan(self, to: tuple[str, int], sysid: int, items: list[Any], plan: int = 0,
                          timeout_s: float = 5.0) -> int:
        """Upload MISSION_ITEM_INT messages (seq and mission_type set here) as the mission protocol
        says: MISSION_COUNT, then each item the vehicle asks for (MISSION_REQUEST_INT or
        MISSION_REQUEST), until its MISSION_ACK; the ack's MAV_MISSION_RESULT."""
        mark = len(self.history)
        self.send(self.mav.mission_count_encode(sysid, 1, len(items), plan), to)
        answered = mark

        def news() -> tuple[int, Any] | None:
            for i in range(answered, len(self.history)):
                m = self.history[i][1]
                if m.get_srcSystem() == sysid and getattr(m, "mission_type", plan) == plan and m.get_type() in (
                        "MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"):
                    return i, m
            return None

        deadline = self._now() + timeout_s
        while True:
            index, msg = await self.wait_for(news, max(0.0, deadline - self._now()), f"the mission protocol of {sysid}")
            answered = index + 1
            if msg.get_type() == "MISSION_ACK":
                return int(msg.type)
            item = items[msg.seq]
            item.seq, item.mission_type, item.target_system, item.target_component = msg.seq, plan, sysid, 1
            self.send(item, to)

    def velocity(self, to: tuple[str, int], sysid: int, vn_m_s: float, ve_m_s: float, vd_m_s: float = 0.0) -> None:
        self.send(self.mav.set_position_target_local_ned_encode(
            0, sysid, 1, MAV_FRAME_LOCAL_NED, VELOCITY_ONLY_MASK,
            0, 0, 0, vn_m_s, ve_m_s, vd_m_s, 0, 0, 0, 0, 0), to)


@pytest.fixture
def free_port() -> Callable[[], int]:
    return free_udp_port
