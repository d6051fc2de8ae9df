"""Helpers of the web view's browser tests: child processes and their output."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
CONFIG_DIR = ROOT / "config"


def wait_for_line(log: Path, prefix: str, proc: subprocess.Popen[Any], wall_limit_s: float = 60.0) -> str:
    """The first line of the child's output file that contains ``prefix`` (the child must still run)."""
    deadline = time.monotonic() + wall_limit_s
    while time.monotonic() < deadline:
        if log.exists():
            for line in log.read_text().splitlines():
                if prefix in line:
                    return line
        if proc.poll() is not None:
            raise AssertionError(f"the child exited ({proc.returncode}) before printing {prefix!r}:\n{log.read_text()}")
        time.sleep(0.05)
    raise AssertionError(f"no {prefix!r} within {wall_limit_s} s of wall time:\n{log.read_text()}")


def gcs_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "gcs", *args]


def child_env() -> dict[str, str]:
    return {**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONPATH": str(ROOT)}
