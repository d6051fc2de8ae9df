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
from collections.abc import Callable
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav
from sitl_helpers import first_positions, free_udp_port, sitl_config, speedups

from gcs.common.geo import GeoOrigin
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
    with sock:
        at = first_positions(sock, proc, origin, len(cfg.vehicles), mav.MAV_AUTOPILOT_ARDUPILOTMEGA, FIX_BY_S,
                             FIX_BY_S / speedup * 4 + 120, ask_interval_us=500_000)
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
