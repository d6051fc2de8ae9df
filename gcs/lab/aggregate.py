"""Per-cell aggregates of a sweep's runs: mean, standard deviation, a 95 % confidence interval
and the worst case of each metric over the replicates (seeds) of a cell.

A cell is one combination of the sweep's cell axes (every axis but the replicates). Over the
cell's finished runs (``status == "ok"``) whose metric is known (not None), with n values
x_1..x_n: ``mean``; ``std`` the sample standard deviation (ddof 1; None for n < 2); the
Student-t interval ``mean -/+ t_{0.975, n-1} std / sqrt(n)`` (None for n < 2); ``worst`` the
minimum for metrics where low is bad (coverage, voltage, dockings), the maximum for fail-safes.
A cell also counts its runs and its failed runs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from scipy import special

METRICS = ("mean_coverage", "min_coverage", "std_coverage", "dockings", "dockings_ok", "failsafe",
           "launches", "min_air_voltage_v", "mean_handover_dip")
"""The summary fields aggregated per cell (``gcs.lab.experiments.summarize``)."""
WORST_IS_MAX = frozenset({"failsafe", "std_coverage"})
"""Metrics whose worst case is the largest value (for the others it is the smallest)."""
CONFIDENCE = 0.95


def t_critical(df: int, confidence: float = CONFIDENCE) -> float:
    """The two-sided Student-t critical value t_{(1 + confidence) / 2, df} (df >= 1)."""
    if df < 1:
        raise ValueError(f"degrees of freedom must be >= 1, got {df}")
    return float(special.stdtrit(df, 0.5 + confidence / 2.0))


def describe_sample(values: Sequence[float], worst_is_max: bool = False,
                    confidence: float = CONFIDENCE) -> dict[str, float | int | None]:
    """n, mean, std, ci_lo, ci_hi and worst of ``values`` (see the module docstring); all None
    but n when there are none."""
    x = np.asarray(values, dtype=float)
    n = int(x.size)
    if n == 0:
        return {"n": 0, "mean": None, "std": None, "ci_lo": None, "ci_hi": None, "worst": None}
    mean = float(x.mean())
    worst = float(x.max() if worst_is_max else x.min())
    if n < 2:
        return {"n": 1, "mean": mean, "std": None, "ci_lo": None, "ci_hi": None, "worst": worst}
    std = float(x.std(ddof=1))
    half = t_critical(n - 1, confidence) * std / math.sqrt(n)
    return {"n": n, "mean": mean, "std": std, "ci_lo": mean - half, "ci_hi": mean + half, "worst": worst}


def cell_of(row: Mapping[str, Any], cell_axes: Sequence[str]) -> tuple[Any, ...]:
    """The cell a run belongs to: its values of the cell axes."""
    return tuple(row[a] for a in cell_axes)


def aggregate(rows: Sequence[Mapping[str, Any]], cell_axes: Sequence[str],
              metrics: Sequence[str] = METRICS) -> list[dict[str, Any]]:
    """One row per cell, in order of first appearance in ``rows``: the cell axes' values, ``runs``,
    ``failed`` and for each metric ``<metric>.n``, ``.mean``, ``.std``, ``.ci_lo``, ``.ci_hi``,
    ``.worst``."""
    groups: dict[tuple[Any, ...], list[Mapping[str, Any]]] = {}
    for row in rows:
        groups.setdefault(cell_of(row, cell_axes), []).append(row)
    out: list[dict[str, Any]] = []
    for cell, members in groups.items():
        ok = [r for r in members if r.get("status") == "ok"]
        agg: dict[str, Any] = dict(zip(cell_axes, cell))
        agg["runs"] = len(members)
        agg["failed"] = len(members) - len(ok)
        for m in metrics:
            vals = [float(r[m]) for r in ok if r.get(m) is not None]
            for stat, value in describe_sample(vals, m in WORST_IS_MAX).items():
                agg[f"{m}.{stat}"] = value
        out.append(agg)
    return out
