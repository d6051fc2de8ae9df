"""The web view on the command line: bad ``--web`` / ``--web-token-file`` / ``gcs view`` input is
refused with one line naming the flag (exit 2) before anything flies, and ``gcs demo --web`` serves
its virtual-clock mission while it flies."""

from __future__ import annotations

import json
import os
import subprocess
import time
import urllib.request
from pathlib import Path
from typing import Any

import pytest
from web_helpers import CONFIG_DIR, ROOT, child_env, gcs_command, wait_for_line

from gcs.cli.main import main
from gcs.cli.web import parse_web_address, read_token_file
from gcs.common.errors import ConfigError


@pytest.mark.parametrize(("text", "expected"), [("8080", ("127.0.0.1", 8080)), ("0", ("127.0.0.1", 0)),
                                                ("localhost:0", ("localhost", 0)), ("[::1]:9000", ("::1", 9000)),
                                                ("0.0.0.0:80", ("0.0.0.0", 80))])
def test_web_addresses(text: str, expected: tuple[str, int]) -> None:
    assert parse_web_address(text) == expected


@pytest.mark.parametrize("text", ["", "http", "127.0.0.1:", "127.0.0.1:70000", "::1:8080", "host:-1"])
def test_bad_web_addresses_name_the_flag(text: str) -> None:
    with pytest.raises(ConfigError, match="--web"):
        parse_web_address(text)


def _cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str]:
    code = main(list(argv))
    err = capsys.readouterr().err.strip()
    return code, err


def test_a_non_loopback_address_without_a_token_file_is_refused(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, err = _cli(capsys, "sim", "--config", str(CONFIG_DIR / "demo-3.yaml"), "--web", "0.0.0.0:0",
                     "--out", str(tmp_path / "run"), "--no-live")
    assert code == 2 and err.startswith("gcs: error: --web: 0.0.0.0 is not a loopback address") and "\n" not in err
    assert not (tmp_path / "run").exists()  # refused before anything started


def test_token_files_must_be_private_and_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    good = tmp_path / "token"
    good.write_text("s3cret-token-of-the-operator\n")
    good.chmod(0o600)
    assert read_token_file(good) == "s3cret-token-of-the-operator"
    cases = {"open": ("x" * 20, 0o644, "readable by group or others"), "short": ("short", 0o600, "at least 16"),
             "two-lines": ("a" * 20 + "\n" + "b" * 20, 0o600, "one line"), "spaces": ("a token with spaces", 0o600, "one line")}
    for name, (text, mode, message) in cases.items():
        path = tmp_path / name
        path.write_text(text)
        path.chmod(mode)
        with pytest.raises(ConfigError, match=message):
            read_token_file(path)
    code, err = _cli(capsys, "view", str(ROOT / "docs/results/demo-3-replay"), "--web-token-file", str(tmp_path / "missing"))
    assert code == 2 and err.startswith("gcs: error: --web-token-file:") and "does not exist" in err


def test_gcs_view_refuses_what_it_cannot_replay(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, err = _cli(capsys, "view", str(tmp_path / "nowhere"))
    assert code == 2 and "RUN_DIR:" in err and "is not a folder" in err
    code, err = _cli(capsys, "view", str(tmp_path))
    assert code == 2 and "has no metrics.jsonl" in err
    (tmp_path / "metrics.jsonl").write_text((ROOT / "docs/results/demo-3-replay/metrics.jsonl").read_text())
    code, err = _cli(capsys, "view", str(tmp_path))
    assert code == 2 and err.startswith("gcs: error: --config:") and "no scene.json" in err
    code, err = _cli(capsys, "view", str(ROOT / "docs/results/demo-3-replay"), "--speed", "0")
    assert code == 2 and "--speed" in err


@pytest.mark.realtime
def test_gcs_demo_serves_its_virtual_mission_while_it_flies(tmp_path: Path, spawn: Any) -> None:
    """The demo on the virtual clock flies in slices; between them the same loop serves the page."""
    log = tmp_path / "demo.log"
    with open(log, "w") as sink:
        proc = spawn(gcs_command("demo", "--config", str(CONFIG_DIR / "demo-3.yaml"), "--duration", "200", "--no-live", "--out",
                                 str(tmp_path / "run"), "--web", "127.0.0.1:0"),
                     stdout=sink, stderr=subprocess.STDOUT, env=child_env())
    url = wait_for_line(log, "web view at", proc).split("web view at ")[1].strip()
    seen: list[float] = []
    deadline = time.monotonic() + 120.0
    while proc.poll() is None and time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(url + "api/state", timeout=10) as r:
                state: dict[str, Any] = json.loads(r.read())
        except OSError:  # the demo ended between two looks
            break
        seen.append(state["frame"]["t_s"])
        assert state["mode"] == "live" and state["frame"]["clock"]["speedup"] is None  # as fast as it can
        time.sleep(0.05)
    assert proc.wait(timeout=120) == 0
    assert len(seen) >= 3 and seen == sorted(seen) and seen[-1] > seen[0], seen
    assert (tmp_path / "run" / "scene.json").is_file() and (tmp_path / "run" / "report.md").is_file()
    assert os.path.getsize(tmp_path / "run" / "metrics.jsonl") > 0
