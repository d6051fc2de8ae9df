"""The report folder: valid, non-blank PNGs, a complete summary.json, a report.md against the paper;
Fig. 4 (the Lyapunov decay) and the side-by-side comparison."""

from __future__ import annotations

import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.image as mpimg  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from gcs.config.schema import MissionConfig  # noqa: E402
from gcs.lab.experiments import (  # noqa: E402
    SUMMARY_FIELDS,
    PersistentResult,
    load_persistent,
    run_fig4,
)
from gcs.lab.report import (
    metric_series,
    snapshot_times,
    write_comparison,
    write_fig4_report,
    write_run_report,
)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def assert_png_with_content(path: Path, min_px: int = 200) -> None:
    """A valid PNG, reasonably sized, whose pixels are not all one colour."""
    assert path.read_bytes()[:8] == PNG_SIGNATURE, path
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] >= min_px and img.shape[1] >= min_px, img.shape
    rgb = img[..., :3]
    assert float(rgb.std()) > 0.02, f"{path} looks blank"
    # not just a frame: a good share of pixels differ from the background
    background = np.median(rgb.reshape(-1, 3), axis=0)
    assert np.mean(np.any(np.abs(rgb - background) > 0.1, axis=-1)) > 0.01
    assert plt.get_fignums() == []  # every figure was closed


def test_run_report_files_exist_and_are_non_trivial(reactive_run: PersistentResult, tmp_path: Path) -> None:
    paths = write_run_report(reactive_run, tmp_path)
    for key in ("formation", "coverage", "voltages"):
        assert_png_with_content(paths[key])
    summary = json.loads(paths["summary"].read_text())
    assert set(SUMMARY_FIELDS) <= set(summary)
    for key in ("mean_coverage", "std_coverage", "min_air_voltage_v", "wall_s", "realtime_factor", "mission_s"):
        assert isinstance(summary[key], float) and math.isfinite(summary[key]) and summary[key] >= 0.0, key
    assert summary["dockings_ok"] == summary["dockings"] > 0
    b = summary["breakdown"]
    assert 0.0 < b["handover_fraction"] < 1.0 and b["handover_mean"] < b["steady_mean"]
    text = paths["report"].read_text()
    assert "| dockings succeeded / attempted | 4/4 | 84/84 |" in text
    assert f"{summary['mean_coverage']:.3f}" in text and "falls short of the paper's 0.95" in text


def test_snapshots_show_the_covering_formation(reactive_run: PersistentResult) -> None:
    times = snapshot_times(reactive_run)
    assert 3 <= len(times) <= 6 and len(set(times)) == len(times)
    series = metric_series(reactive_run.metrics)
    k = int(np.searchsorted(series["t_s"], times[1]))
    assert list(series["phase"][k]).count("cover") == 2  # the full formation, just after the window opens


def test_run_report_regenerates_from_the_run_folder(reactive_run: PersistentResult, demo_cfg: MissionConfig,
                                                     tmp_path: Path) -> None:
    assert reactive_run.out_dir is not None
    again = load_persistent(reactive_run.cfg, reactive_run.out_dir)
    for key in ("mean_coverage", "std_coverage", "dockings", "dockings_ok", "failsafe", "window_end_s"):
        assert again.summary[key] == pytest.approx(reactive_run.summary[key]), key
    paths = write_run_report(again, tmp_path)
    assert_png_with_content(paths["coverage"])


def test_fig4_shared_gain_meets_the_bound_and_every_law_decays(demo_cfg: MissionConfig, tmp_path: Path) -> None:
    result = run_fig4(demo_cfg, duration_s=0.4, dt_s=2e-3, record_every=5)
    assert int(np.sum(result.voltages0_v > result.v_crit_v)) == 5 and len(result.voltages0_v) == 8
    assert result.decay_rate["shared-gain"] == pytest.approx(result.kappa, rel=0.03)
    for law, e in result.e_c.items():
        assert e[0] == pytest.approx(result.bound[0]) and e[-1] < 0.9 * e[0], law
    assert result.bound[-1] == pytest.approx(result.bound[0] * math.exp(-result.kappa * 0.4))
    paths = write_fig4_report(result, tmp_path)
    assert_png_with_content(paths["fig4"])
    data = json.loads(paths["json"].read_text())
    assert set(data["decay_rate"]) == {"paper", "shared-gain", "lloyd"}


def test_comparison_table_and_readme_section(reactive_run: PersistentResult, predictive_run: PersistentResult,
                                             tmp_path: Path) -> None:
    paths = write_comparison([reactive_run.summary, predictive_run.summary], tmp_path, "gcs experiment persistent")
    assert_png_with_content(paths["comparison"])
    data = json.loads(paths["summary"].read_text())
    assert data["paper"]["dockings"] == 84 and len(data["runs"]) == 2
    text = paths["readme"].read_text()
    assert "| paper (IROS 2011) | 0.95 | 0.03 | 84/84 | 0 | n/a | ~4 h |" in text
    assert f"| `lloyd`, predictive | {predictive_run.summary['mean_coverage']:.3f} |" in text
    assert "gcs experiment persistent" in text and "`lloyd` " in text and "->" in text
