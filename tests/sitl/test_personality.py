"""The bundled simulator's ArduCopter personality against the real firmware: the same probe
(``probe.py``: unasked streams, HEARTBEAT fields, stream requests and rates, parameter names, types
and defaults, ack codes, arming, auto-disarm, landed states through a takeoff and a landing)
on real ArduCopter SITL and on ``vehicle-sim``, each started by the launcher, compared trait by
trait. A difference found here is fixed in ``vehicle_sim`` with a regular test of its own
(tests/sim/test_arducopter_measured.py holds the measured values)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import pytest
from probe import SIM_BOOT, run_probe

from gcs.lab.sitl.firmware import firmware_named
from gcs.lab.sitl.vehiclesim import VehicleSim

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(900)]

SPEEDUP = 1.0
TIME_TOLERANCE_S = 1.5
"""Timings compared within this (the real landing detector and 1 Hz EXTENDED_SYS_STATE sampling)."""
PARM_DEFAULTS = {"FENCE_RADIUS", "BATT_MONITOR", "SIM_BATT_VOLTAGE", "BATT_CAPACITY"}
"""Values that are no firmware default: Tools/autotest/default_params/copter.parm's (FENCE_RADIUS 150,
BATT_MONITOR 4), the bench's, and the simulated pack's capacity (2100 mAh; the firmware says 3300)."""


@pytest.fixture(scope="module")
def measured(arducopter_bin: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    return {"real": run_probe(firmware_named("arducopter"), arducopter_bin, SPEEDUP, tmp_path_factory.mktemp("real")),
            "sim": run_probe(VehicleSim(SIM_BOOT), Path(sys.executable), SPEEDUP, tmp_path_factory.mktemp("sim"))}


@pytest.mark.parametrize("trait", ["unasked", "heartbeat", "interval_acks", "unknown_command_ack", "unknown_mode_ack",
                                   "guided_ack", "disarm_when_disarmed_ack", "arm_ack", "takeoff_ack",
                                   "takeoff_in_air_ack", "land_ack", "mode_after_land_disarm",
                                   "landed_states_while_armed_on_ground", "status_sequence", "prearm_sequence"])
def test_same_on_the_wire(measured: dict[str, dict[str, Any]], trait: str) -> None:
    assert measured["sim"][trait] == measured["real"][trait]


def test_same_stream_rates(measured: dict[str, dict[str, Any]]) -> None:
    for name, real_hz in measured["real"]["rates_hz"].items():
        assert measured["sim"]["rates_hz"][name] == pytest.approx(real_hz, rel=0.2, abs=0.2), name


def test_same_parameters(measured: dict[str, dict[str, Any]]) -> None:
    real, sim = measured["real"]["params"], measured["sim"]["params"]
    for name, value in sim.items():
        if value is None:
            continue
        assert real[name] is not None, f"{name}: the simulator has it, ArduCopter does not"
        assert value["type"] == real[name]["type"], name
        if name not in PARM_DEFAULTS:
            assert value["value"] == pytest.approx(real[name]["value"], abs=1e-3), name


def test_same_boot(measured: dict[str, dict[str, Any]]) -> None:
    """With the simulator's boot knobs at the measured values: arming refused as the firmware
    refuses it, positions at 0/0 until the fix (times within the probe's 1 s arm retry)."""
    real, sim = measured["real"], measured["sim"]
    assert set(sim["arm_refusals"]) == set(real["arm_refusals"]) == {"4"}
    assert "Arm: Need Position Estimate" in sim["texts"] and "Arm: Need Position Estimate" in real["texts"]
    assert sim["armed_at_s"] == pytest.approx(real["armed_at_s"], abs=3.0)
    assert sim["position_fix_s"] == pytest.approx(real["position_fix_s"], abs=2.0)


@pytest.mark.parametrize("trait", ["auto_disarm_after_s", "land_disarm_after_touchdown_s"])
def test_same_timing(measured: dict[str, dict[str, Any]], trait: str) -> None:
    assert measured["sim"][trait] == pytest.approx(measured["real"][trait], abs=TIME_TOLERANCE_S)


def test_same_landed_state_sequences(measured: dict[str, dict[str, Any]]) -> None:
    for trait in ("takeoff_landed_states", "land_landed_states"):
        real = [state for _, state in measured["real"][trait]]
        sim = [state for _, state in measured["sim"][trait]]
        assert sim == real, trait


def test_the_simulator_says_only_what_the_firmware_says(measured: dict[str, dict[str, Any]]) -> None:
    """Every STATUSTEXT the simulator sent in the probe, the firmware sent too."""
    assert set(measured["sim"]["texts"]) <= set(measured["real"]["texts"]), \
        set(measured["sim"]["texts"]) - set(measured["real"]["texts"])
