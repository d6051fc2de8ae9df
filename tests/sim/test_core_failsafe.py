"""autopilot.failsafe.Failsafes on its own: handed the time, the airframe and the pack, no vehicle, no bytes."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import pytest

from vehicle_sim.autopilot.failsafe import Failsafes
from vehicle_sim.autopilot.machine import Autopilot
from vehicle_sim.autopilot.personality import ACCEPTED, FlightMode
from vehicle_sim.params import BatteryParams, VehicleParams
from vehicle_sim.physics.battery import BatteryState
from vehicle_sim.physics.dynamics import DynState

AIR = DynState(pos_ned_m=(0.0, 0.0, -5.0), on_ground=False)
CAPACITY_AS = 2.1 * 3600.0  # BatteryParams().capacity_ah, as BAT1_CAPACITY / BATT_CAPACITY see it


@dataclass
class Counts:
    low_battery_warnings: int = 0
    failsafes: int = 0


class Setup:
    """An Autopilot flying (armed, off the ground at t = 0) with its Failsafes; events collected."""

    def __init__(self, fly: bool = True, **params: Any) -> None:
        self.params = VehicleParams(**params)
        self.events: list[tuple[str, str]] = []
        self.counts = Counts()
        self.ap = Autopilot(self.params, self.notify)
        self.fs = Failsafes(self.ap, self.params.battery, self.counts, self.notify)
        if fly:
            assert self.ap.request_arm(True, False, 0.0, AIR, True) == ACCEPTED
            self.ap.update(0.0, AIR)
            assert self.ap.armed and not self.ap.landed

    def notify(self, kind: str, text: str) -> None:
        self.events.append((kind, text))

    def kinds(self) -> list[str]:
        return [kind for kind, _ in self.events]


def _volts(v: float) -> BatteryState:
    return BatteryState(used_as=1800.0, voltage_v=v, current_a=8.0)


def _remaining(frac: float) -> BatteryState:
    return BatteryState(used_as=(1.0 - frac) * CAPACITY_AS, voltage_v=11.0, current_a=8.0)


def test_arducopter_warns_after_the_low_timer_and_acts_once() -> None:
    s = Setup(personality="arducopter", low_battery_action="land", low_battery_timer_s=10.0)
    low = _volts(10.4)  # below BATT_LOW_VOLT 10.5, above BATT_CRT_VOLT 10.0
    for t_s in (0.0, 5.0, 9.9):
        s.fs.step(t_s, AIR, low)
    assert s.events == [] and s.counts == Counts()
    s.fs.step(10.0, AIR, low)  # held for BATT_LOW_TIMER
    assert s.events == [("low_battery", "Battery 1 is low 10.40V used 500 mAh"),
                        ("failsafe", "Battery failsafe: LAND")]
    assert s.counts == Counts(low_battery_warnings=1, failsafes=1) and s.ap.mode is FlightMode.LAND
    assert s.fs.battery_low_warned and s.fs.battery_failsafe_done and not s.fs.battery_critical_warned
    s.fs.step(30.0, AIR, _volts(9.9))  # critical now: warned, but the action was taken already
    assert s.kinds()[2:] == ["critical_battery"] and s.counts.failsafes == 1


def test_arducopter_timer_restarts_when_the_voltage_recovers() -> None:
    s = Setup(personality="arducopter", low_battery_timer_s=10.0)
    for t_s in (0.0, 6.0):
        s.fs.step(t_s, AIR, _volts(10.4))
    s.fs.step(7.0, AIR, _volts(10.6))
    for t_s in (8.0, 17.9):
        s.fs.step(t_s, AIR, _volts(10.4))
    assert s.events == []
    s.fs.step(18.0, AIR, _volts(10.4))
    assert s.kinds() == ["low_battery"] and s.counts == Counts(low_battery_warnings=1)  # action "none"


def test_arducopter_compares_the_biased_voltage_it_measures() -> None:
    s = Setup(personality="arducopter", low_battery_timer_s=0.0, battery=BatteryParams(voltage_bias_v=-0.2))
    s.fs.step(0.0, AIR, _volts(10.6))  # measured 10.4 V
    assert s.kinds() == ["low_battery"]
    assert not s.fs.battery_armable(_volts(10.6)) and s.fs.battery_armable(_volts(10.8))


@pytest.mark.parametrize(("action", "mode"), [("rtl", FlightMode.RTL), ("land", FlightMode.LAND)])
def test_px4_warns_by_remaining_capacity_at_once(action: str, mode: FlightMode) -> None:
    s = Setup(personality="px4", low_battery_action=action)  # BAT_LOW_THR 0.15, BAT_CRIT_THR 0.07
    s.fs.step(0.0, AIR, _remaining(0.16))
    assert s.events == []
    s.fs.step(0.1, AIR, _remaining(0.14))
    assert s.kinds() == ["low_battery", "failsafe"] and s.ap.mode is mode
    s.fs.step(0.2, AIR, _remaining(0.06))
    assert s.events[-1] == ("critical_battery", "Critical battery level! Land now")
    assert s.counts == Counts(low_battery_warnings=1, failsafes=1)
    assert s.fs.battery_armable(_remaining(0.08)) and not s.fs.battery_armable(_remaining(0.06))


def test_no_action_on_the_ground_and_a_fresh_pack_rearms() -> None:
    s = Setup(fly=False, personality="px4", low_battery_action="land")
    s.fs.step(0.0, DynState(), _remaining(0.1))
    assert s.kinds() == ["low_battery"] and s.counts.failsafes == 0  # disarmed on the ground
    s.fs.reset_battery()
    assert not (s.fs.battery_low_warned or s.fs.battery_critical_warned or s.fs.battery_failsafe_done)
    s.fs.step(1.0, DynState(), _remaining(0.1))
    assert s.kinds() == ["low_battery", "low_battery"] and s.counts.low_battery_warnings == 2


def test_a_depleted_pack_is_past_the_failsafes() -> None:
    s = Setup(personality="px4", low_battery_action="land")
    s.fs.step(0.0, AIR, replace(_remaining(0.0), depleted=True))
    assert s.events == [] and s.counts == Counts()
