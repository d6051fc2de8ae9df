"""``gcs battery fit`` refuses what it must not fly on: a fit far from its samples (noise, load
steps) and a voltage column that is not a pack's in volts (millivolts, a single cell)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gcs.battery.files import load_voltage_model
from gcs.battery.model import fit_voltage_model
from gcs.battery.plausibility import fit_problem, pack_voltage_problem, plausible_cell_counts
from gcs.cli.battery import main

SHIPPED = Path(__file__).resolve().parents[2] / "config" / "battery" / "lipo3s-hover.yaml"


def hover_log(path: Path, noise_v: float, scale: float = 1.0, header: str = "t_s,voltage", seed: int = 5,
              cells_of: int = 1) -> None:
    """A 2 Hz hover log of the shipped 3S model with Gaussian noise, voltages x ``scale`` and / ``cells_of``."""
    truth = load_voltage_model(SHIPPED)
    t = np.arange(0.0, 1000.0, 0.5)
    v = (np.asarray(truth.voltage_v(t)) + np.random.default_rng(seed).normal(0.0, noise_v, t.size)) / cells_of
    path.write_text(header + "\n" + "".join(f"{a:.1f},{b * scale:.6f}\n" for a, b in zip(t, v)))


def _fit(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main(["battery", "fit", *args])
    err = capsys.readouterr().err
    return code, err


@pytest.mark.parametrize(("noise_mv", "accepted"), [(2.0, True), (10.0, True), (80.0, False), (500.0, False)])
def test_noisy_logs_are_refused_above_the_rmse_bound(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                     noise_mv: float, accepted: bool) -> None:
    log = tmp_path / "hover.csv"
    hover_log(log, noise_mv * 1e-3)
    code, err = _fit([str(log)], capsys)
    assert (code == 0) == accepted, err
    assert (tmp_path / "hover.yaml").exists() == accepted
    if not accepted:
        assert code == 2 and err.count("\n") == 1 and err.startswith("gcs: error: battery fit:")
        assert "RMSE" in err  # 500 mV of noise is refused earlier: the fit is not even monotone


def test_max_rmse_relaxes_the_bound_and_max_error_bounds_spikes(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "hover.csv"
    hover_log(log, 0.080)
    assert _fit([str(log), "--max-rmse-mv", "200", "--max-error-mv", "1000"], capsys)[0] == 0
    assert "--max-rmse-mv 200" in (tmp_path / "hover.yaml").read_text()
    # A clean log with one 400 mV spike: RMSE stays low, the largest error does not.
    hover_log(log, 0.002)
    lines = log.read_text().splitlines()
    t, v = lines[900].split(",")
    lines[900] = f"{t},{float(v) - 0.4:.6f}"
    log.write_text("\n".join(lines) + "\n")
    code, err = _fit([str(log)], capsys)
    assert code == 2 and "largest error" in err and "--max-error-mv" in err
    assert _fit([str(log), "--max-error-mv", "500"], capsys)[0] == 0
    assert _fit([str(log), "--max-rmse-mv", "-3"], capsys)[1].startswith("gcs: error: battery fit: --max-rmse-mv")


def test_millivolts_read_as_volts_and_volts_read_as_millivolts(tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    mv = tmp_path / "mv.csv"
    hover_log(mv, 0.002, scale=1000.0)  # a column named "voltage" holding millivolts
    code, err = _fit([str(mv)], capsys)
    assert code == 2 and "look like millivolts: pass --v-unit mV" in err and err.count("\n") == 1
    assert not (tmp_path / "mv.yaml").exists()
    assert _fit([str(mv), "--v-unit", "mV"], capsys)[0] == 0
    volts = tmp_path / "v.csv"
    hover_log(volts, 0.002, header="t_s,voltage_mv")  # named _mv, holds volts
    code, err = _fit([str(volts)], capsys)
    assert code == 2 and "volts read as millivolts: pass --v-unit V" in err
    assert _fit([str(volts), "--v-unit", "V"], capsys)[0] == 0


def test_a_per_cell_log_is_refused_unless_the_pack_is_1s(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cell = tmp_path / "cell.csv"
    hover_log(cell, 0.001, cells_of=3)
    code, err = _fit([str(cell)], capsys)
    assert code == 2 and "one cell's, not a pack's" in err and "--cells 1" in err
    assert _fit([str(cell), "--cells", "1"], capsys)[0] == 0
    code, err = _fit([str(cell), "--cells", "3"], capsys)
    assert code == 2 and "not those of a 3-cell pack" in err


def test_cell_counts_in_closed_form() -> None:
    assert plausible_cell_counts([12.6, 9.9]) == [3, 4]  # 4.2/3.3 V per cell as 3S, 3.15/2.475 as 4S
    assert plausible_cell_counts([4.2, 3.3]) == [1]
    assert plausible_cell_counts([12600.0, 9900.0]) == []
    assert plausible_cell_counts([100.8, 80.0]) == [23, 24]  # 24S full: 4.2 V; 23S: 4.38 V
    assert pack_voltage_problem([12.6, 11.0]) is None
    assert pack_voltage_problem([12.6, 11.0], cells=3) is None
    assert "not a pack's" in (pack_voltage_problem([0.0126, 0.011]) or "")


def test_fit_problem_against_the_report() -> None:
    t = np.linspace(0.0, 100.0, 200)
    v = 12.6 - 0.01 * t
    _, report = fit_voltage_model(t, v + np.where(np.arange(t.size) % 2 == 0, 0.05, -0.05), degree=3)
    assert report.rmse_v == pytest.approx(0.05, rel=0.05)  # +-50 mV square wave about the line
    assert "RMSE is 50" in (fit_problem(report, max_rmse_v=0.03) or "")
    assert fit_problem(report, max_rmse_v=0.06, max_error_v=0.06) is None
    assert "largest error" in (fit_problem(report, max_rmse_v=0.06, max_error_v=0.04) or "")
