"""Fixtures of the experiment tests: short persistent runs of config/demo-3.yaml (2 vehicles in the
field, 1 spare, shrunk packs), reactive and predictive, through the MAVLink path on the virtual
clock. Hand-overs happen at about 190 s and 245 s (the first final exit); the runs end at 260 s and
bring everyone home."""

from __future__ import annotations

from pathlib import Path

import pytest

from gcs.config.loader import load_config
from gcs.config.schema import MissionConfig
from gcs.lab.experiments import PersistentResult, run_persistent

CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"
SHORT_S = 260.0


@pytest.fixture(scope="session")
def demo_cfg() -> MissionConfig:
    return load_config(CONFIG_DIR / "demo-3.yaml")


@pytest.fixture(scope="session")
def reactive_run(demo_cfg: MissionConfig, tmp_path_factory: pytest.TempPathFactory) -> PersistentResult:
    return run_persistent(demo_cfg, duration_s=SHORT_S, out_dir=tmp_path_factory.mktemp("reactive"))


@pytest.fixture(scope="session")
def predictive_run(demo_cfg: MissionConfig) -> PersistentResult:
    return run_persistent(demo_cfg, duration_s=SHORT_S, predictive=True)
