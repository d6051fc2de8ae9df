"""Geodetic <-> local NED by the equirectangular tangent plane of DESIGN.md (R = 6378137 m).

The same formula as the ground side's `gcs/geo.py` (vehicle_sim does not import gcs).
"""

from __future__ import annotations

import math

__all__ = ["EARTH_RADIUS_M", "ned_to_latlon", "latlon_to_ned"]

EARTH_RADIUS_M = 6378137.0


def ned_to_latlon(lat0_deg: float, lon0_deg: float, north_m: float, east_m: float,
                  cos_lat0: float | None = None) -> tuple[float, float]:
    """(lat_deg, lon_deg) of the point north_m/east_m from (lat0, lon0); cos_lat0 may be cached."""
    c = math.cos(math.radians(lat0_deg)) if cos_lat0 is None else cos_lat0
    lat = lat0_deg + math.degrees(north_m / EARTH_RADIUS_M)
    lon = lon0_deg + math.degrees(east_m / (EARTH_RADIUS_M * c))
    return lat, lon


def latlon_to_ned(lat0_deg: float, lon0_deg: float, lat_deg: float, lon_deg: float) -> tuple[float, float]:
    """(north_m, east_m) of (lat, lon) in the tangent plane at (lat0, lon0)."""
    north = math.radians(lat_deg - lat0_deg) * EARTH_RADIUS_M
    east = math.radians(lon_deg - lon0_deg) * EARTH_RADIUS_M * math.cos(math.radians(lat0_deg))
    return north, east
