"""What does not change during a mission, as the page draws it (pure): region Q, the density
sampled for shading, each vehicle's base and access point, the sensor radius and the voltages the
panel marks.

``build_scene(cfg)`` returns a JSON-ready dict; points are ``[north_m, east_m]`` in the mission
frame. The density is sampled at the centres of a regular grid over Q's bounding box
(``density.origin_ned_m`` its south-west corner, ``cell_m``, ``rows`` north by ``cols`` east,
``values`` row-major, row 0 the southernmost) and scaled to 0..1 by its largest sample
(``phi_max`` the raw largest, ``phi_min`` the smallest); a uniform density is not sampled.
``scene_from_dict`` reads one back (``gcs view`` of a run folder's ``scene.json``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gcs.config.schema import MissionConfig
from gcs.control.density import Density
from gcs.control.region import ConvexRegion
from gcs.mission.types import Phase

SCENE_VERSION = 1
DENSITY_CELLS = 64
"""Density samples along the longer side of Q's bounding box."""


def _pt(p: Any) -> list[float]:
    return [round(float(p[0]), 4), round(float(p[1]), 4)]


def sample_density(phi: Density, region: ConvexRegion, cells: int = DENSITY_CELLS) -> dict[str, Any]:
    """phi at the centres of a grid of square cells over ``region``'s bounding box, ``cells``
    along its longer side (see the module docstring for the layout)."""
    verts = region.vertices_ned_m
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    extent = hi - lo
    cell_m = float(extent.max()) / cells
    rows, cols = (max(1, math.ceil(float(x) / cell_m - 1e-9)) for x in extent)
    north = lo[0] + (np.arange(rows) + 0.5) * cell_m
    east = lo[1] + (np.arange(cols) + 0.5) * cell_m
    nn, ee = np.meshgrid(north, east, indexing="ij")
    values = np.asarray(phi.evaluate(np.stack([nn, ee], axis=-1)), dtype=np.float64)
    top = float(values.max())
    scaled = values / top if top > 0.0 else np.zeros_like(values)
    return {"origin_ned_m": _pt(lo), "cell_m": cell_m, "rows": rows, "cols": cols,
            "values": [round(float(v), 4) for v in scaled.ravel()],
            "phi_min": float(values.min()), "phi_max": top}


def build_scene(cfg: MissionConfig, cells: int = DENSITY_CELLS) -> dict[str, Any]:
    """The static part of the page for mission ``cfg`` (JSON-ready)."""
    region = cfg.region.shape
    ctl, m = cfg.control, cfg.mission
    density: dict[str, Any] = {"kind": cfg.density.kind}
    if cfg.density.kind != "uniform":
        density.update(sample_density(cfg.density.phi, region, cells))
    points = np.vstack([region.vertices_ned_m] + [np.array([v.base_ned_m, v.access_ned_m]) for v in cfg.vehicles])
    return {
        "version": SCENE_VERSION,
        "region_ned_m": [_pt(p) for p in region.vertices_ned_m],
        "region_area_m2": region.area_m2,
        "bounds_ned_m": [_pt(points.min(axis=0)), _pt(points.max(axis=0))],
        "density": density,
        "vehicles": [{"system_id": v.system_id, "autopilot": v.autopilot.value, "base_ned_m": _pt(v.base_ned_m),
                      "access_ned_m": _pt(v.access_ned_m), "altitude_m": v.altitude_m,
                      "speed_limit_m_s": v.speed_limit_m_s} for v in cfg.vehicles],
        "sensor_radius_m": ctl.sensor_radius_m,
        "v_s_v": ctl.v_s_v, "v_empty_v": ctl.v_empty_v, "charged_voltage_v": m.charged_voltage_v,
        "law": ctl.law, "handover": m.handover, "field_count": m.field_count,
        "duration_s": m.duration_s, "cycles": m.cycles, "control_rate_hz": m.control_rate_hz,
        "phases": [p.value for p in Phase],
    }


def scene_from_dict(data: dict[str, Any]) -> dict[str, Any]:
    """A scene read back from JSON, checked enough to draw (``ValueError`` naming the field)."""
    if data.get("version") != SCENE_VERSION:
        raise ValueError(f"version: scene version {data.get('version')!r} is not {SCENE_VERSION}")
    try:
        ConvexRegion(data["region_ned_m"])
    except KeyError:
        raise ValueError("region_ned_m: missing") from None
    except Exception as exc:  # GeometryError and malformed lists alike
        raise ValueError(f"region_ned_m: {exc}") from None
    vehicles = data.get("vehicles")
    if not isinstance(vehicles, list) or not vehicles or not all(isinstance(v, dict) and "system_id" in v
                                                                   for v in vehicles):
        raise ValueError("vehicles: a list of vehicles with a system_id each is needed")
    for key in ("sensor_radius_m", "v_s_v", "v_empty_v"):
        if not isinstance(data.get(key), (int, float)):
            raise ValueError(f"{key}: a number is needed")
    return data
