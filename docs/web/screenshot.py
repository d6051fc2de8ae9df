"""Regenerate the web view's screenshots in docs/web/ (needs Debian's chromium and playwright).

``python docs/web/screenshot.py`` flies ``gcs sim --web`` on config/demo-3.yaml (the bundled fleet)
at 10x and takes the page when a vehicle is on its way home while its successor launches
(``live-demo-3.png``); then the same fleet over a Gaussian density (``live-gaussian.png``), and
``gcs view`` of the shipped run (docs/results/demo-3-replay) at t = 192 s (``replay.png``).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml
from playwright.sync_api import sync_playwright

ROOT = Path(__file__).resolve().parents[2]
OUT = Path(__file__).resolve().parent
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]
PHASES = "() => window.ecg.frame ? window.ecg.frame.vehicles.map(v => v.phase) : []"


def _start(args: list[str], log: Path) -> tuple[subprocess.Popen[bytes], str]:
    sink = open(log, "w")
    proc = subprocess.Popen([sys.executable, "-m", "gcs", *args], stdout=sink, stderr=subprocess.STDOUT,
                            env={**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONPATH": str(ROOT)})
    for _ in range(600):
        text = log.read_text()
        for line in text.splitlines():
            if "web view at" in line or "gcs view: replaying" in line:
                return proc, line.rsplit(" at ", 1)[1].strip()
        time.sleep(0.1)
    raise RuntimeError(f"no URL in {log}:\n{log.read_text()}")


def _stop(proc: subprocess.Popen[bytes]) -> None:
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=120)


def _live(context: object, config: Path, name: str, until: str, tmp: Path) -> None:
    proc, url = _start(["sim", "--config", str(config), "--speedup", "10", "--no-live", "--out", str(tmp / name),
                        "--web", "127.0.0.1:0"], tmp / f"{name}.log")
    try:
        page = context.new_page()  # type: ignore[attr-defined]
        page.goto(url)
        page.wait_for_function(until, timeout=180_000)
        page.wait_for_timeout(300)
        page.screenshot(path=str(OUT / f"{name}.png"))
        page.close()
    finally:
        _stop(proc)


def main() -> None:
    tmp = Path(tempfile.mkdtemp(prefix="ecg-shots-"))
    doc = yaml.safe_load((ROOT / "config" / "demo-3.yaml").read_text())
    doc["battery_model"] = str(ROOT / "config" / doc["battery_model"])
    gaussian = tmp / "gaussian.yaml"
    doc["density"] = {"kind": "gaussian", "floor": 0.1, "components": [
        {"centre_ned_m": [2.4, 3.6], "sigma_m": 0.9, "weight": 1.0},
        {"centre_ned_m": [0.8, 1.0], "sigma_m": 0.6, "weight": 0.6}]}
    gaussian.write_text(yaml.safe_dump(doc))
    handover = ("() => { const p = window.ecg.frame ? window.ecg.frame.vehicles.map(v => v.phase) : [];"
                " return p.includes('exit') && (p.includes('launch') || p.includes('transit_in')); }")
    settled = "() => window.ecg.frame && window.ecg.frame.t_s > 60"
    with sync_playwright() as p:
        context = p.chromium.launch_persistent_context(str(tmp / "profile"), executable_path="/usr/bin/chromium",
                                                       headless=True, args=FLAGS, viewport={"width": 1400, "height": 860})
        try:
            _live(context, ROOT / "config" / "demo-3.yaml", "live-demo-3", handover, tmp)
            _live(context, gaussian, "live-gaussian", settled, tmp)
            proc, url = _start(["view", str(ROOT / "docs" / "results" / "demo-3-replay"), "--web", "127.0.0.1:0"],
                               tmp / "view.log")
            try:
                page = context.new_page()
                page.goto(url)
                page.wait_for_function("() => window.ecg.replay !== null")
                page.click("#play")
                page.evaluate("() => { const s = document.getElementById('slider'); s.value = 192;"
                              " s.dispatchEvent(new Event('change')); }")
                page.wait_for_function("() => window.ecg.replay.row_t_s >= 191")
                page.wait_for_timeout(300)
                page.screenshot(path=str(OUT / "replay.png"))
            finally:
                _stop(proc)
        finally:
            context.close()
    print(f"screenshots in {OUT}")


if __name__ == "__main__":
    main()
