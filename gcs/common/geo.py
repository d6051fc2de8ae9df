"""Mission-frame projection: geodetic lat/lon <-> local NED metres at a mission origin.

The mission frame is the equirectangular tangent plane at the origin (lat0, lon0) with
``R = 6378137.0`` m (docs/DESIGN.md, "Frames and units")::

    north = radians(lat - lat0) * R
    east  = radians(lon - lon0) * R * cos(radians(lat0))

Longitude differences are wrapped into [-180, 180) so a mission across the antimeridian works.
Every function is vectorised over leading dimensions and never mutates its inputs.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.common import fastpaths
from gcs.common.errors import ConfigError

EARTH_RADIUS_M = 6378137.0
"""Sphere radius of the projection (WGS-84 equatorial radius), metres."""


@dataclass(frozen=True)
class GeoOrigin:
    """The mission origin: the tangent point of the mission frame. Altitude is AMSL metres."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def __post_init__(self) -> None:
        if not np.isfinite(self.lat_deg) or not -90.0 < self.lat_deg < 90.0:
            raise ConfigError("origin.lat_deg", f"must be in (-90, 90), got {self.lat_deg}")
        if not np.isfinite(self.lon_deg) or not -180.0 <= self.lon_deg <= 180.0:
            raise ConfigError("origin.lon_deg", f"must be in [-180, 180], got {self.lon_deg}")
        if not np.isfinite(self.alt_m):
            raise ConfigError("origin.alt_m", f"must be finite, got {self.alt_m}")


def _wrap_deg(delta_deg: NDArray[np.float64]) -> NDArray[np.float64]:
    """Wrap angle differences into [-180, 180) degrees."""
    return (delta_deg + 180.0) % 360.0 - 180.0


def latlon_to_ned_m(lat_deg: ArrayLike, lon_deg: ArrayLike, origin: GeoOrigin) -> NDArray[np.float64]:
    """Project geodetic coordinates into the mission frame.

    lat_deg, lon_deg : (...) float, broadcastable. Returns (..., 2) float64 ``(north_m, east_m)``.
    """
    lat = np.asarray(lat_deg, dtype=np.float64)
    lon = np.asarray(lon_deg, dtype=np.float64)
    lat, lon = np.broadcast_arrays(lat, lon)
    north_m = np.radians(lat - origin.lat_deg) * EARTH_RADIUS_M
    east_m = (
        np.radians(_wrap_deg(lon - origin.lon_deg))
        * EARTH_RADIUS_M
        * np.cos(np.radians(origin.lat_deg))
    )
    return np.stack([north_m, east_m], axis=-1)


@functools.lru_cache(maxsize=64)
def _east_scale_m_per_rad(origin: GeoOrigin) -> float:
    """R cos(lat0), as :func:`latlon_to_ned_m` computes it (numpy's cos, for the same bits)."""
    return float(np.cos(np.radians(origin.lat_deg)))


def latlon_to_ned_m_scalar(lat_deg: float, lon_deg: float, origin: GeoOrigin) -> tuple[float, float]:
    """:func:`latlon_to_ned_m` for one point, without numpy: ``(north_m, east_m)``, the same bits.

    For the per-message path of the fleet (10 Hz per vehicle); float arithmetic and wrapping are
    the same IEEE operations in the same order (numpy's ``%`` is Python's floored remainder).
    A fast path: with ``gcs.common.fastpaths`` off, :func:`latlon_to_ned_m` itself.
    """
    if not fastpaths.ENABLED:
        north, east = latlon_to_ned_m(lat_deg, lon_deg, origin).tolist()
        return north, east
    north_m = math.radians(lat_deg - origin.lat_deg) * EARTH_RADIUS_M
    east_m = (
        math.radians((lon_deg - origin.lon_deg + 180.0) % 360.0 - 180.0)
        * EARTH_RADIUS_M
        * _east_scale_m_per_rad(origin)
    )
    return north_m, east_m


def ned_m_to_latlon(ned_m: ArrayLike, origin: GeoOrigin) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Inverse of :func:`latlon_to_ned_m`.

    ned_m : (..., 2) float ``(north_m, east_m)``. Returns ``(lat_deg (...), lon_deg (...))``.
    """
    points = np.asarray(ned_m, dtype=np.float64)
    if points.shape[-1:] != (2,):
        raise ValueError(f"ned_m must have shape (..., 2), got {points.shape}")
    lat = origin.lat_deg + np.degrees(points[..., 0] / EARTH_RADIUS_M)
    lon = origin.lon_deg + np.degrees(
        points[..., 1] / (EARTH_RADIUS_M * np.cos(np.radians(origin.lat_deg)))
    )
    return lat, _wrap_deg(lon)


def altitude_above_origin_m(alt_amsl_m: ArrayLike, origin: GeoOrigin) -> NDArray[np.float64]:
    """Altitude above the origin (positive up) from AMSL altitude; (...) float -> (...) float64."""
    return np.asarray(alt_amsl_m, dtype=np.float64) - origin.alt_m
