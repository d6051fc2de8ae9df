"""Ctrl-C on ``gcs sim``: every airborne vehicle is brought down before the process exits."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from e2e_helpers import CONFIG_DIR


def _events(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def test_sigint_lands_every_airborne_vehicle(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs", "sim", "--config", str(CONFIG_DIR / "demo-3.yaml"), "--speedup", "5",
         "--no-live", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            covering = {e["system_id"] for e in _events(out / "events.jsonl") if e.get("event") == "phase" and e["to"] == "cover"}
            if len(covering) >= 2:
                break
            assert proc.poll() is None, proc.stdout.read() if proc.stdout else ""
            time.sleep(0.2)
        else:
            raise AssertionError("two vehicles never reached cover")
        proc.send_signal(signal.SIGINT)
        output, _ = proc.communicate(timeout=60.0)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, output
    events = _events(out / "events.jsonl")
    assert events[-1]["event"] == "mission_end" and events[-1]["reason"] == "shutdown"
    for sid in covering:
        landed = [e for e in events if e.get("event") == "phase" and e.get("system_id") == sid and e["to"] == "swap"]
        assert landed, f"vehicle {sid} was not brought down"
    assert "stopped after" in output
