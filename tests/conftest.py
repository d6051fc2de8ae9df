"""Suite-wide settings and fixtures. The suite runs on two cores with two pytest-xdist workers;
numerical libraries must not spawn thread pools of their own, or the real-time UDP tests (which
run the service and the simulated fleet at a speedup) are starved of CPU and see false link losses."""

from __future__ import annotations

import os
import subprocess
from collections.abc import Callable, Iterator
from typing import Any

import pytest

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

STOP_WAIT_S = 10.0
"""How long a child process left running at the end of a test has to exit after SIGTERM (and
then after SIGKILL)."""

Spawn = Callable[..., "subprocess.Popen[Any]"]


def stop_process(proc: subprocess.Popen[Any], wait_s: float = STOP_WAIT_S) -> None:
    """Make sure ``proc`` has exited and been waited for, and close its pipes: terminate, wait,
    kill, wait. (A Popen dropped while its child runs, or with a pipe open, raises a
    ResourceWarning in whichever test the garbage collector happens to run in, and
    ``filterwarnings = error`` fails that test.)"""
    try:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=wait_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=wait_s)
    finally:
        for pipe in (proc.stdin, proc.stdout, proc.stderr):
            if pipe is not None:
                pipe.close()


@pytest.fixture
def spawn() -> Iterator[Spawn]:
    """``spawn(args, **popen_kwargs)`` starts a child process (``subprocess.Popen``); every child
    started so is stopped and waited for when the test ends, however it ends."""
    procs: list[subprocess.Popen[Any]] = []

    def start(args: list[str], **kwargs: Any) -> subprocess.Popen[Any]:
        proc: subprocess.Popen[Any] = subprocess.Popen(args, **kwargs)
        procs.append(proc)
        return proc

    try:
        yield start
    finally:
        for proc in reversed(procs):
            stop_process(proc)
