"""The pure mission state machine, driven by hand-built observations (no sockets, no clock)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from mission_helpers import (
    CONFIG_DIR,
    FakeFleet,
    FakeVehicle,
    demo_mapping,
    launch_programs,
    make_config,
)

from gcs.common.actions import GUIDED, HOLD
from gcs.config.loader import load_config, parse_config
from gcs.mission.planner import (
    ActionResult,
    Arm,
    Disarm,
    Land,
    MissionPlanner,
    Phase,
    SetMode,
    Takeoff,
)


def _start(**mission: object) -> FakeFleet:
    fleet = FakeFleet.build(make_config(**mission))
    fleet.planner.start(0.0)
    return fleet


def _until(fleet: FakeFleet, t: float, cond, limit_s: float = 200.0, dt_s: float = 1.0,
           move: bool = True) -> float:
    """Step until ``cond()`` holds; returns the time."""
    end = t + limit_s
    while not cond():
        assert t < end, f"condition not reached by t={t}: {fleet.planner.status()}"
        t += dt_s
        fleet.step(t, move)
    return t


def _fly_sortie(fleet: FakeFleet, sid: int, t: float) -> float:
    """From wherever it is, fly ``sid`` to COVER, drain its pack, dock it, give it a fresh one."""
    v = fleet.vehicles[sid]
    t = _until(fleet, t, lambda: fleet.phase(sid) == "cover")
    v.voltage_v = 10.9  # alpha ~ 0.27: returning; it sits at x_E, so it exits at once
    t = _until(fleet, t, lambda: fleet.phase(sid) == "swap")
    v.voltage_v = 12.5
    return _until(fleet, t, lambda: fleet.phase(sid) in ("standby", "done"))


def test_full_cycle_of_one_vehicle() -> None:
    fleet = _start(field_count=1, duration_s=10_000)
    t = _fly_sortie(fleet, 1, 0.0)
    phases = [(e["from"], e["to"]) for e in fleet.kinds("phase", 1)]
    assert [p[1] for p in phases] == ["launch", "transit_in", "cover", "exit", "land", "swap",
                                      "standby"]
    kinds = [type(a).__name__ for a in fleet.log if a.system_id == 1]
    assert kinds == ["SetMode", "Arm", "Takeoff", "Land", "Disarm"]
    vm = fleet.planner.vehicle(1)
    assert vm.cycles_done == 1 and not fleet.vehicles[1].armed
    c = fleet.planner.counters()
    assert c["dockings_attempted"] == 1 and c["dockings_succeeded"] == 1 and c["swaps"] == 1
    assert c["failsafe_activations"] == 0
    assert fleet.kinds("returning", 1) and fleet.kinds("docking_succeeded", 1)
    assert t > 0


def test_control_view_masks_and_goals() -> None:
    fleet = _start(field_count=1, duration_s=10_000)
    cfg = fleet.cfg.vehicle(1)
    t = _until(fleet, 0.0, lambda: fleet.phase(1) == "transit_in", move=False)
    view = fleet.planner.control_view()
    assert view.system_ids.tolist() == [1, 2, 3]
    assert view.streaming.tolist() == [True, False, False]
    assert tuple(view.goal_ned_m[0]) == cfg.access_ned_m and np.isnan(view.goal_ned_m[1]).all()
    assert not view.covering.any() and not view.docking.any()
    assert view.altitude_m.tolist() == [2.0, 2.0, 2.0]
    _until(fleet, t, lambda: fleet.phase(1) == "cover")
    view = fleet.planner.control_view()
    assert view.covering.tolist() == [True, False, False] and np.isnan(view.goal_ned_m[0]).all()


def test_initial_launch_is_staggered() -> None:
    fleet = _start(field_count=2, launch_interval_s=10, duration_s=10_000)
    fleet.run(0.0, 40.0)
    launches = [(e["system_id"], e["t_s"]) for e in fleet.kinds("launch")]
    assert launches == [(1, 1.0), (2, 10.0)]
    assert fleet.phase(3) == "standby"
    assert [fleet.phase(s) for s in (1, 2)] == ["cover", "cover"]


def test_exit_releases_the_standby_vehicle() -> None:
    fleet = _start(field_count=2, launch_interval_s=10, duration_s=10_000)
    t = fleet.run(0.0, 40.0)
    fleet.vehicles[1].voltage_v = 10.9
    t = _until(fleet, t, lambda: fleet.phase(1) == "exit")
    released = fleet.kinds("release")
    assert [e["system_id"] for e in released] == [3]
    assert fleet.kinds("launch", 3)[0]["t_s"] == t
    _until(fleet, t, lambda: fleet.phase(3) == "cover")


def test_release_waits_for_a_charged_pack() -> None:
    fleet = _start(field_count=2, launch_interval_s=10, duration_s=10_000)
    t = fleet.run(0.0, 40.0)
    fleet.vehicles[3].voltage_v = 11.5  # not charged: cannot take the slot
    fleet.vehicles[1].voltage_v = 10.9
    t = fleet.run(t, t + 20.0)
    assert fleet.phase(3) == "standby" and fleet.planner.pending_releases == 1
    fleet.vehicles[3].voltage_v = 12.4
    fleet.step(t + 1.0)
    assert fleet.phase(3) == "launch" and fleet.planner.pending_releases == 0


def test_failsafe_latches_until_docked() -> None:
    fleet = _start(field_count=1, duration_s=10_000)
    v = fleet.vehicles[1]
    t = _until(fleet, 0.0, lambda: fleet.phase(1) == "cover")
    v.pos = (1.5, 2.0)  # deep inside Q
    v.switched, v.voltage_v = True, 10.2
    fleet.step(t + 1.0)
    assert fleet.phase(1) == "failsafe" and fleet.kinds("failsafe", 1)
    view = fleet.planner.control_view()
    assert view.docking[0] and not view.covering[0] and view.streaming[0]
    v.switched, v.voltage_v = False, 12.0  # a voltage bounce does not undo the switch
    t = fleet.run(t + 1.0, t + 5.0, move=False)
    assert fleet.phase(1) == "failsafe"
    v.pos = fleet.cfg.vehicle(1).access_ned_m
    fleet.step(t + 1.0)
    assert fleet.phase(1) == "exit" and fleet.planner.counters()["failsafe_activations"] == 1


def test_low_voltage_in_transit_goes_home() -> None:
    fleet = _start(field_count=1, duration_s=10_000)
    t = _until(fleet, 0.0, lambda: fleet.phase(1) == "transit_in", move=False)
    fleet.vehicles[1].voltage_v = 10.2  # below v_crit 10.3
    fleet.step(t + 1.0, move=False)
    assert fleet.phase(1) == "exit" and fleet.planner.vehicle(1).exit_leg == "to_base"


def test_lost_and_back_in_flight_reasserts_mode() -> None:
    fleet = _start(field_count=1, duration_s=10_000)
    t = _until(fleet, 0.0, lambda: fleet.phase(1) == "cover")
    fleet.vehicles[1].alive = False
    t = fleet.run(t, t + 3.0)
    vm = fleet.planner.vehicle(1)
    assert vm.phase == Phase.LOST and vm.resume_phase == Phase.COVER
    view = fleet.planner.control_view()
    assert not view.covering[0] and not view.streaming[0]
    assert fleet.planner.pending_releases == 0  # a lost vehicle keeps its slot
    fleet.vehicles[1].alive = True
    actions = fleet.step(t + 1.0)
    assert fleet.phase(1) == "cover" and [type(a) for a in actions] == [SetMode]
    assert fleet.kinds("lost", 1) and fleet.kinds("recovered", 1)


def test_lost_and_landed_away_is_faulted_and_replaced() -> None:
    fleet = _start(field_count=1, duration_s=10_000)
    t = _until(fleet, 0.0, lambda: fleet.phase(1) == "cover")
    v = fleet.vehicles[1]
    v.alive = False
    t = fleet.run(t, t + 3.0)
    v.alive, v.landed, v.armed, v.alt_m, v.pos = True, True, False, 0.0, (1.5, 2.0)
    t = fleet.run(t, t + 2.0)
    assert fleet.phase(1) == "faulted" and "landed away" in fleet.planner.vehicle(1).reason
    assert fleet.kinds("launch", 2)  # its slot went to a standby vehicle


def test_never_seen_vehicle_waits_and_is_skipped() -> None:
    fleet = _start(field_count=1, duration_s=10_000)
    fleet.vehicles[1].alive = False
    fleet.run(0.0, 3.0)
    assert fleet.phase(1) == "standby" and not fleet.kinds("lost", 1)
    assert fleet.kinds("launch")[0]["system_id"] == 2


def test_failed_command_is_not_retried_by_the_mission_and_faults_without_blocking_others() -> None:
    fleet = _start(field_count=2, launch_interval_s=5, duration_s=10_000)
    fleet.fail[(1, "arm")] = "denied: pre-arm check"  # definitive: the link already resent it
    fleet.run(0.0, 30.0)
    arms = [a for a in fleet.log if isinstance(a, Arm) and a.system_id == 1]
    assert len(arms) == 1
    assert [e["reason"] for e in fleet.kinds("action_failed", 1)] == ["arm failed: denied: pre-arm check"]
    assert fleet.phase(1) == "faulted" and fleet.kinds("fault", 1)[0]["t_s"] == 2.0
    assert fleet.phase(2) == "cover" and fleet.kinds("release", 2)  # took the faulted vehicle's slot
    assert fleet.phase(3) == "cover"  # the second initial launch, on time meanwhile
    assert fleet.kinds("launch", 3)[0]["t_s"] == 5.0


def test_action_without_result_times_out_and_faults_on_the_ground() -> None:
    data = demo_mapping()
    data["mission"].update(field_count=1, duration_s=10_000, action_timeout_s=5.0)
    data["link"]["command_retries"] = 3  # the link gives up after 4 s: the mission's 5 s is beyond
    fleet = FakeFleet.build(parse_config(data, CONFIG_DIR))
    fleet.planner.start(0.0)
    plan = fleet.planner
    obs = [v.observe() for v in fleet.vehicles.values()]
    first = plan.update(1.0, obs)
    assert [type(a) for a in first] == [SetMode]
    assert plan.update(3.0, obs) == []
    later = plan.update(6.5, obs) + plan.update(9.0, obs) + plan.update(20.0, obs)
    assert plan.vehicle(1).phase == Phase.FAULTED  # no result in 5 s: the launch is aborted
    assert 1 not in [a.system_id for a in later] and later[0].system_id == 2  # 2 takes its slot
    plan.handle_result(ActionResult(first[0].action_id, 1, True), 21.5)  # late: ignored
    assert any(e["event"] == "stale_result" for e in plan.drain_events())


def test_vehicle_in_the_air_whose_landing_fails_gets_a_new_land_until_it_lands() -> None:
    fleet = _start(field_count=1, duration_s=10_000, action_backoff_s=3.0)
    t = _until(fleet, 0.0, lambda: fleet.phase(1) == "cover")
    fleet.fail[(1, "land")] = "failed"
    fleet.vehicles[1].voltage_v = 10.9  # returning: exits at once, flies home, lands
    t = _until(fleet, t, lambda: len([a for a in fleet.log if isinstance(a, Land)]) == 4)
    lands = [e["t_s"] for e in fleet.kinds("action", 1) if e["action"] == "land"]
    assert np.diff(lands).tolist() == [3.0, 3.0, 3.0]  # every action_backoff_s, never given up
    assert fleet.phase(1) == "land" and not fleet.kinds("fault", 1)
    del fleet.fail[(1, "land")]
    _until(fleet, t, lambda: fleet.phase(1) == "swap")


def test_launch_program_comes_from_the_autopilot_not_the_machine() -> None:
    cfg = make_config(field_count=1, duration_s=10_000)

    class StreamsFromArm:  # a third firmware: no mode switch needed first, setpoints once armed
        launch_steps = ("arm", "mode", "takeoff", "climb")
        launch_streams_from = "arm"

    fleet = FakeFleet(cfg, MissionPlanner(cfg, launch={v.system_id: StreamsFromArm() for v in cfg.vehicles}))
    for v in cfg.vehicles:
        fleet.vehicles[v.system_id] = FakeVehicle(v.system_id, v.base_ned_m)
    fleet.planner.start(0.0)
    assert not fleet.planner.control_view().streaming[0]
    fleet.step(1.0, move=False)
    assert [type(a) for a in fleet.log] == [Arm] and fleet.planner.control_view().streaming[0]
    _until(fleet, 1.0, lambda: fleet.phase(1) == "cover")
    assert [type(a) for a in fleet.log] == [Arm, SetMode, Takeoff]

    class NoClimb:
        launch_steps = ("mode", "arm", "takeoff")
        launch_streams_from = None

    with pytest.raises(ValueError, match="launch program"):
        MissionPlanner(cfg, launch={v.system_id: NoClimb() for v in cfg.vehicles})
    with pytest.raises(ValueError, match=r"no launch program for vehicles \[2, 3\]"):
        MissionPlanner(cfg, launch={1: StreamsFromArm()})


def test_px4_arms_and_takes_off_before_offboard_and_streams_first() -> None:
    fleet = _start(field_count=1, duration_s=10_000)
    plan = fleet.planner
    for sid in (1, 2):
        fleet.vehicles[sid].voltage_v = 11.0  # not charged: vehicle 3 (px4) goes first
    t = 0.0
    while not any(isinstance(a, SetMode) and a.mode == GUIDED for a in fleet.log):
        t += 1.0
        before = plan.control_view().streaming[2]
        fleet.step(t, move=False)
    kinds = [type(a) for a in fleet.log]
    # AUTO.LOITER first (a disarm leaves PX4 in OFFBOARD, where it will not arm without setpoints)
    assert kinds == [SetMode, Arm, Takeoff, SetMode] and before  # setpoints streamed before OFFBOARD
    assert isinstance(fleet.log[0], SetMode) and fleet.log[0].mode == HOLD
    assert fleet.log[0].system_id == 3


def test_cycles_end_the_mission_and_last_cycle_stays_docked() -> None:
    fleet = _start(field_count=1, cycles=1, duration_s=None)
    t = 0.0
    for sid in (1, 2, 3):
        t = _fly_sortie(fleet, sid, t)
        assert fleet.phase(sid) == "done"
    t = fleet.run(t, t + 2.0)
    assert fleet.planner.finished and fleet.kinds("mission_end")[0]["reason"] == "cycles"
    assert len(fleet.kinds("launch")) == 3 and fleet.planner.counters()["dockings_succeeded"] == 3


def test_duration_end_sends_everyone_home() -> None:
    fleet = _start(field_count=2, launch_interval_s=5, duration_s=30)
    t = fleet.run(0.0, 29.0)
    assert [fleet.phase(s) for s in (1, 2, 3)] == ["cover", "cover", "standby"]
    t = fleet.run(t, 31.0)
    assert fleet.planner.ending and fleet.planner.vehicle(1).exit_leg in ("to_access", "to_base")
    for sid in (1, 2):
        fleet.vehicles[sid].voltage_v = 12.4
    t = _until(fleet, t, lambda: fleet.planner.finished)
    assert [fleet.phase(s) for s in (1, 2, 3)] == ["swap", "swap", "standby"]
    assert len(fleet.kinds("launch")) == 2 and not fleet.vehicles[1].armed
    assert fleet.kinds("mission_end")[0]["reason"] == "duration"
    after = [e["to"] for e in fleet.kinds("phase", 1) if e["t_s"] >= 30.0]
    assert after == ["exit", "land", "swap"]  # home via x_E: two legs, one phase
    assert [e["leg"] for e in fleet.kinds("exit_leg", 1)] == ["to_base"]


@pytest.mark.parametrize("mode, via", [("return", "exit"), ("land", "land")])
def test_shutdown_brings_every_airborne_vehicle_down(mode: str, via: str) -> None:
    fleet = _start(field_count=2, launch_interval_s=5, duration_s=10_000)
    t = fleet.run(0.0, 20.0)
    fleet.planner.request_shutdown(t, mode)
    fleet.step(t + 1.0, move=False)
    assert [fleet.phase(s) for s in (1, 2)] == [via, via]
    t = _until(fleet, t + 1.0, lambda: fleet.planner.finished)
    assert all(not v.armed and v.landed for v in fleet.vehicles.values())
    assert fleet.kinds("mission_ending")[0]["mode"] == mode
    assert not fleet.kinds("launch", 3)
    if mode == "land":  # landed in place, not at base: no docking, no swap
        assert [fleet.phase(s) for s in (1, 2)] == ["done", "done"]


def test_shutdown_during_launch_aborts_it() -> None:
    fleet = _start(field_count=1, duration_s=10_000)
    fleet.step(1.0)  # SetMode sent and accepted
    fleet.planner.request_shutdown(1.5)
    t = _until(fleet, 1.5, lambda: fleet.planner.finished)
    assert [type(a) for a in fleet.log] == [SetMode]  # never armed or took off
    assert fleet.phase(1) == "swap" and t < 10


def test_state_round_trip_and_identical_continuation() -> None:
    fleet = _start(field_count=2, launch_interval_s=5, duration_s=10_000)
    t = fleet.run(0.0, 6.0)  # vehicle 1 in transit/cover, vehicle 2 mid-launch
    fleet.vehicles[3].alive = False
    t = fleet.run(t, t + 1.0)
    plan = fleet.planner
    state = plan.to_dict()
    restored = MissionPlanner.from_dict(fleet.cfg, json.loads(json.dumps(state)), launch=launch_programs(fleet.cfg))
    assert restored.to_dict() == state
    obs = [v.observe() for v in fleet.vehicles.values()]
    assert restored.update(t + 1.0, obs) == plan.update(t + 1.0, obs)
    assert restored.to_dict() == plan.to_dict()
    assert restored.vehicle(3).phase == Phase.LOST


def test_restore_rejects_another_fleet() -> None:
    fleet = _start(field_count=1, duration_s=10_000)
    state = fleet.planner.to_dict()
    state["vehicles"] = state["vehicles"][:2]
    with pytest.raises(ValueError, match=r"mission state is for vehicles \[1, 2\]"):
        MissionPlanner.from_dict(fleet.cfg, state, launch=launch_programs(fleet.cfg))


def test_reset_pending_actions_resends() -> None:
    fleet = _start(field_count=1, duration_s=10_000)
    plan = fleet.planner
    obs = [v.observe() for v in fleet.vehicles.values()]
    first = plan.update(1.0, obs)
    plan.reset_pending_actions(2.0)
    again = plan.update(2.0, obs)
    assert type(again[0]) is type(first[0]) and again[0].action_id != first[0].action_id


def test_events_are_json_records() -> None:
    fleet = _start(field_count=1, duration_s=10_000)
    _fly_sortie(fleet, 1, 0.0)
    for e in fleet.events:
        assert isinstance(e["t_s"], float) and isinstance(e["event"], str)
        json.dumps(e)
    assert {"mission_start", "launch", "phase", "action", "docking_attempted", "docking_succeeded",
            "swap", "slot_freed", "release"} <= {e["event"] for e in fleet.events}




def test_unused_action_types_are_constructible() -> None:
    assert Land(1, 5).action_id == 5 and Disarm(2, 6).system_id == 2


def test_lost_during_swap_keeps_the_swap_timer() -> None:
    fleet = _start(field_count=1, duration_s=10_000, swap_s=5)
    v = fleet.vehicles[1]
    t = _until(fleet, 0.0, lambda: fleet.phase(1) == "cover")
    v.voltage_v = 10.9
    t = _until(fleet, t, lambda: fleet.phase(1) == "swap")
    since = fleet.planner.vehicle(1).phase_since_s
    v.alive = False  # the pack swap power-cycles the vehicle
    t = fleet.run(t, t + 3.0)
    assert fleet.planner.vehicle(1).phase_since_s == since  # the swap timer runs on
    v.alive, v.voltage_v = True, 12.5
    fleet.step(t + 1.0)
    vm = fleet.planner.vehicle(1)
    assert vm.phase == Phase.STANDBY and fleet.kinds("swap", 1)
    assert fleet.kinds("swap", 1)[0]["t_s"] - since < 5.0  # low at landing, high after: fresh


def test_nan_alpha_falls_back_to_the_voltage() -> None:
    fleet = _start(field_count=1, duration_s=10_000)
    t = _until(fleet, 0.0, lambda: fleet.phase(1) == "cover")
    fleet.vehicles[1].voltage_v = 10.9
    obs = [dataclasses.replace(v.observe(), alpha=float("nan")) for v in fleet.vehicles.values()]
    fleet.planner.update(t + 1.0, obs)
    assert fleet.phase(1) == "exit"


def test_persistent_rotation_with_drain_and_swaps() -> None:
    """persistent-7 shape (7 vehicles, 6 in the field, staggered) with a fake pack that drains
    in the air and is swapped after swap_s at the base: every sortie docks, nobody fails safe.
    The paper's reactive release, so never more than field_count in the field (the predictive
    hand-over overlaps a returning vehicle and its successor on purpose; see test_handover.py)."""
    base = load_config(CONFIG_DIR / "persistent-7.yaml")
    cfg = dataclasses.replace(base, mission=dataclasses.replace(
        base.mission, cycles=2, launch_interval_s=10.0, swap_s=5.0, handover="reactive"))
    fleet = FakeFleet.build(cfg)
    fleet.planner.start(0.0)
    landed_since: dict[int, float] = {}
    t = 0.0
    while not fleet.planner.finished:
        assert t < 2000.0, fleet.planner.status()
        t += 1.0
        for v in fleet.vehicles.values():
            if not v.landed:
                v.voltage_v -= 0.01
                landed_since.pop(v.system_id, None)
            elif not v.armed:
                since = landed_since.setdefault(v.system_id, t)
                if t - since >= 5.0 and v.voltage_v < 12.0:
                    v.voltage_v = 12.5  # the operator's fresh pack
        fleet.step(t)
        covering = sum(fleet.phase(s) == "cover" for s in fleet.vehicles)
        assert covering <= 6
    c = fleet.planner.counters()
    assert c["launches"] == 14 and c["dockings_attempted"] == 14
    assert c["dockings_succeeded"] == 14 and c["failsafe_activations"] == 0
    assert all(fleet.phase(s) == "done" for s in fleet.vehicles)
    starts = [e["t_s"] for e in fleet.kinds("launch")[:6]]
    assert starts == [1.0, 10.0, 20.0, 30.0, 40.0, 50.0]
    assert fleet.kinds("launch")[6]["system_id"] == 7  # the docked spare goes first
