"""``gcs battery fit`` end to end on temporary CSV files."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from gcs.battery.files import load_voltage_model
from gcs.cli.battery import main

SHIPPED = Path(__file__).resolve().parents[2] / "config" / "battery" / "lipo3s-hover.yaml"


def write_noisy_log(path: Path, header: str = "time_boot_ms,voltage_mv,current_a") -> np.ndarray:
    """A 10 Hz hover log from the shipped model, 4 mV noise, 1 mV quantised, a few gaps."""
    truth = load_voltage_model(SHIPPED)
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 1050.0, 0.1)
    v_mv = np.round((np.asarray(truth.voltage_v(t)) + rng.normal(0.0, 0.004, t.size)) * 1000.0)
    lines = [header]
    for i, (ti, vi) in enumerate(zip(t, v_mv)):
        cell = "" if i % 997 == 5 else f"{vi:.0f}"  # empty voltage cells are skipped
        lines.append(f"{ti * 1000.0:.0f},{cell},7.1")
    path.write_text("\n".join(lines) + "\n")
    return t


def test_fit_noisy_log_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv_path = tmp_path / "hover.csv"
    write_noisy_log(csv_path)
    out = tmp_path / "model.yaml"
    assert main(["battery", "fit", str(csv_path), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "'time_boot_ms' (time), 'voltage_mv' (voltage)" in printed
    assert "incomplete rows skipped" in printed
    assert "RMSE" in printed and "monotone    yes" in printed and f"wrote {out}" in printed
    assert "11.00 V at" in printed
    fitted = load_voltage_model(out)
    truth = load_voltage_model(SHIPPED)
    assert fitted.window_s == pytest.approx((0.0, 1049.9))
    grid = np.linspace(0.0, 1049.0, 500)
    assert np.max(np.abs(np.asarray(fitted.voltage_v(grid)) - truth.voltage_v(grid))) < 3e-3
    assert fitted.time_at_voltage_s(11.0) == pytest.approx(truth.time_at_voltage_s(11.0), abs=2.0)
    doc = yaml.safe_load(out.read_text())
    assert doc["fit"]["rmse_v"] == pytest.approx(0.004, rel=0.15)  # the noise level
    assert doc["source"]["file"] == "hover.csv"
    assert "gcs battery fit" in doc["source"]["note"]


def test_explicit_columns_default_out_and_trimming(tmp_path: Path) -> None:
    csv_path = tmp_path / "log.csv"
    t = np.arange(0.0, 400.0, 1.0)
    v = 12.4 - 0.003 * t - 1e-9 * t**3
    csv_path.write_text("secs,pack\n" + "".join(f"{a},{b}\n" for a, b in zip(t, v)))
    args = ["battery", "fit", str(csv_path), "--t-column", "secs", "--v-column", "PACK",
            "--degree", "5", "--t-max", "300", "--v-min", "11.0"]
    assert main(args) == 0
    doc = yaml.safe_load((tmp_path / "log.yaml").read_text())
    assert doc["degree"] == 5 and doc["window_s"] == [0.0, 300.0]
    assert "--t-max 300.0" in doc["source"]["note"] and "--degree 5" in doc["source"]["note"]


@pytest.mark.parametrize(
    ("content", "extra", "message"),
    [
        ("t_s,V_pack\n0,12.0\n1,11.9\n", ["--v-column", "volts"], "no column 'volts'"),
        ("t_s,amps\n0,1\n1,1\n", [], "no voltage column found.*columns: t_s, amps"),
        ("t_s,V_pack\n0,12.0\n1,abc\n", [], "row 3, column 'V_pack': 'abc' is not a number"),
        ("", [], "empty file"),
        ("t_s,V_pack\n0,12.0\n1,11.9\n2,11.8\n", [], "too few samples"),
        ("t_s,V_pack\n" + "".join(f"{i},{10 + 0.01 * i}\n" for i in range(40)), [],
         "does not fall"),
    ],
)
def test_bad_csv_gives_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                     content: str, extra: list[str], message: str) -> None:
    csv_path = tmp_path / "bad.csv"
    csv_path.write_text(content)
    assert main(["battery", "fit", str(csv_path), *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("gcs: error: battery fit:") and err.count("\n") == 1
    assert re.search(message, err), err
    assert not (tmp_path / "bad.yaml").exists()


def test_missing_file_and_bare_battery_command(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["battery", "fit", str(tmp_path / "nope.csv")]) == 2
    assert "cannot read" in capsys.readouterr().err
    assert main(["battery"]) == 2
    assert "fit" in capsys.readouterr().out


def test_wired_into_the_gcs_command(tmp_path: Path) -> None:
    gcs_main = pytest.importorskip("gcs.cli.main").main
    csv_path = tmp_path / "hover.csv"
    write_noisy_log(csv_path)
    out = tmp_path / "m.yaml"
    assert gcs_main(["battery", "fit", str(csv_path), "--out", str(out)]) == 0
    assert load_voltage_model(out).is_monotone()
