"""``gcs view`` of the shipped run (docs/results/demo-3-replay) in a real headless Chromium: the
state the page shows at a chosen time is that metrics row, read from the DOM as drawn (each
marker's phase and position to within a pixel, the voltages, coverage quality and E_C); play
moves the page's time on in mission time. A real-time test (``realtime``): wall limits only catch
a hang."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path
from typing import Any

import pytest
from web_helpers import ROOT, child_env, gcs_command, wait_for_line

pytestmark = pytest.mark.realtime

RUN = ROOT / "docs" / "results" / "demo-3-replay"
WALL_LIMIT_MS = 60_000

READ_DOM = """() => {
  const f = window.ecg.frame, r = window.ecg.replay; if (!f || !r) return null;
  const poly = document.getElementById('region'), m = poly.getScreenCTM();
  const region = [...poly.points].map(p => [m.a * p.x + m.c * p.y + m.e, m.b * p.x + m.d * p.y + m.f]);
  const vehicles = [...document.querySelectorAll('#markers g.vehicle')].map(g => {
    const b = g.querySelector('circle.marker').getBoundingClientRect();
    return {id: +g.dataset.systemId, phase: g.dataset.phase, x: b.left + b.width / 2, y: b.top + b.height / 2};
  });
  const rows = [...document.querySelectorAll('#vehicles tbody tr')].map(tr => ({
    id: +tr.dataset.systemId, phase: tr.cells[2].dataset.phase,
    volts: tr.querySelector('.vtext').textContent, volts_value: tr.querySelector('.vtext').dataset.value}));
  const cov = document.getElementById('coverage'), ec = document.getElementById('ec');
  return {t: f.t_s, replay_t: r.t_s, row_t: r.row_t_s, playing: r.playing, region, vehicles, rows,
          coverage: cov.dataset.value, coverage_text: cov.textContent, e_c: ec.dataset.value};
}"""
SEEK = """(t) => { const s = document.getElementById('slider'); s.value = t; s.dispatchEvent(new Event('change')); }"""


def _px_to_ned(region_px: list[list[float]], region_ned: list[list[float]], x: float, y: float) -> tuple[float, float, float]:
    """(north_m, east_m, metres per px) of a point of the map, from the drawn region's corners."""
    xs, ys = [p[0] for p in region_px], [p[1] for p in region_px]
    norths, easts = [p[0] for p in region_ned], [p[1] for p in region_ned]
    m_per_px = (max(easts) - min(easts)) / (max(xs) - min(xs))
    return max(norths) - (y - min(ys)) * m_per_px, min(easts) + (x - min(xs)) * m_per_px, m_per_px


def test_replay_shows_the_metrics_row_of_the_chosen_time(tmp_path: Path, spawn: Any, browser_context: Any) -> None:
    rows = [json.loads(line) for line in (RUN / "metrics.jsonl").read_text().splitlines()]
    scene = json.loads((RUN / "scene.json").read_text())
    chosen = next(r for r in rows if any(v["phase"] == "exit" for v in r["vehicles"]))  # a vehicle on its way home
    log = tmp_path / "view.log"
    with open(log, "w") as sink:
        proc = spawn(gcs_command("view", str(RUN), "--web", "127.0.0.1:0", "--speed", "5"),
                     stdout=sink, stderr=subprocess.STDOUT, env=child_env())
    url = wait_for_line(log, "gcs view: replaying", proc).rsplit(" at ", 1)[1].strip()
    page = browser_context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.goto(url)
    page.wait_for_function("() => window.ecg.replay !== null", timeout=WALL_LIMIT_MS)
    assert page.is_hidden("#controls") and page.is_visible("#slider")  # a replay has no controls

    page.click("#play")  # pause, then go to the chosen time
    page.wait_for_function("() => !window.ecg.replay.playing", timeout=WALL_LIMIT_MS)
    page.evaluate(SEEK, chosen["t_s"])
    page.wait_for_function(f"() => window.ecg.frame.t_s === {chosen['t_s']!r}", timeout=WALL_LIMIT_MS)
    dom = page.evaluate(READ_DOM)
    assert dom["row_t"] == chosen["t_s"] and not dom["playing"]
    assert float(dom["coverage"]) == chosen["coverage"] and dom["coverage_text"] == f"{chosen['coverage']:.3f}"
    assert float(dom["e_c"]) == chosen["e_c"]
    by_id = {v["system_id"]: v for v in chosen["vehicles"]}
    region_ned = scene["region_ned_m"]
    for marker, row in zip(sorted(dom["vehicles"], key=lambda v: v["id"]), sorted(dom["rows"], key=lambda v: v["id"])):
        want = by_id[marker["id"]]
        assert marker["phase"] == row["phase"] == want["phase"]
        north, east, m_per_px = _px_to_ned(dom["region"], region_ned, marker["x"], marker["y"])
        assert math.dist((north, east), (want["north_m"], want["east_m"])) <= m_per_px, (marker, want)
        assert float(row["volts_value"]) == want["voltage_v"] and row["volts"] == f"{want['voltage_v']:.2f} V"
    exit_phases = [v["phase"] for v in dom["vehicles"]]
    assert "exit" in exit_phases

    page.click("#play")  # play on: the page's time moves in mission time
    page.wait_for_function(f"() => window.ecg.replay.t_s > {chosen['t_s'] + 2.0}", timeout=WALL_LIMIT_MS)
    assert errors == []
