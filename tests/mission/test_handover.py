"""The predictive hand-over (mission.handover: predictive): config key, prediction, release."""

from __future__ import annotations

import dataclasses

import pytest
from mission_helpers import CONFIG_DIR, FakeFleet, demo_mapping, launch_programs, make_config

from gcs.battery.files import load_voltage_model
from gcs.common.errors import ConfigError
from gcs.config.loader import parse_config
from gcs.mission.planner import MissionPlanner, Phase

MODEL = load_voltage_model(CONFIG_DIR / "battery" / "lipo3s-hover.yaml")


def test_handover_key_defaults_to_reactive_and_accepts_predictive() -> None:
    assert make_config().mission.handover == "reactive"
    assert make_config(handover="predictive").mission.handover == "predictive"


def test_handover_key_rejects_unknown_modes() -> None:
    data = demo_mapping()
    data["mission"]["handover"] = "clairvoyant"
    with pytest.raises(ConfigError, match=r"mission\.handover.*reactive.*predictive"):
        parse_config(data, CONFIG_DIR)


def _drain(fleet: FakeFleet, sid: int, t: float, v_per_s: float) -> None:
    v = fleet.vehicles[sid]
    if not v.landed:
        v.voltage_v = float(MODEL.voltage_v(MODEL.time_at_voltage_s(v.voltage_v) + v_per_s))


def _rotation(handover: str) -> FakeFleet:
    """demo-3 shape (2 in the field, 1 spare); packs drain along the hover model at ``rate``
    model-seconds per second (vehicle 1 faster), so vehicle 1 is the first to turn for home."""
    fleet = FakeFleet.build(make_config(handover=handover, duration_s=400, launch_interval_s=5))
    fleet.planner = MissionPlanner(fleet.cfg, models={v.system_id: MODEL for v in fleet.cfg.vehicles},
                                   launch=launch_programs(fleet.cfg))
    for v in fleet.vehicles.values():
        v.voltage_v = 12.35
    fleet.planner.start(0.0)
    t = 0.0
    while t < 160.0:
        t += 1.0
        for sid, rate in ((1, 7.0), (2, 5.0), (3, 5.0)):
            _drain(fleet, sid, t, rate)
        fleet.step(t)
        # the fake moves transit/exit vehicles onto their goal; a returning vehicle sits at x_E
        # only once it is well below v_s, as the blended target would bring it there
        for sid, v in fleet.vehicles.items():
            vm = fleet.planner.vehicle(sid)
            if vm.phase == Phase.COVER:
                v.pos = vm.cfg.access_ned_m if v.voltage_v < 10.8 else (1.6, 2.4)
    return fleet


def test_predictive_releases_earlier_than_reactive_and_keeps_the_slot_count() -> None:
    reactive, predictive = _rotation("reactive"), _rotation("predictive")
    r_rel = reactive.kinds("release")
    p_rel = predictive.kinds("release")
    assert r_rel and p_rel
    assert r_rel[0]["system_id"] == p_rel[0]["system_id"] == 3
    exit_1 = next(e["t_s"] for e in reactive.kinds("phase", 1) if e["to"] == "exit")
    assert r_rel[0]["t_s"] == exit_1  # the paper: released when the returning one reaches x_E
    pred = predictive.kinds("predictive_release", 1)[0]
    turn_1 = predictive.kinds("returning", 1)[0]["t_s"]
    # released about one entry time before vehicle 1 turns for home, well before its exit
    assert p_rel[0]["t_s"] == pred["t_s"]
    assert turn_1 - pred["lead_s"] - 3.0 <= pred["t_s"] <= turn_1
    assert pred["t_s"] < exit_1 - 10.0
    # the freed slot was already taken: no second release, and the field never exceeds n + 1
    assert predictive.kinds("slot_prefilled", 1)
    assert len([e for e in p_rel if e["t_s"] <= exit_1 + 5.0]) == 1
    c = predictive.planner.counters()
    assert c["failsafe_activations"] == 0


def test_time_to_v_s_follows_the_model_and_the_measured_rate() -> None:
    fleet = FakeFleet.build(make_config(handover="predictive"))
    plan = fleet.planner
    vm = plan.vehicle(1)
    t_model = float(MODEL.time_at_voltage_s(11.3))
    left_model = float(MODEL.time_at_voltage_s(11.0)) - t_model
    vm.obs = dataclasses.replace(vm.obs, voltage_v=11.3)
    assert plan.time_to_v_s_s(vm, 100.0) == pytest.approx(left_model)
    # the pack has drained twice as fast as the hover model since it entered Q
    v_ref = float(MODEL.voltage_v(t_model - 2.0 * 200.0))
    vm.cover_ref = (0.0, v_ref)
    assert plan.time_to_v_s_s(vm, 200.0) == pytest.approx(left_model / 2.0, rel=1e-3)
    # without a voltage, no prediction
    vm.obs = dataclasses.replace(vm.obs, voltage_v=None)
    assert plan.time_to_v_s_s(vm, 200.0) is None


def test_entry_time_is_measured_once_a_vehicle_has_entered() -> None:
    fleet = FakeFleet.build(make_config(handover="predictive", launch_interval_s=5))
    plan = fleet.planner
    estimate = plan.entry_time_s(plan.vehicle(3))
    assert 3.0 < estimate < 30.0
    plan.start(0.0)
    t = 0.0
    while plan.vehicle(1).phase != Phase.COVER:
        t += 1.0
        fleet.step(t)
    assert plan.entry_s[1] == pytest.approx(t - 1.0)  # launched at t = 1
    assert plan.entry_time_s(plan.vehicle(3)) == plan.entry_s[1]  # the fleet's, before its own
    state = plan.to_dict()
    assert MissionPlanner.from_dict(fleet.cfg, state, launch=launch_programs(fleet.cfg)).entry_s == plan.entry_s
