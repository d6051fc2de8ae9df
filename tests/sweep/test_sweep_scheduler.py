"""``gcs experiment sweep --scheduler``: a real ``dask scheduler`` and ``dask worker`` as
subprocesses on 127.0.0.1 (free ports, no dashboard), and a two-point sweep through the CLI.
Both processes are stopped and waited for however the test ends (the ``spawn`` fixture)."""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import pytest

from gcs.cli.main import main
from gcs.lab.sweep import read_table
from tests.conftest import Spawn
from tests.sweep.sweep_helpers import write_spec

ROOT = Path(__file__).resolve().parents[2]
DASK = Path(sys.executable).with_name("dask")
START_WAIT_S = 120.0
"""How long the scheduler may take to write its address (wall time: a loaded machine starts slowly)."""


def _scheduler_address(path: Path, wait_s: float) -> str:
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        if path.is_file():
            try:
                return str(json.loads(path.read_text())["address"])
            except (json.JSONDecodeError, KeyError):
                pass  # being written
        time.sleep(0.1)
    pytest.fail(f"the dask scheduler wrote no {path.name} within {wait_s:.0f} s")


def test_a_sweep_through_an_external_scheduler_and_worker(tmp_path: Path, spawn: Spawn,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    if not DASK.is_file():
        pytest.skip(f"no dask command next to {sys.executable}")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    info = tmp_path / "scheduler.json"
    log = (tmp_path / "dask.log").open("w")
    try:
        spawn([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
               "--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(info)],
              env=env, cwd=tmp_path, stdout=log, stderr=log)
        address = _scheduler_address(info, START_WAIT_S)
        spawn([str(DASK), "worker", address, "--nworkers", "1", "--nthreads", "1", "--no-dashboard",
               "--host", "127.0.0.1"], env=env, cwd=tmp_path, stdout=log, stderr=log)
        spec = write_spec(tmp_path, {"sim.seed": [0, 1], "fault": ["loss10"]},
                          {"mission.duration_s": 8, "mission.launch_interval_s": 5})
        code = main(["experiment", "sweep", str(spec), "--out", str(tmp_path / "out"), "--scheduler", address,
                     "--no-live"])
    finally:
        log.close()
    out = capsys.readouterr().out
    assert code == 0, out + (tmp_path / "dask.log").read_text()
    assert f"Dask: {address}" in out and "2 runs now, 0 already done, 0 failed" in out
    rows = read_table(tmp_path / "out" / "runs.parquet")
    assert [(r["sim.seed"], r["status"]) for r in rows] == [(0, "ok"), (1, "ok")]
    assert "| loss10 | 2 (0) |" in out  # the cells table, one cell over both seeds
