"""What the station reports of itself: the metrics row of a tick and the live status rows. Pure."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from gcs.control import ControlStep, coverage_quality
from gcs.mission.types import FLYING_PHASES
from gcs.station.fleet import FleetSnapshot

if TYPE_CHECKING:
    from gcs.station.ground_station import GroundStation


def metrics_row(station: GroundStation, now_s: float, snap: FleetSnapshot, rows: NDArray[np.intp],
                step: ControlStep, v_crit: NDArray[np.float64]) -> dict[str, Any]:
    """The metrics row at ``now_s`` (coverage quality, the control energies, per vehicle its
    phase, voltage, v_crit, alpha and position; ``rows``: the snapshot row of each configured
    vehicle); the station's lowest voltage in the air is updated."""
    phases = [vm.phase for vm in station.planner.vehicles]
    flying = np.array([p in FLYING_PHASES for p in phases]) & snap.has_position[rows]
    centres = snap.positions_ned_m[rows][flying]
    cq = coverage_quality(centres, station.cfg.control.sensor_radius_m, station.region) if len(centres) else 0.0
    volts = snap.voltages_v[rows]
    airborne = flying & np.isfinite(volts)
    if np.any(airborne):
        station.min_air_voltage_v = min(station.min_air_voltage_v, float(np.min(volts[airborne])))
    return {
        "t_s": round(now_s, 3), "coverage": cq, "e_c": step.e_c, "e_d": step.e_d,
        "vehicles": [
            {"system_id": int(s), "phase": p.value, "voltage_v": _num(volts[i]), "v_crit_v": _num(v_crit[i]),
             "alpha": _num(step.alpha[i]), "north_m": _num(snap.positions_ned_m[rows[i], 0]),
             "east_m": _num(snap.positions_ned_m[rows[i], 1]), "alive": bool(snap.alive[rows[i]])}
            for i, (s, p) in enumerate(zip(station.system_ids, phases))],
    }


def status_rows(station: GroundStation) -> list[dict[str, Any]]:
    """One row per vehicle for the live status view: the planner's, its mode and armed flag, and
    its battery health and its autopilot failsafe setup."""
    rows = station.planner.status()
    for row in rows:
        rec = station.fleet.records[row["system_id"]]
        row["mode"] = rec.heartbeat.mode_name if rec.heartbeat is not None else ""
        row["armed"] = bool(rec.heartbeat.armed) if rec.heartbeat is not None else False
        row.update(station.health.status(station._index(row["system_id"])))
        row["failsafes"] = "off" if station.failsafe_setup is None else station.failsafe_setup.describe(row["system_id"])
    return rows


def _num(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None
