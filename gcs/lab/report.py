"""Plots and reports of the experiments (matplotlib, Agg backend: headless).

- ``write_run_report(result, folder)``: one persistent run: ``formation.png`` (Fig. 5-like
  snapshots: Voronoi cells of the covering vehicles, sensor discs, bases, access points, trails),
  ``coverage.png`` (Fig. 6-like coverage quality over time, the paper's window shaded),
  ``voltages.png`` (each vehicle's voltage with v_s, v_crit and v_empty), ``summary.json`` and a
  short ``report.md`` comparing the run with the paper.
- ``write_fig4_report(result, folder)``: ``fig4.png`` (E_C(t) per law beside E_C(0) exp(-kappa t)
  on a log axis) and ``fig4.json``.
- ``write_comparison(summaries, folder)``: several runs side by side: ``persistent-summary.json``,
  ``comparison.png`` and ``README-section.md`` (the results table against the paper).

Plots draw east on the horizontal axis and north on the vertical (docs/DESIGN.md).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Circle, Polygon  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from gcs.config.schema import MissionConfig
from gcs.control import compute_partition  # noqa: E402
from gcs.lab.experiments import (
    CEILING_SIX_DISCS_3_2,
    PAPER,
    Fig4Result,
    PersistentResult,
    handovers,
)

FLYING = frozenset({"transit_in", "cover", "failsafe", "exit"})
TRAIL_S = 60.0
DPI = 110
LAW_COLOURS = {"paper": "tab:red", "shared-gain": "tab:blue", "lloyd": "tab:green"}


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _fmt(value: Any, spec: str = ".3f") -> str:
    return "n/a" if value is None or (isinstance(value, float) and not math.isfinite(value)) else format(value, spec)


# ----------------------------------------------------------------------------- series from metrics
def metric_series(metrics: Sequence[dict[str, Any]]) -> dict[str, NDArray[Any]]:
    """Arrays from metrics rows: t_s (T,), coverage (T,), and per vehicle (T, N): north_m,
    east_m, voltage_v, v_crit_v (NaN where unknown) and phase (str)."""
    t = np.array([m["t_s"] for m in metrics], dtype=float)
    cov = np.array([np.nan if m.get("coverage") is None else m["coverage"] for m in metrics], dtype=float)
    n = len(metrics[0]["vehicles"]) if metrics else 0

    def col(key: str) -> NDArray[np.float64]:
        return np.array([[np.nan if v.get(key) is None else v[key] for v in m["vehicles"]] for m in metrics],
                        dtype=float).reshape(len(metrics), n)

    phase = np.array([[v["phase"] for v in m["vehicles"]] for m in metrics], dtype=object).reshape(len(metrics), n)
    ids = [v["system_id"] for v in metrics[0]["vehicles"]] if metrics else []
    return {"t_s": t, "coverage": cov, "north_m": col("north_m"), "east_m": col("east_m"),
            "voltage_v": col("voltage_v"), "v_crit_v": col("v_crit_v"), "phase": phase,
            "system_id": np.array(ids, dtype=int)}


# ----------------------------------------------------------------------------- Fig. 5-like
def snapshot_times(result: PersistentResult, count: int = 6) -> list[float]:
    """Instants worth showing: the staggered entry, the full formation, the first hand-over
    (the leaver turning, the successor arriving), mid-window and near the end."""
    s = result.summary
    t_end = float(result.metrics[-1]["t_s"]) if result.metrics else 0.0
    start, end = float(s["window_start_s"]), float(s["window_end_s"])
    times = [0.5 * start, start + 30.0]
    hos = [h for h in handovers(result.events, result.metrics) if h.exit_s > start]
    if hos:
        h = hos[0]
        times.append((h.turn_s if h.turn_s is not None else h.exit_s - 30.0) + 25.0)
        times.append((h.entry_s if h.entry_s is not None else h.exit_s) + 3.0)
    times += [0.5 * (start + end), end - 60.0]
    out: list[float] = []
    for t in times:
        t = min(max(t, 1.0), t_end)
        if all(abs(t - u) > 1.0 for u in out):
            out.append(t)
    return sorted(out[:count])  # with the predictive hand-over the successor enters before the turn


def plot_formation(ax: Axes, cfg: MissionConfig, series: dict[str, NDArray[Any]], t_s: float) -> None:
    """One snapshot at mission time ``t_s``: Q, the covering vehicles' clipped Voronoi cells,
    sensor discs of every vehicle in the air, bases (squares), access points (triangles), trails."""
    region, density = cfg.region.shape, cfg.density.phi
    k: int = int(np.clip(np.searchsorted(series["t_s"], t_s), 0, len(series["t_s"]) - 1))
    north, east, phase = series["north_m"][k], series["east_m"][k], series["phase"][k]
    q = region.vertices_ned_m
    ax.add_patch(Polygon(q[:, ::-1], closed=True, fill=False, lw=1.5, color="black"))
    colours = plt.get_cmap("tab10")
    flying = np.array([p in FLYING for p in phase]) & np.isfinite(north) & np.isfinite(east)
    gen = np.flatnonzero(flying & np.array([p == "cover" for p in phase]))
    if len(gen):
        part = compute_partition(np.column_stack([north[gen], east[gen]]), region, density)
        for j, i in enumerate(gen.tolist()):
            cell = part.cell(j)
            if len(cell) >= 3:
                ax.add_patch(Polygon(cell[:, ::-1], closed=True, fill=True, alpha=0.12, color=colours(i % 10), lw=0.8))
                ax.add_patch(Polygon(cell[:, ::-1], closed=True, fill=False, color="grey", lw=0.6))
            c = part.centroids_ned_m[j]
            ax.plot(c[1], c[0], "x", color=colours(i % 10), ms=4)
    period_s = float(np.median(np.diff(series["t_s"]))) if len(series["t_s"]) > 1 else 1.0
    lo = max(0, k - int(TRAIL_S / max(period_s, 1e-3)))
    for i, v in enumerate(cfg.vehicles):
        colour = colours(i % 10)
        ax.plot(v.base_ned_m[1], v.base_ned_m[0], "s", color=colour, ms=5)
        ax.plot(v.access_ned_m[1], v.access_ned_m[0], "^", color=colour, ms=5)
        ax.plot([v.base_ned_m[1], v.access_ned_m[1]], [v.base_ned_m[0], v.access_ned_m[0]], ":", color=colour, lw=0.6)
        if flying[i]:
            ax.add_patch(Circle((east[i], north[i]), cfg.control.sensor_radius_m, fill=False, color=colour, lw=1.0,
                                ls="-" if phase[i] == "cover" else "--"))
            ax.plot(east[i], north[i], "o", color=colour, ms=4)
            trail = slice(lo, k + 1)
            ax.plot(series["east_m"][trail, i], series["north_m"][trail, i], "-", color=colour, lw=0.7, alpha=0.7)
    ax.set_aspect("equal")
    allpts = np.array([v.base_ned_m for v in cfg.vehicles] + list(q))
    pad = cfg.control.sensor_radius_m * 0.6
    ax.set_xlim(allpts[:, 1].min() - pad, allpts[:, 1].max() + pad)
    ax.set_ylim(allpts[:, 0].min() - pad, allpts[:, 0].max() + pad)
    cov = series["coverage"][k]
    ax.set_title(f"t = {series['t_s'][k]:.0f} s, {len(gen)} covering, CQ = {cov:.3f} (x: centroids)", fontsize=9)
    ax.tick_params(labelsize=7)


def plot_formations(result: PersistentResult, path: Path, times: Sequence[float] | None = None) -> Path:
    series = metric_series(result.metrics)
    times = list(times) if times is not None else snapshot_times(result)
    cols = min(3, len(times))
    rows = math.ceil(len(times) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.9 * rows), squeeze=False)
    for ax, t in zip(axes.flat, times):
        plot_formation(ax, result.cfg, series, t)
    for ax in list(axes.flat)[len(times):]:
        ax.axis("off")
    fig.suptitle(f"Formation ({result.summary['law']}, {result.summary['handover']} hand-over): cells, "
                 "discs (dashed: not covering), bases (squares), access points (triangles); east right, north up",
                 fontsize=9)
    fig.supxlabel("east (m)", fontsize=8)
    fig.supylabel("north (m)", fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


# ----------------------------------------------------------------------------- Fig. 6-like and voltages
def plot_coverage(result: PersistentResult, path: Path) -> Path:
    series = metric_series(result.metrics)
    s = result.summary
    fig, ax = plt.subplots(figsize=(10, 3.6))
    ax.plot(series["t_s"], series["coverage"], lw=0.6, color="tab:blue", label="coverage quality (eq 25)")
    ax.axvspan(s["window_start_s"], s["window_end_s"], color="tab:orange", alpha=0.12, label="paper's window")
    if s.get("mean_coverage") is not None:
        ax.axhline(s["mean_coverage"], color="tab:blue", ls="--", lw=1.0, label=f"mean {s['mean_coverage']:.3f}")
    ax.axhline(CEILING_SIX_DISCS_3_2, color="black", ls=":", lw=1.0, label=f"ceiling {CEILING_SIX_DISCS_3_2}")
    ax.axhline(PAPER["mean_coverage"], color="tab:red", ls=":", lw=1.0, label="paper mean 0.95")
    ax.set_xlabel("mission time (s)")
    ax.set_ylabel("coverage quality")
    ax.set_ylim(0.0, 1.0)
    ax.set_title(f"Coverage quality ({s['law']}, {s['handover']} hand-over)")
    ax.legend(loc="lower center", fontsize=7, ncol=5)
    fig.tight_layout()
    return _save(fig, path)


def plot_voltages(result: PersistentResult, path: Path) -> Path:
    series = metric_series(result.metrics)
    cfg = result.cfg
    n = len(series["system_id"])
    fig, axes = plt.subplots(n, 1, figsize=(10, 1.3 * n + 0.8), sharex=True, squeeze=False)
    t = series["t_s"]
    for i, ax in enumerate(axes[:, 0]):
        volts = series["voltage_v"][:, i]
        air = np.array([p in FLYING for p in series["phase"][:, i]])
        ax.plot(t, volts, lw=0.5, color="0.6")
        ax.plot(t, np.where(air, volts, np.nan), lw=0.8, color="tab:blue")
        ax.plot(t, np.where(air, series["v_crit_v"][:, i], np.nan), lw=0.6, color="tab:red")
        ax.axhline(cfg.control.v_s_v, color="tab:orange", ls="--", lw=0.7)
        ax.axhline(cfg.control.v_empty_v, color="black", ls=":", lw=0.7)
        ax.set_ylabel(f"#{series['system_id'][i]} V", fontsize=7)
        ax.tick_params(labelsize=7)
        ax.set_ylim(cfg.control.v_empty_v - 0.2, 12.7)
    axes[0, 0].set_title("Voltage per vehicle: blue in the air, grey docked; orange v_s, red v_crit (eq 24, "
                         "from position), black v_empty", fontsize=8)
    axes[-1, 0].set_xlabel("mission time (s)")
    fig.tight_layout()
    return _save(fig, path)


# ----------------------------------------------------------------------------- report text
def coverage_breakdown(result: PersistentResult) -> dict[str, float | None]:
    """Mean coverage in the window split into steady formation (no hand-over in progress) and
    hand-overs (from the leaver turning for home, or its successor's release, to 10 s after the
    successor enters); fractions of window time in each."""
    s = result.summary
    series = metric_series(result.metrics)
    t, cov = series["t_s"], series["coverage"]
    inwin = (t >= s["window_start_s"]) & (t <= s["window_end_s"])
    busy = np.zeros_like(inwin)
    for h in handovers(result.events, result.metrics):
        lo = min(x for x in (h.turn_s, h.release_s, h.exit_s) if x is not None)
        hi = (h.entry_s if h.entry_s is not None else h.exit_s) + 10.0
        busy |= (t >= lo) & (t <= hi)
    steady, during = inwin & ~busy, inwin & busy
    return {"steady_mean": float(np.nanmean(cov[steady])) if np.any(steady) else None,
            "handover_mean": float(np.nanmean(cov[during])) if np.any(during) else None,
            "handover_fraction": float(np.sum(during) / max(1, np.sum(inwin)))}


def _why(summary: dict[str, Any], breakdown: dict[str, float | None]) -> list[str]:
    mean = summary.get("mean_coverage")
    lines: list[str] = []
    if mean is None:
        return ["No coverage samples in the window."]
    steady, during, frac = breakdown["steady_mean"], breakdown["handover_mean"], breakdown["handover_fraction"]
    if mean >= PAPER["mean_coverage"]:
        lines.append(f"Mean coverage {mean:.3f} meets the paper's 0.95 ({100 * (mean - 0.95):+.1f} points), "
                     f"{100 * (CEILING_SIX_DISCS_3_2 - mean):.1f} points under the six-disc ceiling.")
    else:
        lines.append(f"Mean coverage {mean:.3f} falls short of the paper's 0.95 by {100 * (0.95 - mean):.1f} points "
                     f"(ceiling {CEILING_SIX_DISCS_3_2}: {100 * (CEILING_SIX_DISCS_3_2 - mean):.1f} points under).")
    if steady is not None:
        gap = CEILING_SIX_DISCS_3_2 - steady
        if gap < 0.02:
            verdict = "the law settles near the optimal configuration"
        elif summary.get("law") in ("paper", "shared-gain"):
            verdict = ("the law does not settle at the optimal configuration: its direction d_i = e_i - S_i "
                       "vanishes at configurations that are not centroidal (SPEC §3), so vehicles stall away "
                       "from their cells' centroids (see formation.png, crosses)")
        else:
            verdict = "the law does not settle at the optimal configuration"
        lines.append(f"Between hand-overs the formation holds {steady:.3f} ({100 * gap:.1f} points under the "
                     f"ceiling: {verdict}).")
    if during is not None and frac:
        lost = (steady - mean) if steady is not None else 0.0
        how = ("with the reactive scheduler (the paper's), its successor is only launched once it reaches x_E"
               if summary.get("handover") != "predictive" else
               "the predictive scheduler has launched its successor beforehand, so six vehicles keep covering")
        lines.append(f"Hand-overs take {100 * frac:.0f}% of the window at a mean of {during:.3f}: they cost "
                     f"{100 * lost:.1f} points of the mean. During a hand-over the returning vehicle's target drifts "
                     f"to its access point as alpha falls (tens of seconds below v_s); {how}.")
    if summary.get("mean_release_lead_s") is not None:
        lines.append(f"Mean release lead (successor released before the leaver's exit): "
                     f"{summary['mean_release_lead_s']:.1f} s.")
    if summary.get("mean_return_s") is not None:
        lines.append(f"A returning vehicle takes {summary['mean_return_s']:.0f} s on average from alpha = 1/2 "
                     "(v = v_s) to its access point.")
    if summary.get("failsafe"):
        lines.append(f"{summary['failsafe']} fail-safe activation(s) (the paper reports none): a returning vehicle "
                     "reached v_crit before the law brought it to x_E. Under the `paper` and `shared-gain` laws the "
                     "direction is d_i = e_i - S_i (the E_C gradient), and with alpha near 0 a vehicle can stall where "
                     "d_i ~ 0 although e_i != 0 (SPEC §3), short of x_E, holding its cell with a low-coverage "
                     "position until the fail-safe (eq 20) takes it home.")
    return lines


def report_markdown(result: PersistentResult) -> str:
    """A short report comparing one run with the paper."""
    s = result.summary
    b = coverage_breakdown(result)
    v_ok = s.get("min_air_voltage_v") is not None and s["min_air_voltage_v"] > s["v_empty_v"]
    rows = [
        ("mean coverage over the window", _fmt(s.get("mean_coverage")), "0.95 (ceiling 0.967)"),
        ("std of coverage", _fmt(s.get("std_coverage")), "0.03 (printed 0.03%)"),
        ("window", f"{_fmt(s['window_start_s'], '.1f')} - {_fmt(s['window_end_s'], '.1f')} s",
         f"{PAPER['window_start_s']} - {PAPER['window_end_s']} s"),
        ("dockings succeeded / attempted", f"{s['dockings_ok']}/{s['dockings']}", "84/84"),
        ("fail-safe activations", str(s["failsafe"]), "0"),
        ("lowest voltage in the air", f"{_fmt(s.get('min_air_voltage_v'))} V (v_empty {s['v_empty_v']} V)", "n/a"),
        ("mission length", f"{_fmt(s['mission_s'], '.1f')} s", "~4 h"),
        ("wall time / real-time factor", f"{_fmt(s.get('wall_s'), '.1f')} s / {_fmt(s.get('realtime_factor'), '.1f')}x",
         "real flight"),
    ]
    lines = [f"# Persistent surveillance: law `{s['law']}`, {s['handover']} hand-over", "",
             f"{s['vehicles']} vehicles ({s['field_count']} in the field), {s['cycles']} cycles each; "
             "the whole stack on the virtual clock (ground station and simulated vehicles exchanging MAVLink "
             "bytes).", "", "| quantity | this run | paper |", "|---|---|---|"]
    lines += [f"| {a} | {b_} | {c} |" for a, b_, c in rows]
    lines += ["", "## Against the targets", ""]
    lines += [f"- {x}" for x in _why(s, b)]
    lines.append(f"- Dockings: {s['dockings_ok']} of {s['dockings']} succeeded"
                 + (" (all)." if s["dockings_ok"] == s["dockings"] else "."))
    lines.append("- No vehicle went below v_empty in the air." if v_ok else
                 "- A vehicle went below v_empty in the air.")
    lines += ["", "Plots: `formation.png` (Fig. 5-like), `coverage.png` (Fig. 6-like), `voltages.png`.", ""]
    return "\n".join(lines)


def write_run_report(result: PersistentResult, folder: str | Path) -> dict[str, Path]:
    """Plots, summary.json and report.md of one persistent run into ``folder``."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    summary = dict(result.summary)
    summary["breakdown"] = coverage_breakdown(result)
    result.summary.update(breakdown=summary["breakdown"])
    paths = {
        "formation": plot_formations(result, out / "formation.png"),
        "coverage": plot_coverage(result, out / "coverage.png"),
        "voltages": plot_voltages(result, out / "voltages.png"),
    }
    paths["summary"] = out / "summary.json"
    paths["summary"].write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    paths["report"] = out / "report.md"
    paths["report"].write_text(report_markdown(result), encoding="utf-8")
    return paths


# ----------------------------------------------------------------------------- Fig. 4
def plot_fig4(result: Fig4Result, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for law, e in result.e_c.items():
        ax.semilogy(result.t_s, np.maximum(e, 1e-300), lw=2.2, alpha=0.85, color=LAW_COLOURS.get(law),
                    label=f"{law}: rate {result.decay_rate[law]:.2f}, max speed {result.max_speed_m_s[law]:.2g} m/s")
    ax.semilogy(result.t_s, result.bound, "k--", lw=1.0, label=f"E(0) exp(-{result.kappa:g} t)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("E_C")
    n_above = int(np.sum(result.voltages0_v > result.v_crit_v))
    ax.set_title(f"Fig. 4: {len(result.voltages0_v)} robots, {n_above} above v_crit = {result.v_crit_v:g} V", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def write_fig4_report(result: Fig4Result, folder: str | Path) -> dict[str, Path]:
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    data = {"kappa": result.kappa, "decay_rate": result.decay_rate, "max_speed_m_s": result.max_speed_m_s,
            "switches": result.switches, "duration_s": float(result.t_s[-1]),
            "e_c_start": {k: float(v[0]) for k, v in result.e_c.items()},
            "e_c_end": {k: float(v[-1]) for k, v in result.e_c.items()},
            "bound_end": float(result.bound[-1]), "voltages0_v": result.voltages0_v.tolist(),
            "positions0_ned_m": result.positions0_ned_m.tolist(), "v_crit_v": result.v_crit_v}
    paths = {"fig4": plot_fig4(result, out / "fig4.png"), "json": out / "fig4.json"}
    paths["json"].write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    return paths


# ----------------------------------------------------------------------------- side by side
def results_table(summaries: Sequence[dict[str, Any]]) -> str:
    """Markdown table: each run against the paper."""
    head = ("| run | mean coverage | std | dockings ok/attempted | fail-safe | min air voltage | mission | wall time "
            "| RTF |\n|---|---|---|---|---|---|---|---|---|\n"
            "| paper (IROS 2011) | 0.95 | 0.03 | 84/84 | 0 | n/a | ~4 h | (real flight) | 1x |\n")
    rows = [f"| `{s['law']}`, {s['handover']} | {_fmt(s.get('mean_coverage'))} | {_fmt(s.get('std_coverage'))} | "
            f"{s['dockings_ok']}/{s['dockings']} | {s['failsafe']} | {_fmt(s.get('min_air_voltage_v'), '.2f')} V | "
            f"{_fmt(s.get('mission_s'), '.0f')} s{'' if s.get('finished') else ' (cut short)'} | "
            f"{_fmt(s.get('wall_s'), '.0f')} s | {_fmt(s.get('realtime_factor'), '.0f')}x |" for s in summaries]
    return head + "\n".join(rows) + "\n"


def plot_comparison(summaries: Sequence[dict[str, Any]], path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(8, 3.8))
    labels = [f"{s['law']}\n{s['handover']}" for s in summaries]
    means = [s.get("mean_coverage") or 0.0 for s in summaries]
    stds = [s.get("std_coverage") or 0.0 for s in summaries]
    colours = [LAW_COLOURS.get(s["law"], "grey") for s in summaries]
    hatches = ["//" if s["handover"] == "predictive" else "" for s in summaries]
    bars = ax.bar(range(len(summaries)), means, yerr=stds, color=colours, alpha=0.8, capsize=3)
    for bar, hatch in zip(bars, hatches):
        bar.set_hatch(hatch)
    ax.axhline(CEILING_SIX_DISCS_3_2, color="black", ls=":", label=f"ceiling {CEILING_SIX_DISCS_3_2}")
    ax.axhline(PAPER["mean_coverage"], color="tab:red", ls="--", label="paper 0.95")
    ax.set_xticks(range(len(summaries)))
    ax.set_xticklabels(labels, fontsize=8)
    ax.set_ylim(0.7, 1.0)
    ax.set_ylabel("mean coverage over the window")
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title("Persistent surveillance: control laws and hand-over modes", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def readme_section(summaries: Sequence[dict[str, Any]], regenerate: str, plots_dir: str = "docs/results") -> str:
    """The README's results section: the table against the paper, the plots, how to regenerate."""
    lines = ["## Results: the paper's experiments through the whole stack", "",
             "The persistent-surveillance experiment of the paper (SPEC §6: 7 vehicles, 6 in the field, "
             "unit-disc sensors on a 3:2 rectangle of area 5 pi, 25 s swaps, 12 cycles each, gamma = 1, kappa = 1, "
             "gamma_alpha = 10) flown by the ground station against the simulated fleet, every message a real "
             "MAVLink frame, on the virtual clock. Mean and standard deviation of coverage quality over the "
             "paper's window (from the 6th entry into Q to the first final exit); the ceiling for six unit discs "
             f"in this rectangle is {CEILING_SIX_DISCS_3_2}.", "", results_table(summaries)]
    best = max((s for s in summaries if s.get("mean_coverage") is not None), key=lambda s: s["mean_coverage"], default=None)
    if best is not None:
        lines.append(f"Best: `{best['law']}` with the {best['handover']} hand-over, mean coverage "
                     f"{best['mean_coverage']:.3f}.")
        lines.append("")
    pairs: dict[str, dict[str, Any]] = {}
    for s in summaries:
        pairs.setdefault(s["law"], {})[s["handover"]] = s.get("mean_coverage")
    gains = [f"`{law}` {d['reactive']:.3f} -> {d['predictive']:.3f}" for law, d in pairs.items()
             if d.get("reactive") is not None and d.get("predictive") is not None]
    if gains:
        lines += ["Predictive hand-over (beyond the paper: the standby vehicle is released from the battery model so "
                  "that it enters as the returning one turns for home): " + "; ".join(gains) + ".", ""]
    cut = [f"`{s['law']}`, {s['handover']}" for s in summaries if not s.get("finished")]
    if cut:
        lines += ["Runs marked *cut short* were stopped before the mission's end (" + "; ".join(cut) + "): their "
                  "window runs from the 6th entry to the end of their data, and their dockings count the sorties "
                  "flown so far.", ""]
    lines += ["Wall time and real-time factor (RTF = mission time / wall time) depend on the machine and its load; "
              "`python benchmarks/mission.py` measures them for one full run.", ""]
    lines += [f"![coverage]({plots_dir}/lloyd-reactive/coverage.png)",
              f"![formation]({plots_dir}/lloyd-reactive/formation.png)",
              f"![comparison]({plots_dir}/comparison.png)", f"![fig4]({plots_dir}/fig4/fig4.png)", "",
              "Regenerate (several minutes per run on the virtual clock):", "", "```", regenerate, "```", ""]
    return "\n".join(lines)


def write_comparison(summaries: Sequence[dict[str, Any]], folder: str | Path, regenerate: str) -> dict[str, Path]:
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"summary": out / "persistent-summary.json", "comparison": plot_comparison(summaries, out / "comparison.png"),
             "readme": out / "README-section.md"}
    paths["summary"].write_text(json.dumps({"paper": PAPER, "ceiling": CEILING_SIX_DISCS_3_2, "runs": list(summaries)},
                                           indent=2) + "\n", encoding="utf-8")
    paths["readme"].write_text(readme_section(summaries, regenerate), encoding="utf-8")
    return paths
