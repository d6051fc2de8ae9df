"""``gcs demo`` and ``gcs experiment``: parsers, the bundled config, a short demo end to end."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from conftest import CONFIG_DIR

from gcs.cli.demo import default_config_path, expected_mission_s
from gcs.cli.main import build_parser, main
from gcs.config.loader import load_config


def test_commands_are_registered() -> None:
    parser = build_parser()
    args = parser.parse_args(["experiment", "persistent", "--law", "all", "--predictive", "--duration", "60"])
    assert (args.law, args.predictive, args.duration) == ("all", True, 60.0)
    args = parser.parse_args(["demo", "--realtime", "--speedup", "2"])
    assert args.realtime and args.speedup == 2.0 and args.duration is None
    assert parser.parse_args(["experiment", "fig4"]).func.__name__ == "cmd_fig4"


def test_bundled_config_is_found_from_elsewhere(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    path = default_config_path()
    assert path == (CONFIG_DIR / "persistent-7.yaml").resolve()
    cfg = load_config(path)
    assert len(cfg.vehicles) == 7 and cfg.mission.field_count == 6
    assert 13000.0 < expected_mission_s(cfg) < 15500.0  # ~4 h, 84 sorties


def test_unknown_law_is_a_clean_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["experiment", "persistent", "--law", "bogus", "--config", str(CONFIG_DIR / "demo-3.yaml")]) == 2
    assert "unknown law 'bogus'" in capsys.readouterr().err


def test_short_demo_writes_a_report_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "demo"
    code = main(["demo", "--config", str(CONFIG_DIR / "demo-3.yaml"), "--duration", "40", "--no-live",
                 "--out", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    assert f"report: {out}" in printed and "dockings 2/2" in printed
    for name in ("formation.png", "coverage.png", "voltages.png", "summary.json", "report.md", "events.jsonl"):
        assert (out / name).stat().st_size > 200, name
    assert json.loads((out / "summary.json").read_text())["finished"] is True


def test_experiment_persistent_reuses_a_finished_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["experiment", "persistent", "--config", str(CONFIG_DIR / "demo-3.yaml"), "--duration", "30", "--no-live",
            "--out", str(tmp_path / "report"), "--runs-dir", str(tmp_path / "runs")]
    assert main(argv) == 0
    first = json.loads((tmp_path / "report" / "persistent-summary.json").read_text())
    assert main(argv + ["--reuse"]) == 0
    assert "lloyd-reactive: reusing" in capsys.readouterr().out
    second = json.loads((tmp_path / "report" / "persistent-summary.json").read_text())
    assert second["runs"][0]["mean_coverage"] == first["runs"][0]["mean_coverage"]
    assert (tmp_path / "report" / "README-section.md").is_file()
    assert (tmp_path / "report" / "lloyd-reactive" / "coverage.png").is_file()


@pytest.mark.realtime
def test_demo_over_real_udp_writes_a_report_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # demo-3 with a generous heartbeat timeout: a loaded machine can stall this process for a
    # second, a few mission seconds at 2x (link loss has its own tests, in virtual time); 2x: the
    # service and the fleet need ~0.08 CPU s per mission s, which a loaded machine still has.
    doc = yaml.safe_load((CONFIG_DIR / "demo-3.yaml").read_text())
    doc["battery_model"] = str(CONFIG_DIR / doc["battery_model"])
    doc["link"]["heartbeat_timeout_s"] = 10.0
    (tmp_path / "demo-3.yaml").write_text(yaml.safe_dump(doc))
    out = tmp_path / "udp"
    code = main(["demo", "--config", str(tmp_path / "demo-3.yaml"), "--realtime", "--speedup", "2",
                 "--duration", "20", "--no-live", "--out", str(out)])
    printed = capsys.readouterr().out
    assert code == 0, printed
    assert "real UDP on 127.0.0.1 at 2x" in printed and f"report: {out}" in printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["finished"] and summary["dockings"] == summary["dockings_ok"] == 2
    assert (out / "coverage.png").stat().st_size > 1000 and (out / "telemetry.tlog").stat().st_size > 1000
