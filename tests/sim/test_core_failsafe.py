"""autopilot.failsafe.Failsafes on its own: handed the time, the airframe and the pack, no vehicle, no bytes."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import pytest

from vehicle_sim.autopilot.failsafe import Failsafes
from vehicle_sim.autopilot.fence import FencePlan
from vehicle_sim.autopilot.machine import LAND_PAUSE_S, Autopilot
from vehicle_sim.autopilot.personality import ACCEPTED, FlightMode
from vehicle_sim.mavframe import mavlink as M
from vehicle_sim.params import BatteryParams, VehicleParams
from vehicle_sim.physics.battery import BatteryState
from vehicle_sim.physics.dynamics import DynState

AIR = DynState(pos_ned_m=(0.0, 0.0, -5.0), on_ground=False)
GROUND = DynState()
CAPACITY_AS = 2.1 * 3600.0  # BatteryParams().capacity_ah, as BAT1_CAPACITY / BATT_CAPACITY see it
FULL = BatteryState(used_as=0.0, voltage_v=12.4, current_a=8.0)
GCS = int(M.MAV_TYPE_GCS)


@dataclass
class Counts:
    low_battery_warnings: int = 0
    failsafes: int = 0


class Setup:
    """An Autopilot flying (armed in `mode`, off the ground at t = 0) with its Failsafes; events collected."""

    def __init__(self, fly: bool = True, mode: FlightMode | None = None, **params: Any) -> None:
        self.params = VehicleParams(**params)
        self.events: list[tuple[str, str]] = []
        self.counts = Counts()
        self.ap = Autopilot(self.params, self.notify)
        self.fs = Failsafes(self.ap, self.params.battery, self.counts, self.notify)
        if mode is not None:
            assert self.ap.request_mode(mode, 0.0, GROUND) == ACCEPTED
        if fly:
            assert self.ap.request_arm(True, False, 0.0, AIR) == ACCEPTED
            self.ap.update(0.0, AIR)
            assert self.ap.armed and not self.ap.landed
            self.events.clear()  # PX4's "Armed by external command": the setup's, not the failsafes'

    def notify(self, kind: str, text: str) -> None:
        if kind not in ("armed", "disarming"):  # ArduCopter's "Arming motors" / "Disarming motors": not failsafe events
            self.events.append((kind, text))

    def kinds(self) -> list[str]:
        return [kind for kind, _ in self.events]

    def texts(self) -> list[str]:
        return [text for _, text in self.events]

    def run(self, t0_s: float, t1_s: float, dyn: DynState = AIR, battery: BatteryState = FULL) -> None:
        """Step the failsafes every 0.1 s over [t0_s, t1_s]."""
        for k in range(round((t1_s - t0_s) / 0.1) + 1):
            self.fs.step(t0_s + 0.1 * k, dyn, battery)


def _volts(v: float) -> BatteryState:
    return BatteryState(used_as=1800.0, voltage_v=v, current_a=8.0)


def _remaining(frac: float) -> BatteryState:
    return BatteryState(used_as=(1.0 - frac) * CAPACITY_AS, voltage_v=11.0, current_a=8.0)


# ---- battery ---------------------------------------------------------------------------------------
def test_arducopter_warns_after_the_low_timer_acts_once_and_latches() -> None:
    s = Setup(personality="arducopter", low_battery_action="land", low_battery_timer_s=10.0, critical_voltage_v=10.0)
    low = _volts(10.4)  # below BATT_LOW_VOLT 10.5, above BATT_CRT_VOLT 10.0
    for t_s in (0.0, 5.0, 9.9):
        s.fs.step(t_s, AIR, low)
    assert s.events == [] and s.counts == Counts()
    s.fs.step(10.0, AIR, low)  # held for BATT_LOW_TIMER
    assert s.events == [("low_battery", "Battery 1 is low 10.40V used 500 mAh"), ("failsafe", "Battery Failsafe")]
    assert s.counts == Counts(low_battery_warnings=1, failsafes=1) and s.ap.mode is FlightMode.LAND
    assert s.fs.battery_low_warned and s.fs.battery_latched and not s.fs.battery_critical_warned
    s.fs.step(30.0, AIR, _volts(9.9))
    s.fs.step(40.0, AIR, _volts(9.9))  # critical for BATT_LOW_TIMER: warned; BATT_FS_CRT_ACT 0 ranks below LAND
    assert s.texts()[2:] == ["Battery 1 is critical 9.90V used 500 mAh"] and s.counts.failsafes == 1
    assert s.fs.prearm_failure(_volts(12.0), GROUND) == "PreArm: Battery failsafe"   # latched on a good pack
    s.fs.reset_battery()                                                              # a fresh pack
    assert s.fs.prearm_failure(_volts(12.0), GROUND) is None and not s.fs.battery_latched


def test_arducopter_failsafe_land_holds_before_it_descends() -> None:
    s = Setup(personality="arducopter", mode=FlightMode.GUIDED, low_battery_action="land", low_battery_timer_s=1.0)
    s.run(0.0, 1.0, battery=_volts(10.4))
    assert s.ap.mode is FlightMode.LAND
    hold = s.ap.update(1.0, AIR)
    assert hold.pos_ned_m == pytest.approx((0.0, 0.0, -5.0))                   # holding the altitude
    descend = s.ap.update(1.0 + LAND_PAUSE_S, AIR)
    assert descend.pos_ned_m == pytest.approx((0.0, 0.0, 0.0))                 # then landing
    assert descend.speed_down_m_s == pytest.approx(s.params.land_speed_m_s)


def test_arducopter_timer_restarts_when_the_voltage_recovers_and_a_zero_timer_never_fires() -> None:
    s = Setup(personality="arducopter", low_battery_timer_s=10.0)
    for t_s in (0.0, 6.0):
        s.fs.step(t_s, AIR, _volts(10.4))
    s.fs.step(7.0, AIR, _volts(10.6))
    for t_s in (8.0, 17.9):
        s.fs.step(t_s, AIR, _volts(10.4))
    assert s.events == []
    s.fs.step(18.0, AIR, _volts(10.4))
    # action "none": the announcement and the latch, no mode change
    assert s.texts() == ["Battery 1 is low 10.40V used 500 mAh", "Battery Failsafe"]
    assert s.counts == Counts(low_battery_warnings=1) and s.ap.mode is FlightMode.STABILIZE
    never = Setup(personality="arducopter", low_battery_timer_s=0.0)  # BATT_LOW_TIMER 0: no voltage failsafe
    never.run(0.0, 100.0, battery=_volts(10.0))
    assert never.events == []


def test_arducopter_checks_the_battery_only_while_armed() -> None:
    s = Setup(fly=False, personality="arducopter", low_battery_timer_s=1.0)
    s.run(0.0, 20.0, GROUND, _volts(10.4))
    assert s.events == [] and not s.fs.battery_latched
    assert s.fs.prearm_failure(_volts(10.4), GROUND) == "PreArm: Battery 1 low voltage failsafe"


def test_arducopter_disarms_when_the_failsafe_finds_it_landed() -> None:
    s = Setup(personality="arducopter", low_battery_action="rtl", low_battery_timer_s=1.0)
    s.ap.update(0.0, GROUND)
    s.ap.update(s.ap.land_detect_s + 0.5, GROUND)          # land detected, still armed
    assert s.ap.landed and s.ap.armed
    t = s.ap.land_detect_s + 1.0
    s.run(t, t + 1.1, GROUND, _volts(10.4))
    assert s.texts()[-1] == "Battery Failsafe - Disarming" and not s.ap.armed


def test_arducopter_compares_the_biased_voltage_it_measures() -> None:
    s = Setup(personality="arducopter", low_battery_timer_s=1.0, battery=BatteryParams(voltage_bias_v=-0.2))
    s.run(0.0, 1.0, battery=_volts(10.6))  # measured 10.4 V
    assert s.kinds()[0] == "low_battery"
    fresh = Setup(fly=False, personality="arducopter", battery=BatteryParams(voltage_bias_v=-0.2))
    assert fresh.fs.prearm_failure(_volts(10.6), GROUND) == "PreArm: Battery 1 low voltage failsafe"
    assert fresh.fs.prearm_failure(_volts(10.8), GROUND) is None


@pytest.mark.parametrize(("action", "mode"), [("rtl", FlightMode.RTL), ("land", FlightMode.LAND)])
def test_px4_warns_at_low_and_acts_at_critical_after_holding(action: str, mode: FlightMode) -> None:
    s = Setup(personality="px4", low_battery_action=action)  # BAT_LOW_THR 0.15, BAT_CRIT_THR 0.07
    s.fs.step(0.0, AIR, _remaining(0.16))
    assert s.events == []
    s.fs.step(0.1, AIR, _remaining(0.14))
    assert s.events == [("low_battery", "Low battery level! Return advised")] and s.counts.failsafes == 0
    s.fs.step(0.2, AIR, _remaining(0.06))
    assert s.texts()[1:] == ["Critical battery level! Land now", "Failsafe activated, entering Hold for 5 seconds\t"]
    assert s.ap.mode is FlightMode.LOITER                      # COM_FAIL_ACT_T: hold 5 s first
    s.run(0.3, 5.1, battery=_remaining(0.06))
    assert s.ap.mode is FlightMode.LOITER
    s.fs.step(5.2, AIR, _remaining(0.06))
    assert s.ap.mode is mode and s.texts()[-1] == "Failsafe activated\t"  # the action begins
    assert s.counts == Counts(low_battery_warnings=1, failsafes=1)
    assert s.fs.prearm_failure(_remaining(0.08), GROUND) is None
    assert s.fs.prearm_failure(_remaining(0.06), GROUND) == "Arming denied: battery too low"


def test_px4_return_or_land_lands_at_emergency() -> None:
    s = Setup(personality="px4", low_battery_action="rtl", firmware_params={"COM_FAIL_ACT_T": 0.0})
    s.fs.step(0.0, AIR, _remaining(0.06))
    assert s.ap.mode is FlightMode.RTL           # COM_LOW_BAT_ACT 3 at critical: Return
    s.fs.step(0.1, AIR, _remaining(0.04))
    assert s.ap.mode is FlightMode.LAND          # at BAT_EMERGEN_THR: Land
    assert s.texts()[-2:] == ["Emergency battery level! Landing", "Failsafe activated\t"]


def test_no_action_on_the_ground_and_a_fresh_pack_rearms() -> None:
    s = Setup(fly=False, personality="px4", low_battery_action="land")
    s.fs.step(0.0, GROUND, _remaining(0.1))
    assert s.kinds() == ["low_battery"] and s.counts.failsafes == 0  # disarmed on the ground
    s.fs.reset_battery()
    assert not (s.fs.battery_low_warned or s.fs.battery_critical_warned or s.fs.battery_failsafe_done)
    s.fs.step(1.0, GROUND, _remaining(0.1))
    assert s.kinds() == ["low_battery", "low_battery"] and s.counts.low_battery_warnings == 2


def test_a_depleted_pack_is_past_the_failsafes() -> None:
    s = Setup(personality="px4", low_battery_action="land")
    s.fs.step(0.0, AIR, replace(_remaining(0.0), depleted=True))
    assert s.events == [] and s.counts == Counts()


# ---- GCS loss --------------------------------------------------------------------------------------
@pytest.mark.parametrize(("enable", "mode"), [(1, FlightMode.RTL), (5, FlightMode.LAND), (7, FlightMode.BRAKE),
                                              (3, FlightMode.RTL), (99, FlightMode.RTL)])
def test_arducopter_gcs_loss_acts_after_fs_gcs_timeout(enable: int, mode: FlightMode) -> None:
    s = Setup(personality="arducopter", mode=FlightMode.GUIDED, firmware_params={"FS_GCS_ENABLE": enable})
    s.fs.note_heartbeat(255, GCS, 0.0)
    s.fs.note_heartbeat(200, GCS, 4.0)   # another station's heartbeat: not SYSID_MYGCS's, not counted
    s.run(0.0, 5.0)                      # FS_GCS_TIMEOUT 5 s: not more than 5 s yet
    assert s.events == [] and s.ap.mode is FlightMode.GUIDED
    s.fs.step(5.1, AIR, FULL)
    assert s.events == [("failsafe", "GCS Failsafe")] and s.ap.mode is mode and s.fs.gcs_failsafe
    s.fs.note_heartbeat(255, GCS, 6.0)
    s.fs.step(6.1, AIR, FULL)
    assert s.texts()[-1] == "GCS Failsafe Cleared" and s.ap.mode is mode and not s.fs.gcs_lost
    assert s.counts.failsafes == 1


def test_arducopter_gcs_loss_is_off_by_default_and_waits_for_a_first_heartbeat() -> None:
    off = Setup(personality="arducopter", mode=FlightMode.GUIDED)
    off.fs.note_heartbeat(255, GCS, 0.0)
    off.run(0.0, 60.0)
    never_heard = Setup(personality="arducopter", mode=FlightMode.GUIDED, firmware_params={"FS_GCS_ENABLE": 1})
    never_heard.run(0.0, 60.0)
    assert off.events == never_heard.events == []
    assert off.ap.mode is never_heard.ap.mode is FlightMode.GUIDED


def test_arducopter_gcs_loss_in_pilot_modes_disarmed_and_landed() -> None:
    loiter = Setup(personality="arducopter", mode=FlightMode.LOITER, firmware_params={"FS_GCS_ENABLE": 1})
    no_options = Setup(personality="arducopter", mode=FlightMode.LOITER,
                       firmware_params={"FS_GCS_ENABLE": 1, "FS_OPTIONS": 0})
    disarmed = Setup(fly=False, personality="arducopter", firmware_params={"FS_GCS_ENABLE": 1})
    landed = Setup(personality="arducopter", mode=FlightMode.GUIDED, firmware_params={"FS_GCS_ENABLE": 1})
    landed.ap.update(0.0, GROUND)
    landed.ap.update(landed.ap.land_detect_s + 0.5, GROUND)
    for s in (loiter, no_options, disarmed, landed):
        s.fs.note_heartbeat(255, GCS, 0.0)
        s.run(0.0, 5.1, GROUND if s is landed else AIR)
    assert loiter.texts() == ["GCS Failsafe - Continuing Pilot Control"] and loiter.ap.mode is FlightMode.LOITER
    assert no_options.texts() == ["GCS Failsafe"] and no_options.ap.mode is FlightMode.RTL
    assert disarmed.texts() == ["GCS Failsafe"] and not disarmed.ap.armed
    assert landed.texts() == ["GCS Failsafe - Disarming"] and not landed.ap.armed


@pytest.mark.parametrize(("act", "mode"), [(2, FlightMode.RTL), (3, FlightMode.LAND)])
def test_px4_datalink_loss_holds_then_acts(act: int, mode: FlightMode) -> None:
    s = Setup(personality="px4", firmware_params={"NAV_DLL_ACT": act})
    s.fs.note_heartbeat(7, GCS, 0.0)     # PX4 counts any ground station's heartbeat
    s.run(0.0, 10.0)                     # COM_DL_LOSS_T 10 s
    assert s.events == []
    s.fs.step(10.1, AIR, FULL)
    assert s.texts() == ["Connection to ground station lost", "Failsafe activated, entering Hold for 5 seconds\t"]
    assert s.ap.mode is FlightMode.LOITER
    s.run(10.2, 15.0)
    assert s.ap.mode is FlightMode.LOITER
    s.fs.step(15.1, AIR, FULL)           # COM_FAIL_ACT_T 5 s later
    assert s.ap.mode is mode and s.counts.failsafes == 1


def test_px4_datalink_loss_reported_without_action_by_default_and_cancelled_when_regained() -> None:
    off = Setup(personality="px4")
    off.fs.note_heartbeat(7, GCS, 0.0)
    off.fs.note_heartbeat(7, int(M.MAV_TYPE_QUADROTOR), 8.0)   # not a ground station
    off.run(0.0, 10.1)
    assert off.texts() == ["Connection to ground station lost"] and off.ap.mode is FlightMode.LOITER  # its boot mode
    back = Setup(personality="px4", firmware_params={"NAV_DLL_ACT": 2})
    back.fs.note_heartbeat(7, GCS, 0.0)
    back.run(0.0, 10.1)
    back.fs.note_heartbeat(7, GCS, 12.0)
    back.run(12.0, 20.0)
    assert back.texts() == ["Connection to ground station lost", "Failsafe activated, entering Hold for 5 seconds\t",
                            "Data link regained"]
    assert back.ap.mode is FlightMode.LOITER   # the Return never came


# ---- fence -----------------------------------------------------------------------------------------
SQUARE = FencePlan(inclusion_polygons=(((-10.0, -10.0), (-10.0, 10.0), (10.0, 10.0), (10.0, -10.0)),))


def _at(north: float, east: float, alt: float) -> DynState:
    return DynState(pos_ned_m=(north, east, -alt), on_ground=False)


def test_arducopter_altitude_fence_breach_rtl_clear_and_backup() -> None:
    s = Setup(personality="arducopter", mode=FlightMode.GUIDED,
              firmware_params={"FENCE_ENABLE": 1, "FENCE_TYPE": 1, "FENCE_ALT_MAX": 10})
    assert s.fs.fence_sensor_bits() == (True, True, True)
    s.fs.step(0.0, _at(0.0, 0.0, 9.9), FULL)
    assert s.events == []
    s.fs.step(0.1, _at(0.0, 0.0, 10.0), FULL)
    assert s.events == [("fence", "Fence Breached")] and s.ap.mode is FlightMode.RTL
    assert s.fs.fence_sensor_bits() == (True, True, False)
    s.fs.step(0.2, _at(0.0, 0.0, 29.9), FULL)
    assert len(s.events) == 1                                     # still the same breach
    s.fs.step(0.3, _at(0.0, 0.0, 30.1), FULL)                    # past the backup fence 20 m higher
    assert s.texts() == ["Fence Breached", "Fence Breached"]
    s.fs.step(0.4, _at(0.0, 0.0, 9.0), FULL)
    assert s.texts()[-1] == "Fence breach cleared" and s.fs.fence_sensor_bits() == (True, True, True)


@pytest.mark.parametrize(("action", "mode"), [(0, FlightMode.GUIDED), (2, FlightMode.LAND), (4, FlightMode.BRAKE)])
def test_arducopter_polygon_fence_action(action: int, mode: FlightMode) -> None:
    s = Setup(personality="arducopter", mode=FlightMode.GUIDED,
              firmware_params={"FENCE_ENABLE": 1, "FENCE_TYPE": 4, "FENCE_ACTION": action})
    assert s.fs.fence_sensor_bits() == (False, False, True)  # no plan yet: nothing present, healthy
    assert s.fs.prearm_failure(FULL, GROUND) == "PreArm: Fences enabled, but none selected"
    s.fs.set_fence_plan(SQUARE)
    assert s.fs.prearm_failure(FULL, GROUND) is None
    s.fs.step(0.0, _at(9.0, 0.0, 5.0), FULL)
    s.fs.step(0.1, _at(10.5, 0.0, 5.0), FULL)
    assert s.texts() == ["Fence Breached"] and s.ap.mode is mode
    assert s.fs.prearm_failure(FULL, _at(10.5, 0.0, 0.0)) == "PreArm: Vehicle breaching Polygon fence"
    assert s.counts.failsafes == (0 if action == 0 else 1)


def test_arducopter_lands_far_outside_and_reports_only_with_fence_off() -> None:
    far = Setup(personality="arducopter", mode=FlightMode.GUIDED,
                firmware_params={"FENCE_ENABLE": 1, "FENCE_TYPE": 2, "FENCE_RADIUS": 50})
    far.fs.step(0.0, _at(151.0, 0.0, 5.0), FULL)   # 101 m past the circle: AC_FENCE_GIVE_UP_DISTANCE
    assert far.ap.mode is FlightMode.LAND
    off = Setup(personality="arducopter", mode=FlightMode.GUIDED, firmware_params={"FENCE_TYPE": 2, "FENCE_RADIUS": 50})
    off.fs.step(0.0, _at(151.0, 0.0, 5.0), FULL)
    assert off.events == [] and off.fs.fence_sensor_bits() == (True, False, True)


def test_px4_geofence_holds_then_lands_and_is_off_without_gf_action() -> None:
    s = Setup(personality="px4", firmware_params={"GF_ACTION": 5, "GF_MAX_VER_DIST": 10})
    assert s.fs.fence_sensor_bits() == (False, False, False)  # v1.14's SYS_STATUS has no geofence bits
    s.fs.step(0.0, _at(0.0, 0.0, 10.5), FULL)
    assert s.texts() == ["Geofence exceeded max vertical distance by 0.5 m", "Failsafe activated, entering Hold for 5 seconds\t"]
    assert s.ap.mode is FlightMode.LOITER
    s.run(0.1, 5.0, _at(0.0, 0.0, 10.5))
    assert s.ap.mode is FlightMode.LAND
    s2 = Setup(personality="px4", firmware_params={"GF_ACTION": 0, "GF_MAX_VER_DIST": 10})
    s2.fs.set_fence_plan(SQUARE)
    s2.fs.step(0.0, _at(50.0, 0.0, 20.0), FULL)
    assert s2.events == [] and s2.fs.fence_sensor_bits() == (False, False, False)


def test_px4_polygon_inclusion_is_a_union() -> None:
    other = ((20.0, -10.0), (20.0, 10.0), (40.0, 10.0), (40.0, -10.0))
    s = Setup(personality="px4", firmware_params={"GF_ACTION": 3, "COM_FAIL_ACT_T": 0})
    s.fs.set_fence_plan(replace(SQUARE, inclusion_polygons=SQUARE.inclusion_polygons + (other,)))
    s.fs.step(0.0, _at(30.0, 0.0, 5.0), FULL)   # inside the second zone only: inside
    assert s.events == []
    s.fs.step(0.1, _at(15.0, 0.0, 5.0), FULL)   # between them
    assert s.texts() == ["Geofence violation", "Failsafe activated\t"] and s.ap.mode is FlightMode.RTL


@pytest.mark.parametrize("personality", ["arducopter", "px4"])
def test_a_circle_inclusion_zone_of_the_fence_plan_acts_on_leaving_it(personality: str) -> None:
    """The plan's NAV_FENCE_CIRCLE_INCLUSION (a zone, not FENCE_RADIUS): leaving it is a breach and
    the configured action follows (ArduCopter FENCE_ACTION 1: RTL; PX4 GF_ACTION 3: Return)."""
    params = ({"FENCE_ENABLE": 1, "FENCE_TYPE": 4, "FENCE_ACTION": 1} if personality == "arducopter"
              else {"GF_ACTION": 3, "COM_FAIL_ACT_T": 0})
    s = Setup(personality=personality, mode=FlightMode.GUIDED if personality == "arducopter" else None,
              firmware_params=params)
    s.fs.set_fence_plan(FencePlan(inclusion_circles=((5.0, 5.0, 15.0),)))
    s.fs.step(0.0, _at(5.0, 19.0, 5.0), FULL)   # 14 m from the centre: inside
    assert s.events == [] and s.ap.mode is not FlightMode.RTL
    s.fs.step(0.1, _at(5.0, 20.5, 5.0), FULL)   # 15.5 m out
    assert s.texts()[0] in ("Fence Breached", "Geofence violation") and s.ap.mode is FlightMode.RTL
