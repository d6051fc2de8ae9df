"""Every fast path on and off (``ECG_FAST_PATHS``) flies the same virtual mission.

Two subprocesses fly the first 270 s of config/demo-3.yaml (two launches, a low-voltage return,
a docking and a swap, the waiting vehicle's launch, a second return and the swapped vehicle's
relaunch), one with every fast path of ``gcs`` and ``vehicle_sim`` on, one with every one off. The
datagrams each way (with their routing), the events and the metrics must be the same, with one
exception the test names: ``e_c`` comes from the Voronoi cells, and the plain-Python cell builder
(on) and vertex enumeration (off) round differently (corners agree to ~1e-13 m), so E_C is
compared to 1e-9 relative. The setpoints travel as float32 and come out the same bytes.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
DURATION_S = 270.0
INEXACT_METRICS = ("e_c",)
"""Metric fields computed from the cell corners (see the module docstring)."""


def fly(config: str, duration_s: float) -> dict[str, Any]:
    """The run of one process: digests of the datagrams, the events, the metrics rows, the switches."""
    import gcs.common.fastpaths
    import vehicle_sim.fastpaths
    from gcs.config.loader import load_config
    from gcs.lab.harness import VirtualMission

    run = VirtualMission(load_config(config))
    up, down = hashlib.sha256(), hashlib.sha256()
    station = run.station
    handle, take = station.handle_bytes, station.take_outbox

    def handle_bytes(data: bytes, source: Any, now_s: float, stream: bool = False) -> None:
        down.update(data)
        handle(data, source, now_s, stream)

    def take_outbox() -> list[tuple[bytes, int | None]]:
        out = take()
        for data, system_id in out:
            up.update(data + str(system_id).encode())
        return out

    station.handle_bytes = handle_bytes  # type: ignore[method-assign]
    station.take_outbox = take_outbox  # type: ignore[method-assign]
    events: list[dict[str, Any]] = []
    metrics: list[dict[str, Any]] = []

    def sink(st: Any, now_s: float) -> None:
        events.extend(st.take_events())
        metrics.extend(st.take_metrics())

    stats = run.run(duration_s, sink)
    return {"gcs_fast": gcs.common.fastpaths.ENABLED, "sim_fast": vehicle_sim.fastpaths.ENABLED,
            "codec_fast": bool(station.codec._fast_decoders), "ticks": stats.ticks,
            "up": up.hexdigest(), "down": down.hexdigest(), "events": json.loads(json.dumps(events, default=str)),
            "metrics": metrics}


def _fly_in_subprocess(fast: bool) -> subprocess.Popen[str]:
    env = {**os.environ, "ECG_FAST_PATHS": "1" if fast else "0",
           "PYTHONPATH": f"{ROOT}{os.pathsep}{Path(__file__).parent}"}
    code = ("import json, sys; from test_fast_paths import fly; "
            f"print(json.dumps(fly({str(ROOT / 'config' / 'demo-3.yaml')!r}, {DURATION_S!r})))")
    return subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _result(proc: subprocess.Popen[str]) -> dict[str, Any]:
    out, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err[-3000:]
    result: dict[str, Any] = json.loads(out.strip().splitlines()[-1])
    return result


def _without(rows: list[dict[str, Any]], fields: tuple[str, ...]) -> str:
    return hashlib.sha256(json.dumps([{k: v for k, v in r.items() if k not in fields} for r in rows],
                                     sort_keys=True).encode()).hexdigest()


@pytest.fixture(scope="module")
def runs() -> tuple[dict[str, Any], dict[str, Any]]:
    procs = [_fly_in_subprocess(True), _fly_in_subprocess(False)]
    try:
        on, off = (_result(p) for p in procs)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.communicate()
    return on, off


def test_the_switch_reaches_both_packages(runs: tuple[dict[str, Any], dict[str, Any]]) -> None:
    on, off = runs
    assert (on["gcs_fast"], on["sim_fast"], on["codec_fast"]) == (True, True, True)
    assert (off["gcs_fast"], off["sim_fast"], off["codec_fast"]) == (False, False, False)


def test_the_mission_covers_a_whole_cycle(runs: tuple[dict[str, Any], dict[str, Any]]) -> None:
    on, _ = runs
    kinds = [(e["event"], e.get("system_id")) for e in on["events"]]
    for needed in (("launch", 1), ("launch", 2), ("returning", 1), ("docking_succeeded", 1), ("swap", 1),
                   ("launch", 3), ("returning", 2)):
        assert needed in kinds, needed
    first_swap = kinds.index(("swap", 1))
    assert ("launch", 1) in kinds[first_swap:], "vehicle 1 relaunched on its fresh pack"


def test_fast_paths_on_and_off_send_the_same_bytes_and_log_the_same_mission(
        runs: tuple[dict[str, Any], dict[str, Any]]) -> None:
    on, off = runs
    assert on["ticks"] == off["ticks"] == round(DURATION_S * 10)
    assert on["up"] == off["up"], "datagrams sent to the vehicles"
    assert on["down"] == off["down"], "datagrams sent to the station"
    assert on["events"] == off["events"]
    assert len(on["metrics"]) == len(off["metrics"]) > 0
    assert _without(on["metrics"], INEXACT_METRICS) == _without(off["metrics"], INEXACT_METRICS)
    for row_on, row_off in zip(on["metrics"], off["metrics"]):
        for field in INEXACT_METRICS:
            assert row_on[field] == pytest.approx(row_off[field], rel=1e-9, abs=1e-15), (row_on["t_s"], field)
