"""The autopilot's failsafes: checks run once per physics step, handed the time and the vehicle state.

`Failsafes.step(now_s, dyn, battery)` runs after the airframe and the pack have been stepped to
`now_s` (the end of the step), before the telemetry due at that time is built; what it decides
(a mode change through `Autopilot.enter_failsafe`, a warning) is in that telemetry. Today it holds
the battery failsafe: ArduCopter warns below BATT_LOW_VOLT / BATT_CRT_VOLT held for BATT_LOW_TIMER
and acts by BATT_FS_LOW_ACT; PX4 warns below BAT_LOW_THR / BAT_CRIT_THR of capacity and acts by
COM_LOW_BAT_ACT; once per pack. `battery_armable` is the matching pre-arm check.

Where a new failsafe goes (GCS loss: FS_GCS_ENABLE, PX4 NAV_DLL_ACT after COM_DL_LOSS_T; a fence
breach; DISARM_DELAY-style timers): one more `_step_*` method called from `step`, its memory an
attribute of `Failsafes` (re-armed where it should be, as `reset_battery` is at a pack swap), its
parameters `Autopilot.settings` keys exposed by a `ParamSpec` in the personality, and what it needs
of the vehicle an argument of `step`. Events go to `notify(kind, text)`, as the `Autopilot`'s do.
Nothing here reads a clock or touches bytes.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from vehicle_sim.autopilot.machine import Autopilot
from vehicle_sim.autopilot.personality import ARDUCOPTER
from vehicle_sim.params import BatteryParams
from vehicle_sim.physics import battery as bat
from vehicle_sim.physics.battery import BatteryState
from vehicle_sim.physics.dynamics import DynState

__all__ = ["FailsafeCounters", "Failsafes"]


class FailsafeCounters(Protocol):
    """The vehicle counters the failsafes advance (`SimCounters` has them)."""

    low_battery_warnings: int
    failsafes: int


class Failsafes:
    """The failsafes of one vehicle's `Autopilot`; times are vehicle time (s)."""

    def __init__(self, autopilot: Autopilot, battery_params: BatteryParams, counters: FailsafeCounters,
                 notify: Callable[[str, str], None]) -> None:
        self.autopilot = autopilot
        self._voltage_bias_v = battery_params.voltage_bias_v
        self._counters = counters
        self._notify = notify
        self.battery_low_since_s: float | None = None   # ArduCopter: below a threshold since
        self.battery_low_warned = False
        self.battery_critical_warned = False
        self.battery_failsafe_done = False              # the action is taken once per pack

    def step(self, now_s: float, dyn: DynState, battery: BatteryState) -> None:
        """Run every failsafe at `now_s`, the end of the physics step that gave `dyn` and `battery`."""
        if not battery.depleted:
            self._step_battery(now_s, dyn, battery)

    def reset_battery(self) -> None:
        """A fresh pack: the battery warnings and failsafe re-arm."""
        self.battery_low_since_s = None
        self.battery_low_warned = self.battery_critical_warned = self.battery_failsafe_done = False

    def battery_armable(self, battery: BatteryState) -> bool:
        """Pre-arm check: ArduCopter refuses with a battery failsafe pending (below BATT_LOW_VOLT),
        PX4 below BAT_CRIT_THR of capacity."""
        ap = self.autopilot
        s = ap.settings
        if ap.personality is ARDUCOPTER:
            low = s["low_voltage_v"]
            return low <= 0.0 or battery.voltage_v + self._voltage_bias_v > low
        return bat.remaining_frac(battery, s["capacity_mah"] / 1000.0) > s["critical_remaining_frac"]

    def _step_battery(self, t_s: float, dyn: DynState, battery: BatteryState) -> None:
        ap = self.autopilot
        s = ap.settings
        if ap.personality is ARDUCOPTER:
            v = battery.voltage_v + self._voltage_bias_v
            low = s["low_voltage_v"] > 0.0 and v < s["low_voltage_v"]
            crit = s["critical_voltage_v"] > 0.0 and v < s["critical_voltage_v"]
            if low or crit:
                if self.battery_low_since_s is None:
                    self.battery_low_since_s = t_s
                if t_s - self.battery_low_since_s < s["low_battery_timer_s"]:
                    return
            else:
                self.battery_low_since_s = None
                return
        else:
            rem = bat.remaining_frac(battery, s["capacity_mah"] / 1000.0)
            low = rem < s["low_remaining_frac"]
            crit = rem < s["critical_remaining_frac"]
        if low and not self.battery_low_warned:
            self.battery_low_warned = True
            self._counters.low_battery_warnings += 1
            if ap.personality is ARDUCOPTER:
                self._notify("low_battery", f"Battery 1 is low {battery.voltage_v:.2f}V used "
                                            f"{battery.consumed_mah:.0f} mAh")
            else:
                self._notify("low_battery", "Low battery level! Return advised")
        if crit and not self.battery_critical_warned:
            self.battery_critical_warned = True
            self._notify("critical_battery", "Battery 1 is critical" if ap.personality is ARDUCOPTER
                         else "Critical battery level! Land now")
        action = ap.failsafe_action()
        if low and action != "none" and not self.battery_failsafe_done and ap.armed and not ap.landed:
            self.battery_failsafe_done = True
            self._counters.failsafes += 1
            ap.enter_failsafe(action, dyn)
            self._notify("failsafe", f"Battery failsafe: {ap.mode_name()}")
