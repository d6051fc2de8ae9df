"""The `vehicle-sim` CLI: where vehicles listen, status lines, --duration, Ctrl-C, config errors.
The runs are on the real clock (``realtime``); --duration is vehicle time."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import free_udp_port

from vehicle_sim.__main__ import main

REPO = Path(__file__).resolve().parents[2]
FLEET_3 = str(REPO / "config" / "fleet-3.yaml")


@pytest.mark.realtime
def test_cli_prints_addresses_and_status_and_stops_after_duration(capsys: pytest.CaptureFixture[str]) -> None:
    gcs_port = free_udp_port()
    code = main(["--fleet", FLEET_3, "--gcs", f"127.0.0.1:{gcs_port}", "--speedup", "20", "--duration", "10",
                 "--status-interval", "0.1"])
    out = capsys.readouterr().out
    assert code == 0
    listening = re.findall(r"vehicle (\d) \((\w+)\) listening on 127\.0\.0\.1:(\d+) -> 127\.0\.0\.1:(\d+)", out)
    assert [(sid, kind) for sid, kind, _, _ in listening] == [("1", "arducopter"), ("2", "px4"), ("3", "arducopter")]
    assert len({port for _, _, port, _ in listening}) == 3
    assert all(int(gcs) == gcs_port for _, _, _, gcs in listening)
    status = [line for line in out.splitlines() if line.startswith("t=")]
    assert len(status) >= 2 and all("[1" in line and "[3" in line for line in status)
    assert out.rstrip().endswith("stopped")


@pytest.mark.realtime
def test_cli_shared_port(capsys: pytest.CaptureFixture[str]) -> None:
    shared = free_udp_port()
    assert main(["--fleet", FLEET_3, "--shared-port", str(shared), "--speedup", "20", "--duration", "2",
                 "--status-interval", "0"]) == 0
    out = capsys.readouterr().out
    assert out.count(f"listening on 127.0.0.1:{shared} -> whoever sends to them") == 3


def test_cli_reports_the_bad_field_of_a_fleet_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "fleet.yaml"
    bad.write_text("origin: {lat_deg: 47.0, lon_deg: 8.0}\nvehicles:\n  - {system_id: 1, home: {ned_m: [0, 0]}, "
                   "faults: {loss_prob: 3}}\n")
    assert main(["--fleet", str(bad), "--duration", "1"]) == 2
    assert "vehicles[0].faults.loss_prob" in capsys.readouterr().err


@pytest.mark.realtime
def test_ctrl_c_stops_cleanly(spawn: Callable[..., subprocess.Popen[str]]) -> None:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = spawn(
        [sys.executable, "-m", "vehicle_sim", "--fleet", FLEET_3, "--gcs", f"127.0.0.1:{free_udp_port()}",
         "--status-interval", "0.2"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO, env=env)
    assert proc.stdout is not None
    deadline = time.monotonic() + 60.0
    lines = []
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        lines.append(line)
        if "Ctrl-C to stop" in line or not line:
            break
    assert any("Ctrl-C to stop" in line for line in lines), lines
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60.0)  # generous: a loaded CI machine is slow to schedule it
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    assert out.rstrip().endswith("stopped")


def test_vehicle_sim_does_not_import_gcs() -> None:
    code = ("import sys, vehicle_sim.runner, vehicle_sim.__main__, vehicle_sim.faults, vehicle_sim.clock, "
            "vehicle_sim.fleet_config; bad = sorted(m for m in sys.modules if m == 'gcs' or m.startswith('gcs.')); "
            "print(bad); sys.exit(1 if bad else 0)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr
