"""Helpers of the sweep tests: short sweeps of config/demo-3.yaml (2 vehicles in the field, shrunk
packs): 15 mission seconds per run, then everyone comes home (about 30 mission seconds, a second
or two of CPU each), on links with 10 % loss so that the seeds differ."""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml
from scipy import stats

from gcs.lab.sweep import MACHINE_COLUMNS

CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"
SHORT_SET = {"mission.duration_s": 15}


def write_spec(folder: Path, axes: Mapping[str, Any], fixed: Mapping[str, Any] | None = None,
               base: str | Path = CONFIG_DIR / "demo-3.yaml", **extra: Any) -> Path:
    """A sweep spec file in ``folder``."""
    spec = {"base": str(base), "set": dict(SHORT_SET if fixed is None else fixed), "axes": dict(axes)} | extra
    path = folder / "sweep.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False), encoding="utf-8")
    return path


def spec_rows(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Rows without the machine-dependent columns (wall time)."""
    return [{k: v for k, v in r.items() if k not in MACHINE_COLUMNS} for r in rows]


def recompute_cells(rows: Sequence[Mapping[str, Any]], cell_axes: Sequence[str],
                    metrics: Sequence[str]) -> dict[tuple[Any, ...], dict[str, Any]]:
    """Per-cell mean, sample std and 95 % t-interval by the statistics module and scipy.stats
    (independent of gcs.lab.aggregate)."""
    groups: dict[tuple[Any, ...], list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(r[a] for a in cell_axes), []).append(r)
    out = {}
    for cell, members in groups.items():
        agg: dict[str, Any] = {"runs": len(members), "failed": sum(r["status"] != "ok" for r in members)}
        for m in metrics:
            xs = [float(r[m]) for r in members if r["status"] == "ok" and r.get(m) is not None]
            agg[f"{m}.n"] = len(xs)
            agg[f"{m}.mean"] = statistics.fmean(xs) if xs else None
            if len(xs) >= 2:
                sd = statistics.stdev(xs)
                agg[f"{m}.std"] = sd
                if sd > 0:
                    lo, hi = stats.t.interval(0.95, len(xs) - 1, loc=statistics.fmean(xs), scale=sd / math.sqrt(len(xs)))
                else:
                    lo = hi = statistics.fmean(xs)
                agg[f"{m}.ci_lo"], agg[f"{m}.ci_hi"] = float(lo), float(hi)
        out[cell] = agg
    return out
