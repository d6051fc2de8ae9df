"""The autopilot's failsafes: checks run once per physics step, handed the time and the vehicle state.

`Failsafes.step(now_s, dyn, battery)` runs after the airframe and the pack have been stepped to
`now_s` (the end of the step), before the telemetry due at that time is built; what it decides (a
mode change through `Autopilot.enter_failsafe`, a warning) is in that telemetry. The GCS heartbeats
it counts from come through `note_heartbeat`, the fence plan through `set_fence_plan`.

- Battery. ArduCopter (AP_BattMonitor, checked only while armed): below BATT_LOW_VOLT (BATT_CRT_VOLT)
  for BATT_LOW_TIMER (0: never) is the low (critical) failsafe: "Battery 1 is low 10.40V used
  500 mAh", then "Battery Failsafe" and BATT_FS_LOW_ACT (BATT_FS_CRT_ACT), or a disarm if landed;
  the level only rises (an action of equal or higher priority than the last one taken) and latches:
  arming is refused ("PreArm: Battery failsafe") until a fresh pack or a reboot. PX4 (v1.14):
  warnings below BAT_LOW_THR / BAT_CRIT_THR / BAT_EMERGEN_THR of capacity; COM_LOW_BAT_ACT acts
  at critical (3: Return, then Land at emergency).
- GCS loss. ArduCopter: with FS_GCS_ENABLE set, more than FS_GCS_TIMEOUT since the last HEARTBEAT
  of system SYSID_MYGCS (none before the first): "GCS Failsafe" and the action (disarmed: only the
  text; landed: "GCS Failsafe - Disarming"; in a pilot-controlled mode, STABILIZE, LOITER or BRAKE,
  with FS_OPTIONS bit 16, the default: "GCS Failsafe - Continuing Pilot Control" and no action);
  "GCS Failsafe Cleared" when heartbeats return. PX4:
  more than COM_DL_LOSS_T since any GCS's HEARTBEAT: "Connection to ground station lost", NAV_DLL_ACT
  while flying; "Data link regained".
- Fence. ArduCopter with FENCE_ENABLE: the FENCE_TYPE fences present (max altitude, circle of
  FENCE_RADIUS around home, the fence plan's zones) are checked always; a new breach while armed is
  "Fence Breached" and FENCE_ACTION (landed: a disarm; more than 100 m out: LAND); "Fence breach
  cleared". PX4 with GF_ACTION: GF_MAX_VER_DIST, GF_MAX_HOR_DIST and the plan's zones (inside any
  inclusion zone is inside); a new breach while flying acts by GF_ACTION.
- Actions are what `Autopilot.enter_failsafe` flies. SmartRTL (ArduCopter 3, 4) and AUTO
  DO_LAND_START (6) are flown as RTL, the home they return to; Brake-or-Land (7, FENCE_ACTION 4) as
  BRAKE; PX4 Lockdown as Terminate (motors off). ArduCopter's failsafe LAND (battery, GCS) holds
  `LAND_PAUSE_S` before descending, a fence LAND does not. PX4 holds (AUTO.LOITER) COM_FAIL_ACT_T
  before a Return or Land; a mode change in that time cancels it.
Nothing here reads a clock or touches bytes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim.autopilot.fence import (
    ALT_MAX,
    CIRCLE,
    GIVE_UP_DISTANCE_M,
    POLYGON,
    FenceMonitor,
    FencePlan,
    fence_names,
)
from vehicle_sim.autopilot.machine import LAND_PAUSE_S, Autopilot
from vehicle_sim.autopilot.personality import ARDUCOPTER, FlightMode
from vehicle_sim.params import BatteryParams
from vehicle_sim.physics import battery as bat
from vehicle_sim.physics.battery import BatteryState
from vehicle_sim.physics.dynamics import DynState

__all__ = ["FailsafeCounters", "Failsafes"]

# Native parameter value -> the behaviour flown (see the module docstring); others as noted per table.
_AP_BATTERY = {0: "none", 1: "land", 2: "rtl", 3: "rtl", 4: "rtl", 5: "terminate", 6: "rtl", 7: "hold"}
_AP_PRIORITY = (5, 1, 2, 4, 3, 0)  # Copter::_failsafe_priorities: TERMINATE, LAND, RTL, SMARTRTL_LAND, SMARTRTL, NONE
_AP_GCS = {0: "none", 1: "rtl", 2: "rtl", 3: "rtl", 4: "rtl", 5: "land", 6: "rtl", 7: "hold"}  # else RTL
_AP_FENCE = {0: "none", 1: "rtl", 2: "land", 3: "rtl", 4: "hold", 5: "rtl"}                    # else RTL
_PX4_DLL = {1: "hold", 2: "rtl", 3: "land", 5: "terminate", 6: "terminate"}                  # else none
_PX4_FENCE = {1: "warn", 2: "hold", 3: "rtl", 4: "terminate", 5: "land"}                      # else none
_AP_PILOT_MODES = (FlightMode.STABILIZE, FlightMode.LOITER, FlightMode.BRAKE)  # not Mode::is_autopilot()
_LOW, _CRITICAL, _EMERGENCY = 1, 2, 3
_MAV_TYPE_GCS = int(mavlink.MAV_TYPE_GCS)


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
        self._arducopter = autopilot.personality is ARDUCOPTER
        self.battery_level = 0                       # 0 ok, 1 low, 2 critical, 3 emergency (PX4)
        self.battery_failsafe_done = False           # an action was taken (ArduCopter: the latch)
        self._low_since_s: float | None = None       # ArduCopter BATT_LOW_TIMER timers
        self._critical_since_s: float | None = None
        self._battery_priority = len(_AP_PRIORITY)   # ArduCopter: lowest priority index acted on
        self.gcs_last_seen_s: float | None = None
        self.gcs_lost = False
        self.fence_plan: FencePlan | None = None
        self.fence = FenceMonitor()
        self._pending: tuple[str, float, str] | None = None  # PX4: (action, at_s, cause) after COM_FAIL_ACT_T

    # ---- state the telemetry reads ---------------------------------------------------------
    @property
    def battery_low_warned(self) -> bool:
        return self.battery_level >= _LOW

    @property
    def battery_critical_warned(self) -> bool:
        return self.battery_level >= _CRITICAL

    @property
    def gcs_failsafe(self) -> bool:
        """The GCS-loss failsafe is on (the link is lost and FS_GCS_ENABLE / NAV_DLL_ACT set)."""
        return self.gcs_lost and self.autopilot.settings["gcs_failsafe"] != 0.0

    @property
    def battery_latched(self) -> bool:
        """ArduCopter's AP_BattMonitor::has_failsafed (the battery unhealthy in SYS_STATUS)."""
        return self._arducopter and self.battery_level > 0

    def fence_sensor_bits(self) -> tuple[bool, bool, bool]:
        """(present, enabled, healthy) of MAV_SYS_STATUS_GEOFENCE, as AC_Fence::sys_status_*: present
        if a configured fence exists (altitude and circle always, polygons once a plan with zones is
        loaded), enabled if present, FENCE_ENABLE set and FENCE_ACTION not report-only, healthy
        unless breached (so, present or not, healthy until a breach: a station reads no breach on
        connect). PX4 v1.14 never reports it: SYS_STATUS.hpp fills the sensor bits from commander's
        health report, which has no geofence component (measured on SIH: present 0x0220002d,
        enabled 0x0221002d, health 0x2220803f or 0x3220803f, with or without a fence)."""
        if not self._arducopter:
            return False, False, False
        present = self._fence_mask() != 0
        s = self.autopilot.settings
        enabled = present and s["fence_enable"] >= 0.5 and int(s["fence_action"]) != 0
        return present, enabled, not (present and self.fence.breached)

    # ---- inputs ------------------------------------------------------------------------------
    def note_heartbeat(self, system_id: int, mav_type: int, now_s: float) -> None:
        """A HEARTBEAT received: ArduCopter counts SYSID_MYGCS's, PX4 any ground station's."""
        if self._arducopter:
            if system_id == int(self.autopilot.settings["gcs_system_id"]):
                self.gcs_last_seen_s = now_s
        elif mav_type == _MAV_TYPE_GCS:
            self.gcs_last_seen_s = now_s

    def set_fence_plan(self, plan: FencePlan | None) -> None:
        """The fence plan just uploaded (None: cleared)."""
        self.fence_plan = plan if plan is not None and plan.has_zones else None

    def reset_battery(self) -> None:
        """A fresh pack: the battery warnings, failsafe and latch re-arm."""
        self.battery_level = 0
        self.battery_failsafe_done = False
        self._low_since_s = self._critical_since_s = None
        self._battery_priority = len(_AP_PRIORITY)

    def reboot(self) -> None:
        """An autopilot reboot clears what the firmware keeps in RAM (the fence plan is stored)."""
        self.reset_battery()
        self.gcs_last_seen_s = None
        self.gcs_lost = False
        self.fence.clear()
        self._pending = None

    def prearm_failure(self, battery: BatteryState, dyn: DynState, since_boot_s: float = math.inf) -> str | None:
        """The text of the first failed pre-arm check, None if arming may go on. ArduCopter: no
        position estimate yet (``prearm_wait_s`` after boot), the battery latch, the pack below
        BATT_LOW_VOLT / BATT_CRT_VOLT now (unless ARMING_CHECK leaves out ALL and BATTERY),
        FENCE_ENABLE without a fence, a fence breached; PX4: EKF2's pre-flight check until
        ``prearm_wait_s`` after boot, below BAT_CRIT_THR of capacity."""
        s = self.autopilot.settings
        if self._arducopter:
            if since_boot_s < s["prearm_wait_s"]:
                return "Arm: Need Position Estimate"
            if self.battery_latched:
                return "PreArm: Battery failsafe"
            v = battery.voltage_v + self._voltage_bias_v
            checks = int(s["arming_check"])  # ARMING_CHECK: 1 all, bit 8 (256) the battery monitor's
            if not checks & (1 | 256):
                pass
            elif battery.depleted or (s["low_voltage_v"] > 0.0 and v < s["low_voltage_v"]):
                return "PreArm: Battery 1 low voltage failsafe"
            elif s["critical_voltage_v"] > 0.0 and v < s["critical_voltage_v"]:
                return "PreArm: Battery 1 critical voltage failsafe"
            if s["fence_enable"] >= 0.5:
                if self._fence_mask() == 0:
                    return "PreArm: Fences enabled, but none selected"
                self._step_fence_arducopter(dyn, check_only=True)
                if self.fence.breached:
                    return f"PreArm: Vehicle breaching {fence_names(self.fence.breached)}"
            return None
        if since_boot_s < s["prearm_wait_s"]:  # EKF2's checks, as v1.14.3 SIH failed them for a while
            return "Preflight Fail: horizontal velocity unstable"
        if battery.depleted or bat.remaining_frac(battery, s["capacity_mah"] / 1000.0) <= s["critical_remaining_frac"]:
            return "Arming denied: battery too low"
        return None

    # ---- the step ------------------------------------------------------------------------------
    def step(self, now_s: float, dyn: DynState, battery: BatteryState) -> None:
        """Run every failsafe at `now_s`, the end of the physics step that gave `dyn` and `battery`."""
        ap = self.autopilot
        s = ap.settings
        if not battery.depleted:
            if self._arducopter:
                self._step_battery_arducopter(now_s, dyn, battery)
            else:
                self._step_battery_px4(now_s, dyn, battery)
        if self.gcs_last_seen_s is not None and (s["gcs_failsafe"] != 0.0 or self.gcs_lost or not self._arducopter):
            self._step_gcs(now_s, dyn)
        if self._arducopter:
            if s["fence_enable"] >= 0.5 or self.fence.breached:
                self._step_fence_arducopter(dyn)
        elif s["fence_action"] != 0.0 or self.fence.breached:
            self._step_fence_px4(now_s, dyn)
        if self._pending is not None:
            self._step_pending(now_s, dyn)

    # ---- battery -------------------------------------------------------------------------------
    def _step_battery_arducopter(self, t_s: float, dyn: DynState, battery: BatteryState) -> None:
        ap = self.autopilot
        if not ap.armed:
            self._low_since_s = self._critical_since_s = None
            return
        s = ap.settings
        v = battery.voltage_v + self._voltage_bias_v
        timer_s = s["low_battery_timer_s"]
        level = 0
        if s["critical_voltage_v"] > 0.0 and v < s["critical_voltage_v"]:
            if self._critical_since_s is None:
                self._critical_since_s = t_s
            if timer_s > 0.0 and t_s - self._critical_since_s >= timer_s:
                level = _CRITICAL
        else:
            self._critical_since_s = None
        if s["low_voltage_v"] > 0.0 and v < s["low_voltage_v"]:
            if self._low_since_s is None:
                self._low_since_s = t_s
            if level == 0 and timer_s > 0.0 and t_s - self._low_since_s >= timer_s:
                level = _LOW
        else:
            self._low_since_s = None
        if level <= self.battery_level:
            return
        self.battery_level = level
        name = "low" if level == _LOW else "critical"
        if level == _LOW:
            self._counters.low_battery_warnings += 1
        self._notify(f"{name}_battery", f"Battery 1 is {name} {v:.2f}V used {battery.consumed_mah:.0f} mAh")
        native = int(s["low_battery_action" if level == _LOW else "critical_battery_action"])
        priority = _AP_PRIORITY.index(native) if native in _AP_PRIORITY else len(_AP_PRIORITY)
        if priority > self._battery_priority:
            return
        self._battery_priority = priority
        self.battery_failsafe_done = True
        if ap.landed:
            self._act("disarm", dyn, t_s)
            self._notify("failsafe", "Battery Failsafe - Disarming")
            return
        self._notify("failsafe", "Battery Failsafe")
        action = _AP_BATTERY.get(native, "none")
        if action != "none":
            self._act(action, dyn, t_s, LAND_PAUSE_S)

    def _step_battery_px4(self, t_s: float, dyn: DynState, battery: BatteryState) -> None:
        ap = self.autopilot
        s = ap.settings
        rem = bat.remaining_frac(battery, s["capacity_mah"] / 1000.0)
        level = (_EMERGENCY if rem < s["emergency_remaining_frac"] else _CRITICAL if rem < s["critical_remaining_frac"]
                 else _LOW if rem < s["low_remaining_frac"] else 0)
        if level <= self.battery_level:
            if not ap.armed:
                self.battery_level = level  # PX4 lets the warning fall only while disarmed
            return
        self.battery_level = level
        if level == _LOW:
            self._counters.low_battery_warnings += 1
            self._notify("low_battery", "Low battery level! Return advised")
            return
        self._notify("critical_battery", "Critical battery level! Land now" if level == _CRITICAL
                     else "Emergency battery level! Landing")
        native = int(s["low_battery_action"])
        action = {1: "rtl", 2: "land", 3: "rtl" if level == _CRITICAL else "land"}.get(native, "none")
        if action != "none" and ap.armed and not ap.landed:
            self.battery_failsafe_done = True
            self._act_px4(action, dyn, t_s, "battery")

    # ---- GCS loss ------------------------------------------------------------------------------
    def _step_gcs(self, t_s: float, dyn: DynState) -> None:
        ap = self.autopilot
        s = ap.settings
        assert self.gcs_last_seen_s is not None
        silent_s = t_s - self.gcs_last_seen_s
        timeout_s = s["gcs_timeout_s"]
        if self.gcs_lost:
            if silent_s < timeout_s:
                self.gcs_lost = False
                if self._arducopter:
                    self._notify("failsafe", "GCS Failsafe Cleared")
                else:
                    self._notify("link", "Data link regained")
                    if self._pending is not None and self._pending[2] == "gcs":
                        self._pending = None  # the datalink failsafe clears before it acted
            return
        if silent_s <= timeout_s:
            return
        self.gcs_lost = True
        native = int(s["gcs_failsafe"])
        if self._arducopter:
            options = int(s["fs_options"])
            if not ap.armed:
                self._notify("failsafe", "GCS Failsafe")
            elif ap.landed:
                self._act("disarm", dyn, t_s)
                self._notify("failsafe", "GCS Failsafe - Disarming")
            elif ap.is_landing() and self.battery_failsafe_done and self._battery_priority <= 1:
                self._notify("failsafe", "GCS + Battery Failsafe - Continuing Landing")
                self._act("land", dyn, t_s, LAND_PAUSE_S)
            elif ap.is_landing() and options & 8:
                self._notify("failsafe", "GCS Failsafe - Continuing Landing")
            elif options & 16 and ap.mode in _AP_PILOT_MODES:
                self._notify("failsafe", "GCS Failsafe - Continuing Pilot Control")
            else:
                self._notify("failsafe", "GCS Failsafe")
                self._act(_AP_GCS.get(native, "rtl"), dyn, t_s, LAND_PAUSE_S)
            return
        self._notify("link", "Connection to ground station lost")
        action = _PX4_DLL.get(native, "none")
        if action != "none" and ap.armed and not ap.landed:
            self._act_px4(action, dyn, t_s, "gcs")

    # ---- fence ---------------------------------------------------------------------------------
    def _fence_mask(self) -> int:
        """The fences that exist: ArduCopter FENCE_TYPE's present ones; PX4 the GF_ distances set
        and the plan's zones."""
        s = self.autopilot.settings
        zones = POLYGON if self.fence_plan is not None else 0
        if self._arducopter:
            return int(s["fence_type"]) & (ALT_MAX | CIRCLE | zones)
        if s["fence_action"] == 0.0:
            return 0
        return ((ALT_MAX if s["fence_alt_max_m"] > 0.0 else 0) | (CIRCLE if s["fence_radius_m"] > 0.0 else 0)
                | zones)

    def _step_fence_arducopter(self, dyn: DynState, check_only: bool = False) -> None:
        ap = self.autopilot
        s = ap.settings
        if s["fence_enable"] < 0.5:
            self.fence.clear()
            return
        before = self.fence.breached
        p = dyn.pos_ned_m
        new = self.fence.check(self._fence_mask(), -p[2], p[0], p[1], s["fence_alt_max_m"], s["fence_radius_m"],
                               self.fence_plan)
        if check_only or not ap.armed:
            return
        if new:
            if not ap.landed:
                self._notify("fence", "Fence Breached")
            native = int(s["fence_action"])
            if native == 0:
                return
            if ap.landed:
                self._act("disarm", dyn, 0.0)
            elif self.fence.breach_distance_m > GIVE_UP_DISTANCE_M:
                self._act("land", dyn, 0.0)
            else:
                self._act(_AP_FENCE.get(native, "rtl"), dyn, 0.0)
        elif before and not self.fence.breached and not ap.landed:
            self._notify("fence", "Fence breach cleared")

    def _step_fence_px4(self, t_s: float, dyn: DynState) -> None:
        ap = self.autopilot
        s = ap.settings
        mask = self._fence_mask()
        if not mask:
            self.fence.clear()
            return
        p = dyn.pos_ned_m
        alt_m, home_m = -p[2], (p[0] ** 2 + p[1] ** 2) ** 0.5
        new = self.fence.check(mask, alt_m, p[0], p[1], s["fence_alt_max_m"], s["fence_radius_m"],
                               self.fence_plan, union=True, backup=False)
        if not new or not ap.armed or ap.landed:
            return
        if new & ALT_MAX:
            self._notify("fence_px4", f"Geofence exceeded max vertical distance by {alt_m - s['fence_alt_max_m']:.1f} m")
        if new & CIRCLE:
            self._notify("fence_px4", f"Geofence exceeded max horizontal distance by {home_m - s['fence_radius_m']:.1f} m")
        if new & POLYGON:
            self._notify("fence_px4", "Geofence violation")
        action = _PX4_FENCE.get(int(s["fence_action"]), "none")
        if action not in ("none", "warn"):
            self._act_px4(action, dyn, t_s, "fence")

    # ---- actions -------------------------------------------------------------------------------
    def _act(self, action: str, dyn: DynState, t_s: float, land_pause_s: float = 0.0) -> None:
        """Take a failsafe action now (counted)."""
        self._counters.failsafes += 1
        self.autopilot.enter_failsafe(action, dyn, t_s, land_pause_s)

    def _act_px4(self, action: str, dyn: DynState, t_s: float, cause: str) -> None:
        """PX4: a Return or Land holds COM_FAIL_ACT_T first (failsafe/framework.cpp notifyUser:
        "Failsafe activated, entering Hold for N seconds", then "Failsafe activated" as the action
        starts; measured so on v1.14.3 SIH), else acts at once ("Failsafe activated")."""
        delay_s = self.autopilot.settings["failsafe_delay_s"]
        px4 = self.autopilot.px4
        assert px4 is not None  # the PX4 failsafes' own path
        px4.in_failsafe = True
        if action in ("rtl", "land") and delay_s > 0.0:
            # PX4's tab: sent as an event too
            self._notify("failsafe_px4", f"Failsafe activated, entering Hold for {round(delay_s)} seconds\t")
            self._act("hold", dyn, t_s)
            self._pending = (action, t_s + delay_s, cause)
        else:
            self._notify("failsafe_px4", "Failsafe activated\t")
            self._act(action, dyn, t_s)
            self._pending = None

    def _step_pending(self, t_s: float, dyn: DynState) -> None:
        ap = self.autopilot
        assert self._pending is not None
        action, at_s, _ = self._pending
        if not ap.armed or ap.landed or ap.mode != ap.personality.hold_mode:
            self._pending = None  # disarmed, down, or someone switched modes meanwhile
        elif t_s >= at_s:
            self._pending = None
            self._notify("failsafe_px4", "Failsafe activated\t")
            ap.enter_failsafe(action, dyn, t_s)
