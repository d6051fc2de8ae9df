"""``gcs sitl up`` with the real ArduCopter binary: the fleet a user gets in one command boots at
the mission's bases with the config's system ids, talks to the station's port, and stops on Ctrl-C
with every process gone."""

from __future__ import annotations

import json
import math
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav
from sitl_helpers import free_udp_port, sitl_config, speedups

from gcs.common.geo import GeoOrigin, latlon_to_ned_m_scalar
from gcs.config.loader import load_config
from gcs.lab.sitl.fleet import group_alive

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(900)]

FIX_BY_S = 120.0
"""Vehicle seconds (``time_boot_ms``) by which each instance reports a position (GPS and EKF up)."""
AT_BASE_M = 0.3


@pytest.mark.parametrize("speedup", speedups(), ids=lambda s: f"x{s:g}")
def test_gcs_sitl_up_boots_the_fleet_at_the_bases(arducopter_bin: Path, tmp_path: Path, speedup: float,
                                                  spawn: Callable[..., subprocess.Popen[str]]) -> None:
    port = free_udp_port()
    config = sitl_config(tmp_path, port)
    cfg = load_config(config)
    assert cfg.origin is not None
    origin = GeoOrigin(cfg.origin.lat_deg, cfg.origin.lon_deg, cfg.origin.alt_m)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(0.5)
    proc = spawn([sys.executable, "-m", "gcs", "sitl", "up", "--config", str(config), "--binary", str(arducopter_bin),
                  "--speedup", f"{speedup:g}", "--workdir", str(tmp_path / "sitl")],
                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    codec = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    codec.robust_parsing = True
    asked: set[int] = set()
    at: dict[int, tuple[float, float]] = {}
    wall_limit = time.monotonic() + FIX_BY_S / speedup * 4 + 120
    with sock:
        while len(at) < len(cfg.vehicles):
            assert time.monotonic() < wall_limit, f"positions of {sorted(at)} only"
            assert proc.poll() is None, proc.communicate()[0]
            try:
                data, addr = sock.recvfrom(65536)
            except TimeoutError:
                continue
            for msg in codec.parse_buffer(data) or []:
                sid = msg.get_srcSystem()
                if msg.get_type() == "HEARTBEAT" and sid not in asked:
                    assert msg.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA and msg.type == mav.MAV_TYPE_QUADROTOR
                    asked.add(sid)
                    sock.sendto(codec.command_long_encode(sid, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                          mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 500_000,
                                                          0, 0, 0, 0, 0).pack(codec), addr)
                if msg.get_type() == "GLOBAL_POSITION_INT" and msg.lat != 0:
                    assert msg.time_boot_ms <= FIX_BY_S * 1000, f"vehicle {sid}: no position by {FIX_BY_S:g} s"
                    at[sid] = latlon_to_ned_m_scalar(msg.lat / 1e7, msg.lon / 1e7, origin)
    assert sorted(at) == [v.system_id for v in cfg.vehicles]
    for v in cfg.vehicles:
        north_m, east_m = at[v.system_id]
        assert math.hypot(north_m - v.base_ned_m[0], east_m - v.base_ned_m[1]) < AT_BASE_M, (v.system_id, at[v.system_id])
    pgids = [i["pgid"] for i in json.loads((tmp_path / "sitl" / "fleet.json").read_text())["instances"]]
    assert all(group_alive(p) for p in pgids)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, out
    assert not any(group_alive(p) for p in pgids), "an instance outlived gcs sitl up"
