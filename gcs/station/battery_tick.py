"""The station's battery work each tick: model voltage slopes (cached) and battery health folded
into the fleet snapshot. Pure: no I/O, no clock.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.battery.health import BatteryHealth
from gcs.battery.model import VoltageModel
from gcs.mission.types import FLYING_PHASES, GROUND_PHASES
from gcs.station.fleet import Fleet, FleetSnapshot


class ModelSlopes:
    """dv/dt of each vehicle's battery model at its voltage, F'(F^-1(v)), recomputed only for the
    vehicles whose voltage changed (telemetry is 2 Hz, the tick 10 Hz)."""

    def __init__(self, models: Sequence[VoltageModel]) -> None:
        self.models = list(models)
        self._volts = np.full(len(self.models), np.nan)
        """The voltages the cached slopes are of (NaN: none yet)."""
        self._slopes = np.zeros(len(self.models))

    def slopes_v_s(self, volts: NDArray[np.float64], filtered: NDArray[np.float64]) -> NDArray[np.float64]:
        """(N,) V/s at ``volts`` (N,); ``filtered`` (N,) where the model has none."""
        changed = volts != self._volts
        if changed.any():
            slopes, models = self._slopes, self.models
            for i in np.flatnonzero(changed).tolist():
                # the scalar path gives the array path's bits (tests/battery/test_battery_scalar_path)
                slopes[i] = models[i].slope_v_s(float(volts[i]))
            self._volts = volts.copy()
        slopes = self._slopes
        if np.isfinite(slopes).all():
            return np.array(slopes, dtype=np.float64)
        return np.asarray(np.where(np.isfinite(slopes), slopes, np.nan_to_num(filtered, nan=0.0)), dtype=np.float64)


def fold_battery_health(health: BatteryHealth, vehicles: Sequence[Any], fleet: Fleet, system_ids: Sequence[int],
                        snap: FleetSnapshot, rows: NDArray[np.intp], now_s: float) -> FleetSnapshot:
    """Rest voltages of vehicles on the ground observed, bias-corrected voltages put in the
    snapshot, model-rate ratios and the bias bound updated (``vehicles``: the mission's, in config
    order; ``rows``: their snapshot rows)."""
    for i, vm in enumerate(vehicles):
        r = int(rows[i])
        if vm.phase in GROUND_PHASES and not snap.armed[r] and snap.landed[r]:
            battery = fleet.records[int(system_ids[i])].battery
            if battery is not None and battery.cells_measured:
                health.observe_rest(i, float(snap.voltages_v[r]), len(battery.cell_voltages_v), now_s)
    if health.bias_v.any():
        volts = snap.voltages_v.copy()
        volts[rows] = health.correct(snap.voltages_v[rows])
        snap = replace(snap, voltages_v=volts)
    flying = np.array([vm.phase in FLYING_PHASES for vm in vehicles], dtype=bool)
    health.update(snap.vehicle_time_s[rows], snap.voltages_v[rows], flying, now_s)
    return snap
