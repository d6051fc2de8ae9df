"""Supervision in the pure mission machine: re-arm after an auto-disarm during launch, a landed
state left unknown (never guessed from the armed flag), an override (with its grace) and the
RELEASED phase until the vehicle is back at its base."""

from __future__ import annotations

import pytest
from mission_helpers import (
    CONFIG_DIR,
    FakeFleet,
    demo_mapping,
    launch_programs,
    make_config,
)

from gcs.common.errors import ConfigError
from gcs.config.loader import parse_config
from gcs.mission.planner import (
    Action,
    ActionResult,
    Arm,
    Disarm,
    Land,
    MissionPlanner,
    Observation,
    Phase,
    SetMode,
    Takeoff,
)
from gcs.mission.supervision import MAX_MODE_REREQUESTS, OVERRIDE_GRACE_S


def _until(fleet: FakeFleet, t: float, cond, limit_s: float = 200.0, dt_s: float = 0.5) -> float:
    end = t + limit_s
    while not cond():
        assert t < end, f"condition not reached by t={t}: {fleet.planner.status()}"
        t += dt_s
        fleet.step(t)
    return t


def test_auto_disarm_during_launch_goes_back_to_arm_and_takeoff_is_not_skipped() -> None:
    cfg = make_config(field_count=1, duration_s=1000)
    plan = MissionPlanner(cfg, launch=launch_programs(cfg))
    plan.start(0.0)
    v = cfg.vehicles[0]
    sid = v.system_id

    def obs(armed: bool) -> list[Observation]:  # no landed state known yet: landed=None
        return [Observation(system_id=c.system_id, alive=True, position_ned_m=c.base_ned_m, altitude_m=0.0,
                            armed=armed and c.system_id == sid, landed=None, voltage_v=12.4, v_crit_v=10.3)
                for c in cfg.vehicles]

    def answer(actions: list, t: float) -> None:
        for a in actions:
            plan.handle_result(ActionResult(a.action_id, a.system_id, True), t)

    first = [a for a in plan.update(0.0, obs(False)) if a.system_id == sid]
    assert [type(a) for a in first] == [SetMode]
    answer(first, 0.0)
    arm = plan.update(0.1, obs(False))
    assert [type(a) for a in arm] == [Arm]
    answer(arm, 0.1)
    takeoff = plan.update(0.2, obs(True))  # armed, landed unknown, at 0 m: not airborne
    assert [type(a) for a in takeoff] == [Takeoff]
    again = plan.update(10.2, obs(False))  # DISARM_DELAY: the autopilot disarmed itself
    assert [type(a) for a in again] == [Arm]
    kinds = [e["event"] for e in plan.drain_events()]
    assert "rearm" in kinds and "fault" not in kinds
    assert plan.vehicle(sid).phase is Phase.LAUNCH


@pytest.mark.parametrize("resent", [True, False])
def test_a_takeoff_refused_after_a_resend_waits_for_the_climb_and_a_faulted_vehicle_in_the_air_is_landed(
        resent: bool) -> None:
    """A refused takeoff that was resent goes on to the climb wait (the vehicle may be climbing on
    the first copy); one refused on its first send faults the launch on the ground, and a faulted
    vehicle then seen armed in the air (its landed state was stale) is landed, not abandoned."""
    cfg = make_config(field_count=1, duration_s=1000)
    plan = MissionPlanner(cfg, launch=launch_programs(cfg))
    plan.start(0.0)
    sid = cfg.vehicles[0].system_id

    def obs(armed: bool, landed: bool, altitude_m: float) -> list[Observation]:
        return [Observation(system_id=c.system_id, alive=True, position_ned_m=c.base_ned_m,
                            altitude_m=altitude_m if c.system_id == sid else 0.0,
                            armed=armed and c.system_id == sid, landed=landed or c.system_id != sid,
                            voltage_v=12.4, v_crit_v=10.3) for c in cfg.vehicles]

    t, actions = 0.0, plan.update(0.0, obs(False, True, 0.0))
    while not any(isinstance(a, Takeoff) for a in actions):
        for a in actions:
            plan.handle_result(ActionResult(a.action_id, a.system_id, True), t)
        t += 0.1
        actions = [a for a in plan.update(t, obs(t > 0.15, True, 0.0)) if a.system_id == sid]
    takeoff = actions[0]
    # the refusal arrives while the landed state still says ON_GROUND and the climb has begun
    plan.handle_result(ActionResult(takeoff.action_id, sid, False, "FAILED", resent=resent), t + 1.5)

    def mine(actions: list[Action]) -> list[Action]:
        return [a for a in actions if a.system_id == sid]

    later = mine(plan.update(t + 1.6, obs(True, True, 0.2)))
    kinds = [e["event"] for e in plan.drain_events()]
    if resent:
        assert "takeoff_unconfirmed" in kinds and "fault" not in kinds and later == []
        assert plan.vehicle(sid).phase is Phase.LAUNCH
        assert mine(plan.update(t + 4.0, obs(True, False, cfg.vehicles[0].altitude_m))) == []
        assert plan.vehicle(sid).phase is Phase.TRANSIT_IN  # the climb wait was the judge
        return
    assert "fault" in kinds and plan.vehicle(sid).phase is Phase.FAULTED
    assert [type(a) for a in later] == [Disarm]
    plan.handle_result(ActionResult(later[0].action_id, sid, False, "FAILED"), t + 1.8)  # not in the air
    assert mine(plan.update(t + 2.0, obs(True, True, 0.2))) == [] and plan.vehicle(sid).phase is Phase.FAULTED
    landing = mine(plan.update(t + 3.0, obs(True, False, 4.0)))  # its landed state catches up: flying
    assert plan.vehicle(sid).phase is Phase.LAND and [type(a) for a in landing] == [Land]


def _covering(on_override: str = "release") -> tuple[FakeFleet, float]:
    fleet = FakeFleet.build(make_config(field_count=1, duration_s=10_000, on_override=on_override))
    fleet.planner.start(0.0)
    for v in fleet.vehicles.values():
        v.guided = True
    t = _until(fleet, 0.0, lambda: fleet.phase(1) == "cover")
    return fleet, t


def test_override_releases_frees_the_slot_and_waits_for_the_base() -> None:
    fleet, t = _covering()
    v = fleet.vehicles[1]
    v.guided, v.mode_rx_s = False, t + 0.5
    t += 0.5
    fleet.step(t)
    vm = fleet.planner.vehicle(1)
    assert vm.phase is Phase.RELEASED and vm.release_reason == "override"
    assert not fleet.planner.control_view().streaming[0]
    assert [e for e in fleet.events if e["event"] == "override" and e["system_id"] == 1]
    t = _until(fleet, t, lambda: any(fleet.phase(s) == "launch" for s in (2, 3)), limit_s=2.0)
    n_actions = len([a for a in fleet.log if a.system_id == 1])
    v.pos, v.armed, v.landed, v.alt_m = (v.pos[0] + 20.0, v.pos[1]), False, True, 0.0  # landed far away
    fleet.run(t, t + 5.0)
    assert fleet.phase(1) == "released"
    v.pos = fleet.cfg.vehicles[0].base_ned_m  # carried home
    fleet.run(t + 5.0, t + 6.0)
    assert fleet.phase(1) == "swap"
    assert len([a for a in fleet.log if a.system_id == 1]) == n_actions  # never commanded meanwhile
    assert fleet.planner.counters()["overrides"] == 1 and fleet.planner.counters()["released"] == 1


def test_reassert_re_sends_the_mode_and_honours_the_grace() -> None:
    fleet, t = _covering("reassert")
    v = fleet.vehicles[1]
    v.guided, v.mode_rx_s = False, t + 0.5
    t += 0.5
    acts = fleet.step(t)  # override seen, mode re-sent in the same tick (executed at once)
    assert [type(a) for a in acts if a.system_id == 1] == [SetMode]
    owned = fleet.planner.vehicle(1).mode_owned_s
    assert owned == t
    v.mode_rx_s = t + OVERRIDE_GRACE_S - 0.5  # an old-mode heartbeat inside the grace: not an override
    fleet.step(t + OVERRIDE_GRACE_S - 0.5)
    assert fleet.planner.overrides == 1
    v.mode_rx_s = t + OVERRIDE_GRACE_S + 0.5
    fleet.step(t + OVERRIDE_GRACE_S + 0.5)
    assert fleet.planner.overrides == 2 and fleet.phase(1) == "cover"
    assert fleet.planner.counters()["released"] == 0


def test_disarmed_in_cover_is_released_at_once() -> None:
    fleet, t = _covering()
    fleet.vehicles[1].armed = False
    fleet.step(t + 0.1)
    vm = fleet.planner.vehicle(1)
    assert vm.phase is Phase.RELEASED and vm.release_reason == "disarmed_in_air"
    assert [e for e in fleet.events if e["event"] == "disarmed_in_air"]


def test_supervision_config_keys_are_validated_and_defaulted() -> None:
    cfg = parse_config(demo_mapping(), CONFIG_DIR)
    assert cfg.mission.on_override == "release"
    assert cfg.link.position_stale_bound_s() == 0.3  # 3 periods at 10 Hz, never below 0.3 s
    assert cfg.link.voltage_stale_s == 5.0
    data = demo_mapping()
    data["link"]["telemetry_rate_hz"] = 2.0
    assert parse_config(data, CONFIG_DIR).link.position_stale_bound_s() == 1.5
    for section, key, value in (("mission", "on_override", "ignore"), ("link", "position_stale_s", 0.1),
                                ("link", "voltage_stale_s", 0.0)):
        data = demo_mapping()
        data[section][key] = value
        with pytest.raises(ConfigError, match=f"{section}.{key}"):
            parse_config(data, CONFIG_DIR)


def test_px4_takeoff_done_loiter_after_the_mode_ack_is_re_requested_then_judged() -> None:
    """Vehicle 3 flies PX4: its AUTO.TAKEOFF -> AUTO.LOITER (after an OFFBOARD ack) is planned,
    not an override: the mode is sent again, at most MAX_MODE_REREQUESTS times a launch."""
    fleet = FakeFleet.build(make_config(field_count=3, duration_s=10_000, launch_interval_s=0))
    fleet.planner.start(0.0)
    for v in fleet.vehicles.values():
        v.guided = True
    t = 0.0
    while fleet.phase(3) != "transit_in":
        assert t < 200.0, fleet.planner.status()
        t += 0.5
        fleet.step(t, move=False)
    v = fleet.vehicles[3]
    for tries in range(1, MAX_MODE_REREQUESTS + 1):
        t += 0.2
        v.guided, v.mode_rx_s = False, t   # LOITER in a HEARTBEAT after the ack
        acts = fleet.step(t, move=False)
        assert [type(a) for a in acts if a.system_id == 3] == [SetMode]
        assert fleet.kinds("mode_rerequested", 3)[-1]["tries"] == tries
        assert fleet.phase(3) == "transit_in" and fleet.planner.overrides == 0
    t += OVERRIDE_GRACE_S + 0.1            # tries spent: past the grace it is an override again
    v.mode_rx_s = t
    fleet.step(t, move=False)
    assert fleet.planner.overrides == 1 and fleet.phase(3) == "released"
    assert fleet.phase(1) != "released" and not fleet.kinds("mode_rerequested", 1)  # ArduCopter: none
