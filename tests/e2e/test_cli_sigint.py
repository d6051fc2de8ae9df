"""Ctrl-C on ``gcs sim``: every airborne vehicle is brought down before the process exits.

A real-time smoke test (``realtime``): the service and the fleet in a child process on the real
clock at SPEEDUP. Its deadline is in mission time (the metrics rows' ``t_s``); the wall limits only
catch a hang. The heartbeat timeout is generous: a loaded machine can stall the child for a
second, several mission seconds at this speedup (link loss has its own tests, in virtual time).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml
from e2e_helpers import CONFIG_DIR

SPEEDUP = 2.0  # the child needs ~0.08 CPU s per mission s: 2x keeps up on a loaded machine
MISSION_DEADLINE_S = 300.0
"""Mission seconds by which two vehicles must cover (about 25 when the CPU keeps up)."""
WALL_LIMIT_S = 240.0

pytestmark = pytest.mark.realtime


def _rows(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:  # the line being written right now
            pass
    return rows


def _config(tmp_path: Path) -> Path:
    doc = yaml.safe_load((CONFIG_DIR / "demo-3.yaml").read_text())
    doc["battery_model"] = str(CONFIG_DIR / doc["battery_model"])
    doc["link"]["heartbeat_timeout_s"] = 10.0
    doc["mission"]["launch_interval_s"] = 2.0  # both in the air sooner: a shorter wait at 2x
    path = tmp_path / "mission.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_sigint_lands_every_airborne_vehicle(tmp_path: Path, spawn: Callable[..., subprocess.Popen[str]]) -> None:
    out = tmp_path / "run"
    proc = spawn(
        [sys.executable, "-m", "gcs", "sim", "--config", str(_config(tmp_path)), "--speedup", str(SPEEDUP),
         "--no-live", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    wall_deadline = time.monotonic() + WALL_LIMIT_S
    while True:
        covering = {e["system_id"] for e in _rows(out / "events.jsonl") if e.get("event") == "phase" and e["to"] == "cover"}
        if len(covering) >= 2:
            break
        metrics = _rows(out / "metrics.jsonl")
        mission_s = metrics[-1]["t_s"] if metrics else 0.0
        assert mission_s < MISSION_DEADLINE_S, f"two vehicles not in cover after {mission_s:.0f} mission s"
        assert time.monotonic() < wall_deadline, f"hung: {mission_s:.0f} mission s in {WALL_LIMIT_S:.0f} s wall"
        assert proc.poll() is None, proc.stdout.read() if proc.stdout else ""
        time.sleep(0.2)  # polling a child's files, not pacing an assertion
    proc.send_signal(signal.SIGINT)
    output, _ = proc.communicate(timeout=WALL_LIMIT_S)
    assert proc.returncode == 0, output
    events = _rows(out / "events.jsonl")
    assert events[-1]["event"] == "mission_end" and events[-1]["reason"] == "shutdown"
    for sid in covering:
        landed = [e for e in events if e.get("event") == "phase" and e.get("system_id") == sid and e["to"] == "swap"]
        assert landed, f"vehicle {sid} was not brought down"
    assert "stopped after" in output
