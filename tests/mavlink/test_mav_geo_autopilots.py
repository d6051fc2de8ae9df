"""Mission-frame projection against its closed form; mode tables against pymavlink (the profiles' commands: test_mav_profiles)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink import mavutil

from gcs.common.errors import ConfigError
from gcs.common.geo import EARTH_RADIUS_M, GeoOrigin, latlon_to_ned_m, ned_m_to_latlon
from gcs.mavlink.autopilots import (
    ARDUCOPTER_MODES,
    PX4_MODES,
    AutopilotKind,
    detect_autopilot,
    mode_name,
    px4_custom_mode,
    px4_main_sub,
)

ORIGIN = GeoOrigin(47.3977, 8.5456, 488.0)


def test_projection_closed_form() -> None:
    ned = latlon_to_ned_m(47.3977 + 1e-4, 8.5456 - 2e-4, ORIGIN)
    assert ned[0] == pytest.approx(math.radians(1e-4) * EARTH_RADIUS_M, rel=1e-9)
    assert ned[1] == pytest.approx(-math.radians(2e-4) * EARTH_RADIUS_M * math.cos(math.radians(47.3977)), rel=1e-9)


def test_projection_vectorised_round_trip() -> None:
    rng = np.random.default_rng(3)
    pts = rng.uniform(-500.0, 500.0, size=(4, 5, 2))
    lat, lon = ned_m_to_latlon(pts, ORIGIN)
    assert lat.shape == (4, 5)
    np.testing.assert_allclose(latlon_to_ned_m(lat, lon, ORIGIN), pts, atol=1e-6)


def test_projection_wraps_antimeridian() -> None:
    origin = GeoOrigin(0.0, 179.9999)
    ned = latlon_to_ned_m(0.0, -179.9999, origin)
    assert ned[1] == pytest.approx(math.radians(2e-4) * EARTH_RADIUS_M, rel=1e-6)


@pytest.mark.parametrize(("lat", "lon", "field"), [(91.0, 0.0, "origin.lat_deg"), (0.0, 181.0, "origin.lon_deg")])
def test_bad_origin(lat: float, lon: float, field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        GeoOrigin(lat, lon)


def test_arducopter_table_matches_pymavlink() -> None:
    assert dict(ARDUCOPTER_MODES) == {name: num for num, name in mavutil.mode_mapping_acm.items()}
    assert (ARDUCOPTER_MODES["GUIDED"], ARDUCOPTER_MODES["LAND"], ARDUCOPTER_MODES["RTL"]) == (4, 9, 6)
    assert (ARDUCOPTER_MODES["BRAKE"], ARDUCOPTER_MODES["LOITER"], ARDUCOPTER_MODES["STABILIZE"]) == (17, 5, 0)


def test_px4_table_matches_pymavlink() -> None:
    for name, (_, main, sub) in mavutil.px4_map.items():
        assert PX4_MODES[name] == (main, sub), name
    assert px4_custom_mode(*PX4_MODES["OFFBOARD"]) == 6 << 16
    assert px4_custom_mode(*PX4_MODES["LAND"]) == 4 << 16 | 6 << 24
    for name, main_sub in PX4_MODES.items():
        assert px4_main_sub(px4_custom_mode(*main_sub)) == main_sub
        assert mode_name(AutopilotKind.PX4, px4_custom_mode(*main_sub)) == name
    assert mavutil.interpret_px4_mode(0, px4_custom_mode(*PX4_MODES["POSCTL"])) == "POSCTL"


def test_detect_autopilot_and_unknown_modes() -> None:
    assert detect_autopilot(3) is AutopilotKind.ARDUCOPTER
    assert detect_autopilot(12) is AutopilotKind.PX4
    assert detect_autopilot(0) is AutopilotKind.UNKNOWN
    assert mode_name(AutopilotKind.ARDUCOPTER, 99) == "MODE(99)"
    assert mode_name(AutopilotKind.UNKNOWN, 4) == "MODE(4)"


def test_projection_agrees_with_the_simulator_formula() -> None:
    from vehicle_sim.geo import ned_to_latlon

    rng = np.random.default_rng(8)
    for north, east in rng.uniform(-300.0, 300.0, size=(20, 2)):
        lat, lon = ned_to_latlon(ORIGIN.lat_deg, ORIGIN.lon_deg, float(north), float(east))
        np.testing.assert_allclose(latlon_to_ned_m(lat, lon, ORIGIN), [north, east], atol=1e-6)
