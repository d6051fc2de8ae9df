"""The hand-over mode a run flies is the one asked for, or the config's when none is."""

from __future__ import annotations

import dataclasses

import pytest

from gcs.config.schema import MissionConfig
from gcs.lab.experiments import run_persistent


@pytest.mark.parametrize(("config_mode", "asked", "flown"), [
    ("predictive", None, "predictive"),
    ("reactive", None, "reactive"),
    ("reactive", True, "predictive"),
    ("predictive", False, "reactive"),
])
def test_run_persistent_keeps_the_configs_handover_unless_told(demo_cfg: MissionConfig, config_mode: str,
                                                                asked: bool | None, flown: str) -> None:
    cfg = dataclasses.replace(demo_cfg, mission=dataclasses.replace(demo_cfg.mission, handover=config_mode))
    # gcs demo and gcs experiment call it without the argument: the config must then decide
    result = run_persistent(cfg, duration_s=5.0) if asked is None else run_persistent(cfg, duration_s=5.0, predictive=asked)
    assert result.cfg.mission.handover == flown
    assert result.summary["handover"] == flown
