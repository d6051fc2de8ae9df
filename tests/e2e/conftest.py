"""Fixtures of the end-to-end mission tests (ground station + bundled simulator)."""

from __future__ import annotations

import pytest
from e2e_helpers import CONFIG_DIR

from gcs.config.loader import load_config
from gcs.config.schema import MissionConfig


@pytest.fixture(scope="session")
def demo_cfg() -> MissionConfig:
    return load_config(CONFIG_DIR / "demo-3.yaml")
