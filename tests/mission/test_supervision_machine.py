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
from gcs.mission.supervision import (
    AUTOPILOT_RETURN_NET_S,
    MAX_FAILSAFE_REREQUESTS,
    MAX_MODE_REREQUESTS,
    OVERRIDE_GRACE_S,
)


def _until(fleet: FakeFleet, t: float, cond, limit_s: float = 200.0, dt_s: float = 0.5, move: bool = True) -> float:
    end = t + limit_s
    while not cond():
        assert t < end, f"condition not reached by t={t}: {fleet.planner.status()}"
        t += dt_s
        fleet.step(t, move)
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


def _px4_in(phase: str, on_override: str = "release") -> tuple[FakeFleet, float]:
    """Vehicle 3 (PX4) flown to `phase` (its mode owned), the others guided."""
    fleet = FakeFleet.build(make_config(field_count=3, duration_s=10_000, launch_interval_s=0,
                                        on_override=on_override))
    fleet.planner.start(0.0)
    for v in fleet.vehicles.values():
        v.guided = True
    t = _until(fleet, 0.0, lambda: fleet.phase(3) == phase, dt_s=0.1, move=phase != "transit_in")
    return fleet, t


def _failsafe(fleet: FakeFleet, t: float, mode: str) -> None:
    """PX4 reports its failsafe at t and shows `mode` in the HEARTBEAT that follows."""
    v = fleet.vehicles[3]
    v.failsafe_rx_s, v.guided, v.mode, v.mode_rx_s = t, False, mode, t + 0.2


@pytest.mark.parametrize("phase", ["transit_in", "cover"])
def test_an_autopilot_failsafe_hold_is_waited_out_then_its_return_is_released_never_fought(phase: str) -> None:
    """PX4's failsafe: "Failsafe activated, entering Hold" (LOITER, which is also its takeoff-done
    mode), then RTL. During the hold nothing is re-requested nor judged; the Return releases it;
    with on_override: reassert too, and no override is counted."""
    fleet, t = _px4_in(phase, "reassert")

    def modes_sent() -> int:
        return len([a for a in fleet.log if a.system_id == 3 and isinstance(a, SetMode)])

    before = modes_sent()
    _failsafe(fleet, t, "LOITER")
    fleet.run(t, t + 6.0, dt_s=0.5, move=False)
    assert fleet.phase(3) == phase and modes_sent() == before
    assert not fleet.kinds("mode_rerequested", 3) and fleet.planner.overrides == 0
    v = fleet.vehicles[3]
    v.mode, v.mode_rx_s = "RTL", t + 6.2
    fleet.step(t + 6.5, move=False)
    assert fleet.phase(3) == "released" and fleet.planner.vehicle(3).release_reason == "autopilot_failsafe"
    assert fleet.planner.overrides == 0 and fleet.kinds("autopilot_failsafe", 3)


def test_a_failsafe_hold_that_never_acts_is_taken_back_then_landed_never_left_hovering() -> None:
    """The failsafe's cause went away and no Return came: after failsafe_hold_s the mode step is
    redone (cause autopilot_failsafe); a hold that persists through MAX_FAILSAFE_REREQUESTS of those
    is landed where it is."""
    fleet, t = _px4_in("cover")
    v = fleet.vehicles[3]
    for tries in range(1, MAX_FAILSAFE_REREQUESTS + 1):
        _failsafe(fleet, t, "LOITER")
        hold_s = fleet.planner.vehicle(3).failsafe_hold_s
        fleet.run(t, t + hold_s - 0.5, dt_s=0.5, move=False)
        assert not fleet.kinds("mode_rerequested", 3)[tries - 1:]
        t = fleet.run(t + hold_s - 0.5, t + hold_s + 1.0, dt_s=0.5, move=False)
        redone = fleet.kinds("mode_rerequested", 3)
        assert len(redone) == tries and redone[-1]["cause"] == "autopilot_failsafe"
        assert fleet.phase(3) == "cover" and fleet.planner.overrides == 0
    _failsafe(fleet, t, "LOITER")
    fleet.run(t, t + fleet.planner.vehicle(3).failsafe_hold_s + 1.0, dt_s=0.5, move=False)
    assert fleet.phase(3) in ("land", "swap", "released", "faulted")
    assert [e for e in fleet.kinds("autopilot_failsafe", 3) if e.get("action") == "land"]
    assert any(isinstance(a, Land) and a.system_id == 3 for a in fleet.log)
    assert fleet.planner.overrides == 0 and v.alt_m == 0.0


def test_a_report_from_before_the_mode_step_does_not_excuse_a_later_mode_change() -> None:
    fleet, t = _px4_in("cover")
    _failsafe(fleet, fleet.planner.vehicle(3).mode_owned_s - 1.0, "LOITER")
    fleet.vehicles[3].mode_rx_s = t + OVERRIDE_GRACE_S + 0.5
    fleet.step(t + OVERRIDE_GRACE_S + 0.6, move=False)
    assert fleet.phase(3) == "released" and fleet.planner.vehicle(3).release_reason == "override"
    assert fleet.planner.overrides == 1


def test_an_autopilot_return_is_never_reasserted_even_without_its_report() -> None:
    """Its failsafe report lost (30 % loss), PX4 shows RTL: counted as an override but released,
    not fought, with on_override: reassert; another mode is still reasserted."""
    fleet, t = _px4_in("cover", "reassert")
    v = fleet.vehicles[3]
    v.guided, v.mode, v.mode_rx_s = False, "RTL", t + OVERRIDE_GRACE_S + 0.5
    acts = fleet.step(t + OVERRIDE_GRACE_S + 0.6, move=False)
    assert not [a for a in acts if a.system_id == 3 and isinstance(a, SetMode)]
    assert fleet.phase(3) == "released" and fleet.kinds("override", 3)[-1]["action"] == "release"


def test_a_vehicle_released_to_its_autopilot_yet_hovering_is_landed() -> None:
    fleet, t = _px4_in("cover")
    _failsafe(fleet, t, "RTL")
    fleet.step(t + 0.5, move=False)
    assert fleet.phase(3) == "released"
    v = fleet.vehicles[3]
    v.mode, v.mode_rx_s = "POSCTL", t + 2.0  # the Return was left: it hovers, armed
    fleet.run(t + 0.5, t + AUTOPILOT_RETURN_NET_S - 1.0, dt_s=1.0, move=False)
    assert fleet.phase(3) == "released"
    fleet.run(t + AUTOPILOT_RETURN_NET_S - 1.0, t + AUTOPILOT_RETURN_NET_S + 2.0, dt_s=1.0, move=False)
    assert any(isinstance(a, Land) and a.system_id == 3 for a in fleet.log)
    assert fleet.phase(3) != "released" or v.alt_m == 0.0
