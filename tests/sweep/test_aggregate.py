"""Per-cell aggregates against independent computations: the t critical value against its closed
forms (df 1 and 2) and scipy.stats; mean, sample std and the 95 % interval against the statistics
module and scipy.stats.t.interval; worst cases, failed runs and unknown metrics by hand."""

from __future__ import annotations

import math
import statistics
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from gcs.lab.aggregate import aggregate, describe_sample, t_critical
from gcs.lab.sweep_report import cells_markdown, plot_cells
from tests.sweep.sweep_helpers import recompute_cells


def test_t_critical_closed_forms() -> None:
    assert t_critical(1) == pytest.approx(math.tan(math.pi * 0.475), rel=1e-12)  # Cauchy: tan(pi (p - 1/2))
    p = 0.975
    assert t_critical(2) == pytest.approx((2 * p - 1) / math.sqrt(2 * p * (1 - p)), rel=1e-12)
    assert t_critical(100000) == pytest.approx(stats.norm.ppf(0.975), rel=1e-4)
    for df in range(3, 40):
        assert t_critical(df) == pytest.approx(stats.t.ppf(0.975, df), rel=1e-10)
    with pytest.raises(ValueError, match="degrees of freedom"):
        t_critical(0)


@pytest.mark.parametrize("n", [2, 3, 5, 10, 31])
def test_sample_statistics_match_scipy(n: int) -> None:
    x = np.random.default_rng(n).normal(0.9, 0.05, n).tolist()
    d = describe_sample(x)
    lo, hi = stats.t.interval(0.95, n - 1, loc=statistics.fmean(x), scale=stats.sem(x))
    assert d["n"] == n
    assert d["mean"] == pytest.approx(statistics.fmean(x), rel=1e-12)
    assert d["std"] == pytest.approx(statistics.stdev(x), rel=1e-12)
    assert d["ci_lo"] == pytest.approx(lo, rel=1e-12) and d["ci_hi"] == pytest.approx(hi, rel=1e-12)
    assert d["worst"] == min(x)
    assert describe_sample(x, worst_is_max=True)["worst"] == max(x)


def test_small_samples_have_no_interval() -> None:
    assert describe_sample([]) == {"n": 0, "mean": None, "std": None, "ci_lo": None, "ci_hi": None, "worst": None}
    assert describe_sample([0.5]) == {"n": 1, "mean": 0.5, "std": None, "ci_lo": None, "ci_hi": None, "worst": 0.5}


def _rows() -> list[dict[str, object]]:
    rng = np.random.default_rng(7)
    rows: list[dict[str, object]] = []
    for law in ("paper", "lloyd"):
        for seed in range(4):
            rows.append({"control.law": law, "sim.seed": seed, "status": "ok",
                         "mean_coverage": float(rng.uniform(0.8, 1.0)), "min_coverage": float(rng.uniform(0.5, 0.8)),
                         "failsafe": int(rng.integers(0, 3)), "min_air_voltage_v": float(rng.uniform(10.0, 11.0)),
                         "mean_handover_dip": None if seed == 0 else float(rng.uniform(0.6, 0.9))})
    rows.append({"control.law": "paper", "sim.seed": 4, "status": "failed", "error": "Traceback ..."})
    return rows


def test_cells_match_a_recomputation() -> None:
    rows = _rows()
    metrics = ("mean_coverage", "min_coverage", "failsafe", "min_air_voltage_v", "mean_handover_dip")
    cells = aggregate(rows, ["control.law"], metrics)
    expected = recompute_cells(rows, ["control.law"], metrics)
    assert [c["control.law"] for c in cells] == ["paper", "lloyd"]
    for c in cells:
        e = expected[(c["control.law"],)]
        for k, v in e.items():
            assert c[k] == pytest.approx(v, rel=1e-12), k
    paper = cells[0]
    assert paper["runs"] == 5 and paper["failed"] == 1 and paper["mean_coverage.n"] == 4
    assert paper["mean_handover_dip.n"] == 3  # the unknown one is left out, not counted as 0
    ok = [r for r in rows if r["control.law"] == "paper" and r["status"] == "ok"]
    assert paper["min_coverage.worst"] == min(r["min_coverage"] for r in ok)  # type: ignore[type-var]
    assert paper["failsafe.worst"] == max(r["failsafe"] for r in ok)  # type: ignore[type-var]
    assert paper["min_air_voltage_v.worst"] == min(r["min_air_voltage_v"] for r in ok)  # type: ignore[type-var]


def test_markdown_and_plots_of_cells(tmp_path: Path) -> None:
    cells = aggregate(_rows(), ["control.law", "sim.seed"])
    text = cells_markdown(cells, ["control.law", "sim.seed"])
    assert len(text.splitlines()) == 2 + len(cells) and "| paper | 0 | 1 (0) |" in text
    paths = plot_cells(aggregate(_rows(), ["control.law"]), ["control.law"], tmp_path, metrics=["mean_coverage"])
    assert [p.name for p in paths] == ["mean_coverage-vs-control.law.png"]
    assert paths[0].stat().st_size > 1000
