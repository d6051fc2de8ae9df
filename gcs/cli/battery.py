"""``gcs battery fit FILE``: fit a voltage model F(t) to a CSV of (time, voltage) and write YAML.

The CSV needs a header row. Columns are found by name (case-insensitive) unless given:
time ``t_s``, ``time_s``, ``t``, ``time``, ``timestamp``, ``time_boot_s``, ``time_boot_ms``...;
voltage ``V_pack``, ``voltage_v``, ``v``, ``voltage``, ``pack_voltage``, ``vbat``,
``voltage_battery``... A name ending in ``_ms``/``_us`` is read as milli/microseconds and one
ending in ``_mv`` as millivolts (override with ``--t-unit``/``--v-unit``). Rows with an empty or
NaN time or voltage are skipped; any other non-number is an error naming row and column.

The fit is refused (exit 2, one line) when the voltages are not a pack's in volts (millivolts
read as volts, a per-cell log: ``gcs.battery.plausibility``; ``--cells`` names the pack) or when
it is too far from its samples (``--max-rmse-mv``, default 30; ``--max-error-mv``, default 100).
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gcs.battery.files import ModelSource, reference_times_s, save_voltage_model
from gcs.battery.model import FitReport, VoltageModel, fit_voltage_model
from gcs.battery.plausibility import (
    DEFAULT_MAX_ERROR_V,
    DEFAULT_MAX_RMSE_V,
    MAX_CELLS,
    fit_problem,
    pack_voltage_problem,
)
from gcs.common.errors import BatteryModelError, GcsError

TIME_COLUMN_NAMES = (
    "t_s", "time_s", "t", "time", "timestamp", "timestamp_s", "time_boot_s", "time_boot_ms",
    "timestamp_ms", "time_ms", "time_us", "time_boot_us", "elapsed_s", "runtime_s",
)
VOLTAGE_COLUMN_NAMES = (
    "v_pack", "voltage_v", "v", "voltage", "pack_voltage", "pack_voltage_v", "vbat", "v_bat",
    "battery_voltage", "battery_voltage_v", "voltage_battery", "voltage_mv", "voltage_battery_mv",
    "vbat_mv",
)
_TIME_SCALE = {"s": 1.0, "ms": 1e-3, "us": 1e-6}
_VOLT_SCALE = {"V": 1.0, "mV": 1e-3}


class CsvError(BatteryModelError):
    """A CSV of samples cannot be read (names the file, and the column or row at fault)."""


@dataclass(frozen=True)
class Samples:
    t_s: np.ndarray
    voltage_v: np.ndarray
    t_column: str
    v_column: str
    skipped_rows: int


def _pick_column(header: list[str], wanted: str | None, candidates: Sequence[str],
                 what: str, path: Path) -> str:
    lower = {h.strip().lower(): h for h in header}
    if wanted is not None:
        if wanted in header:
            return wanted
        if wanted.strip().lower() in lower:
            return lower[wanted.strip().lower()]
        raise CsvError(f"{path}: no column {wanted!r} ({what}); columns: {', '.join(header)}")
    for name in candidates:
        if name in lower:
            return lower[name]
    raise CsvError(
        f"{path}: no {what} column found (tried {', '.join(candidates)}); "
        f"columns: {', '.join(header)}; name one with --{'t' if what == 'time' else 'v'}-column"
    )


def _unit_from_name(column: str, units: Sequence[str], default: str) -> str:
    name = column.strip().lower()
    for unit in units:
        if unit != default and name.endswith("_" + unit.lower()):
            return unit
    return default


def read_samples_csv(
    path: str | Path,
    t_column: str | None = None,
    v_column: str | None = None,
    t_unit: str | None = None,
    v_unit: str | None = None,
) -> Samples:
    """Read (time, voltage) columns from a CSV with a header; times in s, voltages in V."""
    p = Path(path)
    try:
        with p.open(newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise CsvError(f"{p}: cannot read: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise CsvError(f"{p}: not a text CSV file ({exc.reason})") from exc
    if not rows or not any(cell.strip() for cell in rows[0]):
        raise CsvError(f"{p}: empty file or no header row")
    header = [h.strip() for h in rows[0]]
    t_name = _pick_column(header, t_column, TIME_COLUMN_NAMES, "time", p)
    v_name = _pick_column(header, v_column, VOLTAGE_COLUMN_NAMES, "voltage", p)
    t_idx, v_idx = header.index(t_name), header.index(v_name)
    t_scale = _TIME_SCALE[t_unit or _unit_from_name(t_name, tuple(_TIME_SCALE), "s")]
    v_scale = _VOLT_SCALE[v_unit or _unit_from_name(v_name, tuple(_VOLT_SCALE), "V")]
    t_vals: list[float] = []
    v_vals: list[float] = []
    skipped = 0
    for row_no, row in enumerate(rows[1:], start=2):
        if not row or all(not cell.strip() for cell in row):
            continue
        cells = []
        for idx, name in ((t_idx, t_name), (v_idx, v_name)):
            text = row[idx].strip() if idx < len(row) else ""
            try:
                value = float(text) if text else math.nan
            except ValueError:
                raise CsvError(
                    f"{p}: row {row_no}, column {name!r}: {text!r} is not a number"
                ) from None
            cells.append(value)
        if not all(math.isfinite(c) for c in cells):
            skipped += 1
            continue
        t_vals.append(cells[0] * t_scale)
        v_vals.append(cells[1] * v_scale)
    if not t_vals:
        raise CsvError(f"{p}: no numeric rows in columns {t_name!r}, {v_name!r}")
    return Samples(np.asarray(t_vals), np.asarray(v_vals), t_name, v_name, skipped)


def _select(samples: Samples, t_min_s: float | None, t_max_s: float | None,
            v_min_v: float | None) -> tuple[np.ndarray, np.ndarray]:
    keep = np.ones(samples.t_s.shape, dtype=bool)
    if t_min_s is not None:
        keep &= samples.t_s >= t_min_s
    if t_max_s is not None:
        keep &= samples.t_s <= t_max_s
    if v_min_v is not None:
        # Trim the tail from the first sample below v_min (noise can dip early: use a run of 3).
        below = samples.voltage_v < v_min_v
        run = below[:-2] & below[1:-1] & below[2:] if below.size >= 3 else below
        if np.any(run):
            keep[int(np.argmax(run)):] = False
    return samples.t_s[keep], samples.voltage_v[keep]


def format_report(model: VoltageModel, report: FitReport) -> str:
    """Human-readable summary of a fit: errors, monotonicity, window and reference times."""
    t0, t1 = report.window_s
    lines = [
        (
            f"degree {report.degree} fit of {report.n_samples} samples on {t0:g}..{t1:g} s "
            f"({model.v_full_v:.4f} V -> {model.v_end_v:.4f} V)"
        ),
        f"  RMSE        {report.rmse_v * 1e3:.3f} mV",
        f"  max error   {report.max_abs_error_v * 1e3:.3f} mV",
        f"  monotone    {'yes' if report.monotone else 'NO'}",
        "  reference voltages:",
    ]
    for v, t in reference_times_s(model).items():
        lines.append(f"    {v:5.2f} V at {t:8.2f} s  (slope {model.slope_v_s(v) * 1e3:+.3f} mV/s)")
    return "\n".join(lines)


def _command_line(args: argparse.Namespace, out: Path) -> str:
    """The ``gcs battery fit`` command that reproduces this fit (recorded in the YAML)."""
    parts = ["gcs battery fit", Path(args.file).as_posix(), "--out", out.as_posix()]
    for flag in ("degree", "t_column", "v_column", "t_unit", "v_unit", "t_min", "t_max", "v_min",
                 "max_rmse_mv", "max_error_mv", "cells"):
        value = getattr(args, flag)
        if value is not None and not (flag == "degree" and value == 9):
            parts += ["--" + flag.replace("_", "-"), str(value)]
    return " ".join(parts)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _bound_v(value_mv: float | None, default_v: float, flag: str) -> float:
    if value_mv is None:
        return default_v
    if not (math.isfinite(value_mv) and value_mv > 0):
        raise BatteryModelError(f"{flag} must be a positive number of millivolts, got {value_mv:g}")
    return value_mv * 1e-3


def run_fit(args: argparse.Namespace) -> int:
    """``gcs battery fit``: returns 0 on success, 2 with a one-line reason on stderr otherwise
    (an unreadable log, voltages that are not a pack's in volts, a fit too far from its samples)."""
    path = Path(args.file)
    try:
        max_rmse_v = _bound_v(args.max_rmse_mv, DEFAULT_MAX_RMSE_V, "--max-rmse-mv")
        max_error_v = _bound_v(args.max_error_mv, DEFAULT_MAX_ERROR_V, "--max-error-mv")
        if args.cells is not None and not 1 <= args.cells <= MAX_CELLS:
            raise BatteryModelError(f"--cells must be 1..{MAX_CELLS}, got {args.cells}")
        samples = read_samples_csv(path, args.t_column, args.v_column, args.t_unit, args.v_unit)
        problem = pack_voltage_problem(samples.voltage_v, args.cells)
        if problem is not None:
            raise CsvError(f"{path}: column {samples.v_column!r}: {problem}")
        t, v = _select(samples, args.t_min, args.t_max, args.v_min)
        model, report = fit_voltage_model(t, v, degree=args.degree)
        problem = fit_problem(report, max_rmse_v, max_error_v)
        if problem is not None:
            raise BatteryModelError(f"{path}: degree {report.degree} fit of {report.n_samples} samples "
                                    f"refused: {problem}")
    except GcsError as exc:
        print(f"gcs: error: battery fit: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else path.with_suffix(".yaml")
    command = _command_line(args, out)
    note = (
        f"degree-{report.degree} least-squares fit of columns {samples.t_column!r}, "
        f"{samples.v_column!r}, made by `{command}`"
    )
    if args.note:
        note = f"{args.note.strip()} ({note})"
    save_voltage_model(model, report, out, ModelSource(path.name, _sha256(path), note))
    print(f"{path}: columns {samples.t_column!r} (time), {samples.v_column!r} (voltage)"
          + (f", {samples.skipped_rows} incomplete rows skipped" if samples.skipped_rows else ""))
    print(format_report(model, report))
    print(f"wrote {out}")
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Register ``battery fit`` on the ``gcs`` command's subparsers; sets ``func(args) -> int``."""
    battery = subparsers.add_parser("battery", help="battery voltage models",
                                    description="Battery voltage models F(t).")
    battery_sub = battery.add_subparsers(dest="battery_command", metavar="SUBCOMMAND")

    def _help(_: argparse.Namespace) -> int:
        battery.print_help()
        return 2

    battery.set_defaults(func=_help)
    fit = battery_sub.add_parser(
        "fit", help="fit F(t) to a CSV of (time, voltage) and write YAML",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    fit.add_argument("file", metavar="FILE", help="CSV with a header row")
    fit.add_argument("--out", metavar="PATH", help="YAML to write (default: FILE with .yaml)")
    fit.add_argument("--degree", type=int, default=9, help="polynomial degree (default 9)")
    fit.add_argument("--t-column", metavar="NAME", help="time column (default: auto-detect)")
    fit.add_argument("--v-column", metavar="NAME", help="voltage column (default: auto-detect)")
    fit.add_argument("--t-unit", choices=sorted(_TIME_SCALE), help="time unit (default: by name)")
    fit.add_argument("--v-unit", choices=sorted(_VOLT_SCALE), help="voltage unit (default: by name)")
    fit.add_argument("--t-min", type=float, metavar="S", help="drop samples before this time")
    fit.add_argument("--t-max", type=float, metavar="S", help="drop samples after this time")
    fit.add_argument("--v-min", type=float, metavar="V",
                     help="drop the tail from where the voltage stays below V (fit a little "
                          "below your v_empty: the steep knee past it hurts a degree-9 fit)")
    fit.add_argument("--max-rmse-mv", type=float, metavar="MV",
                     help=f"refuse a fit whose RMSE is above this (default {DEFAULT_MAX_RMSE_V * 1e3:g} mV)")
    fit.add_argument("--max-error-mv", type=float, metavar="MV",
                     help=f"refuse a fit whose largest error is above this (default {DEFAULT_MAX_ERROR_V * 1e3:g} mV)")
    fit.add_argument("--cells", type=int, metavar="N",
                     help="cells in series (checked against the voltages; needed for a 1S pack)")
    fit.add_argument("--note", help="text for the YAML's source note")
    fit.set_defaults(func=run_fit)


def main(argv: Sequence[str] | None = None) -> int:
    """Stand-alone entry: ``python -m gcs.battery_cli battery fit FILE ...``."""
    parser = argparse.ArgumentParser(prog="gcs")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    add_parser(subparsers)
    args_list = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(args_list)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
