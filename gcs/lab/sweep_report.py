"""A sweep's cells as a Markdown table and as plots of each metric against each axis.

``plot_cells(cells, cell_axes, folder)`` draws, for each metric of ``PLOT_METRICS`` and each cell
axis with at least two values, ``<metric>-vs-<axis>.png``: the cells' means against that axis,
one line per combination of the other cell axes, with the 95 % confidence interval as error
bars where there are two replicates or more. ``cells_markdown`` renders the cells for a README.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

PLOT_METRICS = ("mean_coverage", "min_coverage", "dockings_ok", "failsafe", "min_air_voltage_v")
LABELS = {"mean_coverage": "mean coverage", "min_coverage": "min coverage", "dockings_ok": "dockings succeeded",
          "failsafe": "fail-safe activations", "min_air_voltage_v": "min air voltage (V)"}
DPI = 110


def _num(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _fmt(value: Any, spec: str = ".3f") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return format(value, spec) if _num(value) else str(value)


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text)


def plot_cells(cells: Sequence[Mapping[str, Any]], cell_axes: Sequence[str], folder: Path,
               metrics: Sequence[str] = PLOT_METRICS) -> list[Path]:
    """The plots described in the module docstring; returns their paths."""
    out: list[Path] = []
    for axis in cell_axes:
        values = list(dict.fromkeys(c[axis] for c in cells))
        if len(values) < 2:
            continue
        numeric = all(_num(v) for v in values)
        others = [a for a in cell_axes if a != axis]
        groups: dict[tuple[Any, ...], list[Mapping[str, Any]]] = {}
        for c in cells:
            groups.setdefault(tuple(c[a] for a in others), []).append(c)
        folder.mkdir(parents=True, exist_ok=True)
        for metric in metrics:
            fig, ax = plt.subplots(figsize=(6.0, 3.8))
            for group, members in groups.items():
                pts = [c for c in members if c.get(f"{metric}.mean") is not None]
                if not pts:
                    continue
                xs = [float(c[axis]) if numeric else float(values.index(c[axis])) for c in pts]
                ys = [float(c[f"{metric}.mean"]) for c in pts]
                lo = [y - c[f"{metric}.ci_lo"] if c.get(f"{metric}.ci_lo") is not None else 0.0 for y, c in zip(ys, pts)]
                hi = [c[f"{metric}.ci_hi"] - y if c.get(f"{metric}.ci_hi") is not None else 0.0 for y, c in zip(ys, pts)]
                label = ", ".join(f"{a}={_fmt(v, 'g')}" for a, v in zip(others, group)) or "all"
                ax.errorbar(xs, ys, yerr=[lo, hi], marker="o", capsize=3, label=label)
            if not numeric:
                ax.set_xticks(range(len(values)), [str(v) for v in values])
            ax.set_xlabel(axis)
            ax.set_ylabel(LABELS.get(metric, metric))
            ax.set_title(f"{LABELS.get(metric, metric)} vs {axis} (mean, 95 % CI)", fontsize=10)
            ax.grid(alpha=0.3)
            if len(groups) > 1:
                ax.legend(fontsize=7)
            fig.tight_layout()
            path = folder / f"{_slug(metric)}-vs-{_slug(axis)}.png"
            fig.savefig(path, dpi=DPI)
            plt.close(fig)
            out.append(path)
    return out


def _ci(cell: Mapping[str, Any], metric: str) -> str:
    mean, lo, hi = (cell.get(f"{metric}.{s}") for s in ("mean", "ci_lo", "ci_hi"))
    if mean is None:
        return "n/a"
    return f"{mean:.3f}" if lo is None else f"{mean:.3f} [{lo:.3f}, {hi:.3f}]"


def cells_markdown(cells: Sequence[Mapping[str, Any]], cell_axes: Sequence[str]) -> str:
    """A Markdown table of the cells: axes, runs (failed), mean coverage with its 95 % CI, the
    worst min coverage, the worst min air voltage, the most fail-safes, mean dockings."""
    head = [*cell_axes, "runs (failed)", "mean coverage [95 % CI]", "worst min coverage",
            "worst min air voltage (V)", "max fail-safes", "mean dockings ok"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c in cells:
        cols = [_fmt(c[a], "g") for a in cell_axes]
        cols += [f"{c['runs']} ({c['failed']})", _ci(c, "mean_coverage"), _fmt(c.get("min_coverage.worst")),
                 _fmt(c.get("min_air_voltage_v.worst"), ".2f"), _fmt(c.get("failsafe.worst"), ".0f"),
                 _fmt(c.get("dockings_ok.mean"), ".1f")]
        lines.append("| " + " | ".join(cols) + " |")
    return "\n".join(lines) + "\n"
