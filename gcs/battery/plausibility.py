"""Is a voltage log a pack's, in volts, and is a fit of it good enough to fly on? Pure.

``pack_voltage_problem(voltage_v, cells)`` says why a log's voltages cannot be a multirotor pack
read in volts: a lithium cell reads ``CELL_MIN_V`` .. ``CELL_MAX_V`` (2.0 V under load at the end
of a deep discharge, 4.45 V full for LiHV), a pack has 1 to ``MAX_CELLS`` cells in series. A log
whose full-charge voltage fits no cell count is in other units (millivolts read as volts, or volts
read as millivolts); one that fits only a single cell is a per-cell log, refused unless the pack
is said to be 1S (``cells=1``): the mission's voltages (v_s, v_crit, v_empty) are the pack's.

``fit_problem(report, max_rmse_v, max_error_v)`` says why a fit is too far from its samples to
put v_crit on (a degree too low, a log with load steps, the wrong column).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from gcs.battery.model import FitReport

CELL_MIN_V = 2.0
CELL_MAX_V = 4.45
MAX_CELLS = 24
DEFAULT_MAX_RMSE_V = 0.030
"""Default bound on a fit's RMSE (30 mV: a clean hover log fits to a few mV)."""
DEFAULT_MAX_ERROR_V = 0.100
"""Default bound on a fit's largest error (100 mV: noise spikes of a few sigma, no load steps)."""


def plausible_cell_counts(voltage_v: ArrayLike) -> list[int]:
    """The cell counts ``n`` for which every sample is within ``n`` x [CELL_MIN_V, CELL_MAX_V]."""
    v = np.asarray(voltage_v, dtype=float)
    lo, hi = float(np.min(v)), float(np.max(v))
    return [n for n in range(1, MAX_CELLS + 1) if hi <= n * CELL_MAX_V and lo >= n * CELL_MIN_V]


def pack_voltage_problem(voltage_v: ArrayLike, cells: int | None = None) -> str | None:
    """Why ``voltage_v`` (V, one or more samples) is not a plausible pack log, or None."""
    v = np.asarray(voltage_v, dtype=float)
    hi = float(np.max(v))
    counts = plausible_cell_counts(v)
    span = f"{CELL_MIN_V:g}-{CELL_MAX_V:g} V per cell, 1-{MAX_CELLS} cells"
    if cells is not None:
        if cells in counts:
            return None
        return (f"voltages {float(np.min(v)):.4g}..{hi:.4g} V are not those of a {cells}-cell pack "
                f"({cells * CELL_MIN_V:g}-{cells * CELL_MAX_V:g} V)")
    if not counts:
        if plausible_cell_counts(v * 1e-3):
            hint = "they look like millivolts: pass --v-unit mV"
        elif plausible_cell_counts(v * 1e3):
            hint = "they look like volts read as millivolts: pass --v-unit V"
        else:
            hint = "check the voltage column (--v-column) and its unit (--v-unit)"
        return f"voltages {float(np.min(v)):.4g}..{hi:.4g} V are not a pack's ({span}); {hint}"
    if counts == [1]:
        return (f"voltages {float(np.min(v)):.4g}..{hi:.4g} V are one cell's, not a pack's: log the pack "
                "voltage (the mission's v_s, v_crit and v_empty are the pack's), or pass --cells 1 for a 1S pack")
    return None


def fit_problem(report: FitReport, max_rmse_v: float = DEFAULT_MAX_RMSE_V,
                max_error_v: float = DEFAULT_MAX_ERROR_V) -> str | None:
    """Why a fit is too far from its samples to fly on, or None."""
    if report.rmse_v > max_rmse_v:
        return (f"the fit's RMSE is {report.rmse_v * 1e3:.1f} mV, above the {max_rmse_v * 1e3:g} mV bound "
                "(a noisy or load-stepped log, or a degree too low; --max-rmse-mv relaxes it)")
    if report.max_abs_error_v > max_error_v:
        return (f"the fit's largest error is {report.max_abs_error_v * 1e3:.1f} mV, above the "
                f"{max_error_v * 1e3:g} mV bound (spikes or load steps in the log; --max-error-mv relaxes it)")
    return None
