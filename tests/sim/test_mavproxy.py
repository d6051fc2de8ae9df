"""MAVProxy (pip `MAVProxy`, headless, its default modules, commands piped into its stdin) against
the simulator over UDP: `wp load` + `wp list`, `fence list` of a fence another station uploaded,
`param fetch`, each answered in full and none waiting out one of MAVProxy's timeouts (MAVFTP is
NAKed at once, so `param fetch` falls back to PARAM_REQUEST_LIST). Skipped only if MAVProxy is not
installed (it is in the `test` extra).

MAVProxy runs on the real clock (``realtime``) in its own process with its own working directory
(it writes mav.tlog, mav.parm, way.txt there); it binds the port the fleet sends to, picked as in
test_mavsdk.py. It is ended by SIGTERM and waited for."""

from __future__ import annotations

import asyncio
import contextlib
import math
import sys
from pathlib import Path

import pytest
from conftest import MavClient, fleet_setups, free_udp_port
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from vehicle_sim.geo import ned_to_latlon
from vehicle_sim.runner import SimFleet

pytest.importorskip("MAVProxy")

M = mavlink2
pytestmark = pytest.mark.realtime


class _MavProxy:
    """One mavproxy process: stdin lines in, stdout collected, waits on what it prints."""

    def __init__(self, proc: asyncio.subprocess.Process) -> None:
        self.proc = proc
        self.out = ""
        self._changed = asyncio.Event()
        self._reader = asyncio.ensure_future(self._read())

    async def _read(self) -> None:
        assert self.proc.stdout is not None
        while chunk := await self.proc.stdout.read(4096):
            self.out += chunk.decode(errors="replace")
            self._changed.set()

    async def command(self, line: str) -> int:
        """Send one command line; the length of the output so far (to wait for what follows)."""
        assert self.proc.stdin is not None
        mark = len(self.out)
        self.proc.stdin.write(line.encode() + b"\n")
        await self.proc.stdin.drain()
        return mark

    async def wait_for(self, text: str, after: int = 0, timeout_s: float = 15.0) -> None:
        async def scan() -> None:
            while text not in self.out[after:]:
                self._changed.clear()
                await self._changed.wait()
        try:
            await asyncio.wait_for(scan(), timeout_s)
        except asyncio.TimeoutError:
            raise AssertionError(f"MAVProxy never printed {text!r}; it printed:\n{self.out[-3000:]}") from None

    async def stop(self) -> None:
        if self.proc.returncode is None:
            self.proc.terminate()
            try:
                await asyncio.wait_for(self.proc.wait(), 10.0)
            except asyncio.TimeoutError:
                self.proc.kill()
                await self.proc.wait()
        with contextlib.suppress(asyncio.CancelledError):
            await self._reader


def _e7(lat0: float, lon0: float, north: float, east: float) -> tuple[float, float]:
    return ned_to_latlon(lat0, lon0, north, east)


def _waypoint_file(path: Path, lat0: float, lon0: float, personality: str) -> int:
    """A QGC WPL 110 file (what `wp load` reads): ArduPilot home first, takeoff, two waypoints;
    the number of items the vehicle stores for download."""
    rows = [(M.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 5.0), (M.MAV_CMD_NAV_WAYPOINT, 10.0, 0.0, 5.0),
            (M.MAV_CMD_NAV_WAYPOINT, 10.0, 10.0, 5.0)]
    if personality == "arducopter":
        rows = [(M.MAV_CMD_NAV_WAYPOINT, 0.0, 0.0, 0.0), *rows]
    lines = ["QGC WPL 110"]
    for seq, (command, north, east, alt) in enumerate(rows):
        lat, lon = _e7(lat0, lon0, north, east)
        frame = M.MAV_FRAME_GLOBAL if seq == 0 and personality == "arducopter" else M.MAV_FRAME_GLOBAL_RELATIVE_ALT
        lines.append("\t".join(str(v) for v in (seq, 0, frame, command, 0, 0, 0, 0, f"{lat:.7f}", f"{lon:.7f}",
                                                 alt, 1)))
    path.write_text("\n".join(lines) + "\n")
    return len(rows)


def _fence_items(lat0: float, lon0: float) -> list[object]:
    items = []
    for north, east in ((-20.0, -20.0), (-20.0, 20.0), (20.0, 20.0), (20.0, -20.0)):
        lat, lon = _e7(lat0, lon0, north, east)
        items.append(M.MAVLink_mission_item_int_message(1, 1, 0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                                                        0, 1, 4, 0, 0, 0, round(lat * 1e7), round(lon * 1e7), 0.0,
                                                        M.MAV_MISSION_TYPE_FENCE))
    return items


@pytest.mark.parametrize("personality", ["arducopter", "px4"])
def test_mavproxy_lists_waypoints_and_fence_and_fetches_params(personality: str, tmp_path: Path) -> None:
    async def body() -> None:
        port = free_udp_port()  # MAVProxy binds it; the fleet sends there
        setups = fleet_setups([personality])
        home = setups[0].params
        n_items = _waypoint_file(tmp_path / "plan.txt", home.home_lat_deg, home.home_lon_deg, personality)
        async with MavClient.opened() as other, SimFleet(setups, gcs=("127.0.0.1", port)) as fleet:
            # Another station uploads a fence (a peer of its own: the replies reach both).
            to = fleet.addresses[1]
            other.heartbeat(to)
            fence = _fence_items(home.home_lat_deg, home.home_lon_deg)
            assert await other.upload_plan(to, 1, fence, M.MAV_MISSION_TYPE_FENCE) == M.MAV_MISSION_ACCEPTED
            proc = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{port}", "--target-system=1",
                "--nowait", stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
                stderr=asyncio.subprocess.STDOUT, cwd=tmp_path)
            mavproxy = _MavProxy(proc)
            try:
                await mavproxy.wait_for("Detected vehicle 1:1")
                mark = await mavproxy.command("param fetch")
                await mavproxy.wait_for("Requested parameter list", mark)
                count = len(fleet.vehicles[1].autopilot.personality.params)
                await mavproxy.wait_for(f"Received {count} parameters", mark)
                mark = await mavproxy.command("wp load plan.txt")
                await mavproxy.wait_for(f"Loaded {n_items} waypoints", mark)
                await mavproxy.wait_for("Sent all", mark)
                mark = await mavproxy.command("wp list")
                await mavproxy.wait_for(f"Requesting {n_items} waypoints", mark)
                await mavproxy.wait_for(f"Saved {n_items} waypoints", mark)
                mark = await mavproxy.command("fence list")
                await mavproxy.wait_for(f"Requesting {len(fence)} fence items", mark)
                await mavproxy.wait_for(f"Saved {len(fence)} fence items", mark)
            finally:
                await mavproxy.stop()
            stored = fleet.vehicles[1].missions.plans[M.MAV_MISSION_TYPE_MISSION]
            assert len(stored) == (n_items - 1 if personality == "arducopter" else n_items)
            lat, lon = _e7(home.home_lat_deg, home.home_lon_deg, 10.0, 10.0)
            assert math.isclose(stored[-1].x, lat * 1e7, abs_tol=1) and math.isclose(stored[-1].y, lon * 1e7, abs_tol=1)
            assert "timeout" not in mavproxy.out.lower() and "timed out" not in mavproxy.out.lower(), mavproxy.out

    asyncio.run(asyncio.wait_for(body(), 120.0))
