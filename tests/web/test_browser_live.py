"""The live map in a real headless Chromium against ``gcs sim --web 127.0.0.1:0`` on the bundled
fleet (config/demo-3.yaml) over real UDP, read from the page's DOM as drawn:

- every vehicle's marker is where its telemetry puts it (the GLOBAL_POSITION_INT the page names by
  its time_boot_ms, read back from the run's .tlog and projected independently), within a pixel
  of the scale the region is drawn at;
- the coverage quality shown is the metrics row's (the one it names by its time);
- a page opened late gets the charts' history and the events at once;
- a control without the token is refused (403) and nothing happens; a GET is no control; another
  origin's WebSocket or POST is refused;
- "Return" on vehicle 1, confirmed in the page with the token, makes it return: its marker turns
  the colour the legend gives the exit phase, events.jsonl logs the command and the phases, and the
  simulated vehicle lands at its base (its own telemetry in the .tlog says so).

A real-time test (``realtime``): deadlines are in mission time (the frames' ``t_s``), wall limits only
catch a hang.
"""

from __future__ import annotations

import asyncio
import json
import math
import signal
import subprocess
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import aiohttp
import numpy as np
import pytest
import yaml
from web_helpers import CONFIG_DIR, child_env, gcs_command, wait_for_line

from gcs.common.geo import GeoOrigin, latlon_to_ned_m

pytestmark = pytest.mark.realtime

SPEEDUP = 4.0
COVER_BY_S = 120.0
"""Mission seconds by which vehicles 1 and 2 cover (about 14 when the CPU keeps up)."""
WALL_LIMIT_S = 90.0

READ_DOM = """() => {
  const f = window.ecg.frame; if (!f) return null;
  const poly = document.getElementById('region'), m = poly.getScreenCTM();
  const region = [...poly.points].map(p => [m.a * p.x + m.c * p.y + m.e, m.b * p.x + m.d * p.y + m.f]);
  const cov = document.getElementById('coverage');
  const vehicles = [...document.querySelectorAll('#markers g.vehicle')].map(g => {
    const dot = g.querySelector('circle.marker'), r = dot.getBoundingClientRect();
    return {id: +g.dataset.systemId, phase: g.dataset.phase, colour: dot.getAttribute('fill'),
            visible: g.getAttribute('visibility') === 'visible',
            x: r.left + r.width / 2, y: r.top + r.height / 2,
            time_boot_ms: g.dataset.timeBootMs ? Number(g.dataset.timeBootMs) : null};
  });
  return {t: f.t_s, region, vehicles, coverage: cov.dataset.value, coverage_t: cov.dataset.t,
          coverage_text: cov.textContent, history: window.ecg.history.t.length, events: window.ecg.events.length};
}"""
LEGEND_COLOUR = """(name) => {
  for (const item of document.querySelectorAll('#legend .item'))
    if (item.textContent.trim() === name) return getComputedStyle(item.querySelector('.sw')).backgroundColor;
  return null;
}"""


def _config(tmp_path: Path) -> tuple[Path, dict[str, Any]]:
    doc = yaml.safe_load((CONFIG_DIR / "demo-3.yaml").read_text())
    doc["battery_model"] = str(CONFIG_DIR / doc["battery_model"])
    doc["link"]["heartbeat_timeout_s"] = 10.0  # a loaded machine may stall the child for a second
    doc["mission"]["launch_interval_s"] = 2.0
    doc["mission"]["duration_s"] = None
    doc["mission"]["cycles"] = 50  # ends by SIGINT
    path = tmp_path / "mission.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path, doc


def _rows(path: Path) -> list[dict[str, Any]]:
    out = []
    for line in path.read_text().splitlines() if path.exists() else []:
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            pass  # the line being written
    return out


def _rgb(hex_colour: str) -> str:
    r, g, b = (int(hex_colour[i:i + 2], 16) for i in (1, 3, 5))
    return f"rgb({r}, {g}, {b})"


def _wait_dom(page: Any, until: Any, mission_deadline_s: float, what: str) -> dict[str, Any]:
    """Poll the DOM until ``until(dom)``; fail once the page shows ``mission_deadline_s`` passed."""
    wall_end = time.monotonic() + WALL_LIMIT_S
    dom = None
    while time.monotonic() < wall_end:
        dom = page.evaluate(READ_DOM)
        if dom is not None:
            if until(dom):
                return dict(dom)
            assert dom["t"] < mission_deadline_s, f"{what}: not by t={mission_deadline_s} s: {dom}"
        page.wait_for_timeout(50)
    raise AssertionError(f"{what}: wall limit {WALL_LIMIT_S} s passed (last DOM {dom})")


def _phase(dom: dict[str, Any], system_id: int) -> str:
    return next(str(v["phase"]) for v in dom["vehicles"] if v["id"] == system_id)


def _fit_transform(region_px: list[list[float]], region_ned: list[list[float]]) -> tuple[float, float, float]:
    """(scale px/m, x0, y0) with x = x0 + scale * east, y = y0 - scale * north, fitted to the corners."""
    a = []
    b = []
    for (x, y), (n, e) in zip(sorted(region_px), sorted(region_ned, key=lambda p: (p[1], -p[0]))):
        a += [[e, 1.0, 0.0], [-n, 0.0, 1.0]]
        b += [x, y]
    (scale, x0, y0), *_ = np.linalg.lstsq(np.array(a), np.array(b), rcond=None)
    return float(scale), float(x0), float(y0)


def _tlog_positions(path: Path) -> dict[tuple[int, int], tuple[float, float, float]]:
    """(system id, time_boot_ms) -> (lat, lon, relative alt m) of every GLOBAL_POSITION_INT received."""
    from pymavlink import mavutil

    out = {}
    log = mavutil.mavlink_connection(str(path))
    try:
        while (msg := log.recv_match(type="GLOBAL_POSITION_INT")) is not None:
            out[(msg.get_srcSystem(), msg.time_boot_ms)] = (msg.lat * 1e-7, msg.lon * 1e-7, msg.relative_alt / 1000.0)
    finally:
        log.close()
    return out


async def _foreign_origin_refused(url: str, token: str) -> tuple[int, int]:
    """Status of a WebSocket and of a POST (with the right token) that say they come from elsewhere."""
    async with aiohttp.ClientSession() as session:
        try:
            async with session.ws_connect(url + "ws", origin="http://evil.example"):
                ws_status = 101
        except aiohttp.WSServerHandshakeError as exc:
            ws_status = exc.status
        async with session.post(url + "api/command", json={"command": "return_all"},
                                headers={"X-ECG-Token": token, "Origin": "http://evil.example"}) as response:
            return ws_status, response.status


def test_live_map_shows_the_fleet_and_the_controls_work(tmp_path: Path, spawn: Any, browser_context: Any) -> None:
    config, doc = _config(tmp_path)
    out = tmp_path / "run"
    log = tmp_path / "gcs.log"
    with open(log, "w") as sink:
        proc = spawn(gcs_command("sim", "--config", str(config), "--speedup", str(SPEEDUP), "--no-live",
                                 "--out", str(out), "--web", "127.0.0.1:0"),
                     stdout=sink, stderr=subprocess.STDOUT, env=child_env())
    url = wait_for_line(log, "web view at", proc).split("web view at ")[1].strip()
    token = wait_for_line(log, "web controls token", proc).split("token ")[1].split()[0]
    assert url.startswith("http://127.0.0.1:") and len(token) >= 16

    page = browser_context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.goto(url)
    covering = _wait_dom(page, lambda d: _phase(d, 1) == "cover" and _phase(d, 2) == "cover", COVER_BY_S,
                         "vehicles 1 and 2 covering")
    region_ned = doc["region"]["vertices_ned_m"]
    scale, x0, y0 = _fit_transform(covering["region"], region_ned)
    assert scale > 50  # 4.854 m across some 550 px of map

    samples = [page.evaluate(READ_DOM)]
    for _ in range(12):
        page.wait_for_timeout(120)
        samples.append(page.evaluate(READ_DOM))
    cover_colour = next(v["colour"] for v in samples[-1]["vehicles"] if v["id"] == 1)
    assert _rgb(cover_colour) == page.evaluate(LEGEND_COLOUR, "cover")

    # ---- no control without the token; a GET is none; nothing happens to vehicle 2
    api = browser_context.request
    refused_t = page.evaluate(READ_DOM)["t"]
    assert api.post(url + "api/command", data={"command": "return_vehicle", "system_id": 2}).status == 403
    assert api.post(url + "api/command", data={"command": "return_vehicle", "system_id": 2},
                    headers={"X-ECG-Token": "not-the-token-at-all"}).status == 403
    assert api.get(url + "api/command").status == 405
    with ThreadPoolExecutor(1) as pool:  # Playwright's own loop runs in this thread
        assert pool.submit(asyncio.run, _foreign_origin_refused(url, token)).result(timeout=WALL_LIMIT_S) == (403, 403)
    later = _wait_dom(page, lambda d: d["t"] >= refused_t + 5.0, refused_t + 5.0 + COVER_BY_S, "5 mission s on")
    assert _phase(later, 2) == "cover"

    # ---- a page opened late gets the charts' history and the events at once
    late = browser_context.new_page()
    late.goto(url)
    late.wait_for_function("() => window.ecg.frames >= 1", timeout=WALL_LIMIT_S * 1000)
    first = late.evaluate(READ_DOM)
    assert first["history"] >= 0.8 * later["t"] - 5 and first["events"] >= 20, first  # metrics rows at 1 Hz
    late.close()

    # ---- "Return" on vehicle 1, confirmed with the token
    page.fill("#token", token)
    page.click('button.return-one[data-system-id="1"]')
    assert page.is_visible("#confirm") and "Return vehicle 1" in page.inner_text("#confirm-text")
    page.click("#confirm-ok")
    page.wait_for_function("() => document.getElementById('toast').textContent.includes('return_vehicle')",
                           timeout=WALL_LIMIT_S * 1000)
    assert "refused" not in page.inner_text("#toast")
    returned = _wait_dom(page, lambda d: _phase(d, 1) in ("exit", "land", "swap"), COVER_BY_S + 60.0,
                         "vehicle 1 returning")
    home_colour = next(v["colour"] for v in returned["vehicles"] if v["id"] == 1)  # exit, or land on a slow machine
    assert home_colour != cover_colour and _rgb(home_colour) == page.evaluate(LEGEND_COLOUR, _phase(returned, 1))
    docked = _wait_dom(page, lambda d: _phase(d, 1) in ("swap", "standby"), returned["t"] + 60.0,
                       "vehicle 1 landed at its base")
    assert _phase(docked, 2) == "cover"
    assert errors == []

    proc.send_signal(signal.SIGINT)  # Ctrl-C: every airborne vehicle comes down, then it exits
    assert proc.wait(timeout=WALL_LIMIT_S) == 0

    # ---- events.jsonl: the command, refused ones logged but no command for vehicle 2
    events = _rows(out / "events.jsonl")
    commands = [e for e in events if e["event"] == "operator_command"]
    assert [(e["command"], e.get("system_id"), e["accepted"]) for e in commands] == [("return_vehicle", 1, True)]
    assert any(e["event"] == "operator_command_refused" for e in events)
    after = events[events.index(commands[0]):]
    phases_1 = [e["to"] for e in after if e["event"] == "phase" and e.get("system_id") == 1]
    assert phases_1[:3] == ["exit", "land", "swap"], phases_1
    assert next(e for e in after if e["event"] == "phase" and e.get("system_id") == 1)["reason"] == "operator: return"
    assert any(e["event"] == "docking_succeeded" and e.get("system_id") == 1 for e in after)
    ended_2 = [e for e in events if e["event"] == "phase" and e.get("system_id") == 2 and e["from"] == "cover"]
    assert all(e["reason"].startswith("mission ending") for e in ended_2)

    # ---- the simulator agrees: vehicle 1's own telemetry ends at its base, on the ground
    cfg_origin = doc["origin"]
    origin = GeoOrigin(cfg_origin["lat_deg"], cfg_origin["lon_deg"], cfg_origin["alt_m"])
    tlog = _tlog_positions(out / "telemetry.tlog")
    last_1 = max((tb, pos) for (sid, tb), pos in tlog.items() if sid == 1)[1]
    base_1 = doc["vehicles"][0]["base_ned_m"]
    assert math.dist(latlon_to_ned_m(last_1[0], last_1[1], origin).tolist(), base_1) < 0.5 and last_1[2] < 0.3

    # ---- every marker sampled is at its telemetry position, within a pixel
    checked = 0
    for dom in samples:
        for v in dom["vehicles"]:
            if not v["visible"] or v["time_boot_ms"] is None:
                continue
            lat, lon, _ = tlog[(v["id"], v["time_boot_ms"])]
            north, east = latlon_to_ned_m(lat, lon, origin).tolist()
            assert math.hypot(v["x"] - (x0 + scale * east), v["y"] - (y0 - scale * north)) <= 1.0, (v, north, east)
            checked += 1
    assert checked >= 3 * len(samples) - 3

    # ---- the coverage shown is the metrics row's
    rows = {row["t_s"]: row for row in _rows(out / "metrics.jsonl")}
    shown = {(float(d["coverage_t"]), float(d["coverage"]), d["coverage_text"]) for d in samples if d["coverage_t"]}
    assert len(shown) >= 2
    for t_s, value, text in shown:
        assert rows[t_s]["coverage"] == value and text == f"{value:.3f}"
