"""Physically sensible ranges of every number in a mission config.

The loader's own bounds say what a value must be for the maths (``> 0``, ``v_empty < v_s``);
these say what a real mission can have, so that ``control_rate_hz: 1.0e+300`` or a pack of
10^9 V is refused by name before anything flies instead of being run. Each range is wide: from
the smallest value that still makes sense on a bench to well past any fleet flying today. A range
is ``(low, high)``, both inclusive; ``None`` leaves that side to the loader.

Keys are dotted config paths with list indices as ``[]`` and ``sim.vehicles`` system ids as
``*`` (``vehicles[2].altitude_m`` -> ``vehicles[].altitude_m``); ``bounds(field)`` looks one up.
Point coordinates are bounded by ``checks.MAX_COORDINATE`` instead.
"""

from __future__ import annotations

import re

HOUR_S = 3600.0
DAY_S = 86_400.0
YEAR_S = 365.0 * DAY_S
MAX_PACK_V = 100.0
"""A 24-cell LiPo pack is 100.8 V at full charge: no multirotor pack is higher."""

LIMITS: dict[str, tuple[float | None, float | None]] = {
    # control gains and thresholds (gcs.control): dimensionless gains up to 10^6
    "control.gamma": (None, 1e6),
    "control.kappa": (None, 1e6),
    "control.gamma_alpha": (None, 1e6),
    "control.eps": (1e-12, 1e3),
    "control.v_s_v": (None, MAX_PACK_V),
    "control.v_empty_v": (None, MAX_PACK_V),
    "control.margin_s": (None, HOUR_S),
    "control.sensor_radius_m": (None, 1e4),
    "control.arrive_radius_m": (1e-3, 1e3),
    # link timing: a MAVLink stream at 0.1-200 Hz, timeouts from 10 ms to an hour
    "link.gcs_system_id": (1, 255),
    "link.heartbeat_timeout_s": (0.1, HOUR_S),
    "link.telemetry_rate_hz": (0.1, 200.0),
    "link.command_timeout_s": (0.01, 60.0),
    "link.command_retries": (0, 100),
    "link.position_stale_s": (None, HOUR_S),
    "link.voltage_stale_s": (0.1, HOUR_S),
    "link.signing.link_id": (0, 255),
    # the geodetic origin: from the Dead Sea shore to above Everest
    "origin.lat_deg": (-90.0, 90.0),
    "origin.lon_deg": (-180.0, 180.0),
    "origin.alt_m": (-500.0, 10_000.0),
    # density (gcs.control.density)
    "density.floor": (None, 1e6),
    "density.components[].sigma_m": (1e-3, 1e7),
    "density.components[].weight": (None, 1e6),
    # vehicles
    "vehicles[].system_id": (1, 255),
    "vehicles[].altitude_m": (None, 1000.0),
    "vehicles[].speed_limit_m_s": (None, 100.0),
    # mission timing: a year of persistent coverage at most, a tick rate of 0.1-1000 Hz
    "mission.duration_s": (None, YEAR_S),
    "mission.cycles": (1, 1_000_000),
    "mission.field_count": (1, 255),
    "mission.control_rate_hz": (0.1, 1000.0),
    "mission.launch_interval_s": (None, DAY_S),
    "mission.swap_s": (None, DAY_S),
    "mission.charged_voltage_v": (None, MAX_PACK_V),
    "mission.altitude_tolerance_m": (None, 100.0),
    "mission.action_backoff_s": (None, HOUR_S),
    "mission.action_timeout_s": (None, HOUR_S),
    # the bundled simulator
    "sim.speedup": (1e-3, 10_000.0),
    "sim.seed": (0, 2**63 - 1),
    "sim.vehicles.*.capacity_scale": (1e-3, 100.0),
    "sim.vehicles.*.voltage_bias_v": (-10.0, 10.0),
    # the autopilots' own failsafes
    "autopilot_failsafes.gcs_loss.timeout_s": (None, 120.0),
    "autopilot_failsafes.battery.low_voltage_v": (None, MAX_PACK_V),
    "autopilot_failsafes.fence.margin_m": (None, 1000.0),
    "autopilot_failsafes.fence.max_alt_m": (None, 10_000.0),
}

_INDEX = re.compile(r"\[\d+\]")
_SIM_ID = re.compile(r"^sim\.vehicles\.[^.]+\.")


def limit_key(field: str) -> str:
    """The ``LIMITS`` key of a dotted field path (``vehicles[2].x`` -> ``vehicles[].x``)."""
    return _SIM_ID.sub("sim.vehicles.*.", _INDEX.sub("[]", field))


def bounds(field: str) -> tuple[float | None, float | None]:
    """``(low, high)`` of a field (``(None, None)``: not a number with a range here)."""
    return LIMITS.get(limit_key(field), (None, None))
