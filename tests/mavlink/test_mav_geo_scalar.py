"""latlon_to_ned_m_scalar (the fleet's per-message projection) gives latlon_to_ned_m's bits."""

from __future__ import annotations

import random

import pytest

from gcs.common.geo import GeoOrigin, latlon_to_ned_m, latlon_to_ned_m_scalar


@pytest.mark.parametrize("seed", range(4))
def test_scalar_projection_is_bit_identical(seed: int) -> None:
    rng = random.Random(seed)
    for _ in range(50):
        origin = GeoOrigin(rng.uniform(-89.0, 89.0), rng.uniform(-180.0, 180.0))
        for _ in range(200):
            lat = origin.lat_deg + rng.gauss(0.0, 10.0 ** rng.randint(-6, 0))
            lon = rng.uniform(-180.0, 180.0) if rng.random() < 0.2 else origin.lon_deg + rng.gauss(0.0, 1e-3)
            ref = latlon_to_ned_m(lat, lon, origin)
            assert latlon_to_ned_m_scalar(lat, lon, origin) == (float(ref[0]), float(ref[1]))


def test_scalar_projection_wraps_the_antimeridian() -> None:
    origin = GeoOrigin(0.0, 179.9999)
    north, east = latlon_to_ned_m_scalar(0.0, -179.9999, origin)
    assert north == 0.0 and 0.0 < east < 30.0
