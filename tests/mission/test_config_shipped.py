"""The shipped mission configs load and describe what they claim."""

from __future__ import annotations

import math

import pytest
from mission_helpers import CONFIG_DIR

from gcs.battery.budget import critical_voltage_v, travel_time_s
from gcs.config.checks import segments_cross
from gcs.config.loader import load_config
from gcs.config.schema import MissionConfig
from gcs.mavlink.autopilots import AutopilotKind


@pytest.mark.parametrize("name", ["persistent-7.yaml", "demo-3.yaml"])
def test_shipped_config_loads(name: str) -> None:
    cfg = load_config(CONFIG_DIR / name)
    region = cfg.region.shape
    assert cfg.battery_model == CONFIG_DIR / "battery" / "lipo3s-hover.yaml"
    assert all(v.battery_model == cfg.battery_model for v in cfg.vehicles)
    for v in cfg.vehicles:
        assert region.edge_containing(v.access_ned_m, 1e-6) is not None
        assert not region.contains(v.base_ned_m, 1e-6)
        assert math.dist(v.base_ned_m, v.access_ned_m) == pytest.approx(1.0)
    _assert_paths_disjoint(cfg)


def _assert_paths_disjoint(cfg: MissionConfig) -> None:
    vs = cfg.vehicles
    for i, a in enumerate(vs):
        for b in vs[i + 1:]:
            assert not segments_cross(a.base_ned_m, a.access_ned_m, b.base_ned_m, b.access_ned_m)


def test_persistent_7_is_the_papers_experiment() -> None:
    cfg = load_config(CONFIG_DIR / "persistent-7.yaml")
    assert len(cfg.vehicles) == 7 and cfg.mission.field_count == 6
    assert cfg.mission.cycles == 12 and cfg.mission.duration_s is None
    assert cfg.mission.launch_interval_s == 120 and cfg.mission.swap_s == 25
    c = cfg.control
    assert (c.gamma, c.kappa, c.gamma_alpha, c.sensor_radius_m) == (1.0, 1.0, 10.0, 1.0)
    region = cfg.region.shape
    assert region.area_m2 == pytest.approx(5 * math.pi, rel=1e-4)
    assert len({v.access_edge for v in cfg.vehicles}) == 4  # access points on every side
    model = cfg.vehicles[0].voltage_model
    v = cfg.vehicles[0]
    t_b = travel_time_s(1.0, c.kappa, v.speed_limit_m_s, c.arrive_radius_m)
    assert critical_voltage_v(model, c.v_empty_v, 0.0, t_b, c.margin_s) < c.v_s_v


def test_demo_3_mixes_autopilots_and_is_short() -> None:
    cfg = load_config(CONFIG_DIR / "demo-3.yaml")
    assert len(cfg.vehicles) == 3
    assert {v.autopilot for v in cfg.vehicles} == {AutopilotKind.ARDUCOPTER, AutopilotKind.PX4}
    assert cfg.mission.duration_s is not None and cfg.mission.duration_s <= 600
    assert set(cfg.sim.vehicles) == {1, 2, 3}
