"""The page's live data, built from the ground station's state (pure: no sockets, files or clocks;
the caller passes the mission time and the speed).

``build_frame(station, now_s)`` -> a JSON-ready dict, one "frame" of the map:

- ``t_s`` (mission time of the frame), ``tick_t_s`` (of the station's latest tick);
- ``vehicles``: per configured vehicle (config order) its phase (``resume_phase`` under LOST,
  ``returning`` while alpha < 1/2 in COVER), position ``north_m``/``east_m`` (the latest telemetry,
  None before any; ``position_time_boot_ms`` the vehicle time of the message it came from,
  ``position_age_s`` its age), ``altitude_m``, ``voltage_v``, ``v_crit_v`` and ``alpha`` (as the
  mission saw them at the latest tick), link (``link_alive``, ``link_age_s`` since the last
  HEARTBEAT, flight ``mode``, ``armed``), ``cycles_done``, the autopilot it is configured with,
  ``model_rate`` (its pack's discharge against the ground model), its failsafe setup, and its
  Voronoi ``cell`` (the corners of the latest control step's cell, flat: ``[n0, e0, n1, e1, ...]``
  (K corners, 2K numbers: one list, not K + 1, for the garbage collector's sake at 10 Hz and 100
  vehicles), None for a non-generator);
- ``coverage`` and ``e_c`` of the station's latest metrics row (``metrics_t_s`` its time: the
  page shows the row as written to metrics.jsonl), ``e_c_now`` of the latest control step;
- ``mission``: started / ending (why, return or land) / finished, launches held, pending releases;
- ``counters``: the mission's totals, the invariants (``gcs.station.invariants``) and the
  rejected frames by class (``gcs.station.rejections``).
"""

from __future__ import annotations

import math
from typing import Any

from gcs.mission.types import Phase
from gcs.station.ground_station import GroundStation


def _r(value: float | None, digits: int = 4) -> float | None:
    return None if value is None or not math.isfinite(value) else round(float(value), digits)


def _age(now_s: float, rx_s: float | None) -> float | None:
    return None if rx_s is None else round(max(0.0, now_s - rx_s), 3)


def mission_state(station: GroundStation) -> dict[str, Any]:
    """The mission's own state for the page's header."""
    plan = station.planner
    state = "finished" if plan.finished else "ending" if plan.ending else "running" if plan.started else \
        "setting up" if station.started else "not started"
    return {"state": state, "started": plan.started, "ending": plan.ending, "finished": plan.finished,
            "end_reason": plan.end_reason if plan.ending else "", "end_mode": plan.end_mode if plan.ending else "",
            "launches_held": plan.launches_held, "pending_releases": plan.pending_releases,
            "field_count": plan.settings.field_count, "start_s": plan.start_s if plan.started else None}


def build_frame(station: GroundStation, now_s: float) -> dict[str, Any]:
    """One frame of the live map at mission time ``now_s`` (see the module docstring)."""
    step = station.last_step
    cells = step.cells if step is not None else [None] * len(station.cfg.vehicles)
    setup = station.failsafe_setup
    health = station.health
    vehicles = []
    for i, (cfg, vm) in enumerate(zip(station.cfg.vehicles, station.planner.vehicles)):
        rec = station.fleet.records[cfg.system_id]
        pos = rec.global_position if rec.global_position is not None else rec.local_position
        has_position = rec.position_rx_s is not None and math.isfinite(rec.position_ned_m[0])
        hb = rec.heartbeat
        cell = cells[i]
        obs = vm.obs
        rate = float(health.model_rate[i])
        vehicles.append({
            "system_id": cfg.system_id, "autopilot": cfg.autopilot.value,
            "phase": vm.phase.value,
            "resume_phase": vm.resume_phase.value if vm.phase == Phase.LOST and vm.resume_phase else None,
            "returning": bool(vm.returning and vm.phase == Phase.COVER),
            "reason": vm.reason, "release_reason": vm.release_reason if vm.phase == Phase.RELEASED else "",
            "north_m": _r(rec.position_ned_m[0], 3) if has_position else None,
            "east_m": _r(rec.position_ned_m[1], 3) if has_position else None,
            "altitude_m": _r(rec.altitude_m, 3),
            "position_time_boot_ms": pos.time_boot_ms if pos is not None and has_position else None,
            "position_age_s": _age(now_s, rec.position_rx_s),
            "voltage_v": _r(obs.voltage_v), "v_crit_v": _r(obs.v_crit_v), "alpha": _r(obs.alpha),
            "link_alive": bool(rec.alive), "link_age_s": _age(now_s, rec.heartbeat_rx_s),
            "mode": hb.mode_name if hb is not None else "", "armed": bool(hb.armed) if hb is not None else False,
            "cycles_done": vm.cycles_done,
            "model_rate": round(rate, 3) if math.isfinite(rate) else None,
            "battery_model_disagreement": bool(health.disagreeing[i]),
            "failsafes": "off" if setup is None else setup.describe(cfg.system_id),
            "cell": None if cell is None else [round(c, 3) for c in cell.ravel().tolist()],
        })
    m = station.last_metrics or {}
    return {
        "t_s": round(now_s, 3), "tick_t_s": round(station._tick_s, 3),
        "vehicles": vehicles,
        "coverage": m.get("coverage"), "e_c": m.get("e_c"), "metrics_t_s": m.get("t_s"),
        "e_c_now": None if step is None else _r(step.e_c, 6),
        "mission": mission_state(station),
        "counters": {"mission": station.planner.counters(), "invariants": station.invariants.summary(),
                     "rejected": station.rejection_counters()},
    }
