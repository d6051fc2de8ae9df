"""The mode/arm state machine of one vehicle's autopilot (ArduCopter or PX4 personality).

`Autopilot` takes requests (arm, mode, takeoff, reposition, setpoints) and answers each with a
MAV_RESULT code; once per physics step `update(now_s, dyn)` runs land detection, auto-disarm
(ArduCopter DISARM_DELAY after an arm or a landing without takeoff; PX4 COM_DISARM_PRFLT before a
takeoff, COM_DISARM_LAND after a landing), the offboard-loss and guided-timeout fallbacks and the
takeoff/RTL/land phases, and gives the `physics.dynamics.Command` to fly. Its settings (`settings`,
the parameters the personality exposes: VehicleParams values, then the personality's firmware
defaults, then `VehicleParams.firmware_params`) are read by the failsafes (`failsafe.Failsafes`),
which act through `enter_failsafe`. It never reads a clock and never touches bytes; events it
reports (refusals, landing, auto-disarm) go to the `notify(kind, text)` it is handed.

PX4 v1.14's commander/navigator behaviour (the user's mode intention, OFFBOARD's arming check and
its loss fallback, the takeoff raised to MIS_TAKEOFF_ALT that ends in AUTO.LOITER, commander's
texts) is `px4_commander.Px4Commander`'s, `px4` here (None for ArduCopter); NAV_LAND lands at the
current position whatever its lat/lon ("Landing at current position") and touches down
`land_drift_m` from there (SIH ~1 m); a takeoff spools up on the ground for
`Personality.takeoff_spool_s` first.

AUTO (ArduCopter AUTO, PX4 AUTO.MISSION) flies the uploaded mission (`mission`, a
`mission_flight.MissionFlight`) through the navigation primitives (`nav_climb`, `nav_to`,
`nav_land`, `nav_return`, `nav_hold`) that RTL and LAND use too; RTL returns to `home_ned_m`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim.autopilot.mission_flight import MissionFlight
from vehicle_sim.autopilot.personality import (
    ACCEPTED,
    ARDUCOPTER,
    DENIED,
    F_ARMED,
    FAILED,
    PX4,
    TEMPORARILY_REJECTED,
    FlightMode,
    personality_for,
)
from vehicle_sim.autopilot.px4_commander import PX4_TAB, PX4_TAKEOFF_SPEED_M_S, Px4Commander
from vehicle_sim.params import VehicleParams
from vehicle_sim.physics.dynamics import Command, CommandKind, DynState

__all__ = ["Autopilot", "Setpoint"]


@dataclass(frozen=True, slots=True)
class Setpoint:
    """An external setpoint in local NED (already converted from its MAVLink frame)."""

    pos_ned_m: tuple[float, float, float] | None
    vel_ned_m_s: tuple[float, float, float] | None
    yaw_rad: float | None
    yaw_rate_rad_s: float | None
    t_s: float


class _Phase(IntEnum):
    NONE = 0
    TAKEOFF = 1
    RTL_CLIMB = 2
    RTL_RETURN = 3
    DESCEND = 4
    LAND_PAUSE = 5  # ArduCopter: a failsafe's LAND holds 4 s before it descends


_GOLDEN_RAD = math.pi * (3.0 - math.sqrt(5.0))

LAND_PAUSE_S = 4.0
"""ArduCopter `set_mode_land_with_pause`: a failsafe's LAND waits this long before descending."""


# Enum members as module constants: attribute access on an Enum class costs ~0.1 us, and the hot
# paths below (run every physics step / setpoint) compare against them several times.
_GUIDED, _RTL, _LAND, _OFFBOARD = FlightMode.GUIDED, FlightMode.RTL, FlightMode.LAND, FlightMode.OFFBOARD
_AUTO = FlightMode.AUTO
_NONE, _TAKEOFF, _RTL_CLIMB, _RTL_RETURN, _DESCEND = (_Phase.NONE, _Phase.TAKEOFF, _Phase.RTL_CLIMB,
                                                      _Phase.RTL_RETURN, _Phase.DESCEND)
_LAND_PAUSE = _Phase.LAND_PAUSE
_MOTORS_OFF, _VELOCITY, _POSITION = CommandKind.MOTORS_OFF, CommandKind.VELOCITY, CommandKind.POSITION


class Autopilot:
    """Mode/arm state machine. All times are vehicle time (s); positions local NED of home."""

    def __init__(self, params: VehicleParams, notify: Callable[[str, str], None]) -> None:
        self.personality = personality_for(params.personality)
        self.notify = notify  # (kind, text) -> None, for events the vehicle turns into STATUSTEXT
        p = params
        dyn = p.dynamics
        self.settings: dict[str, float] = {
            "system_id": float(p.system_id), "gcs_system_id": float(p.gcs_system_id),
            "speed_xy_m_s": dyn.max_speed_xy_m_s, "speed_up_m_s": dyn.max_speed_up_m_s,
            "speed_down_m_s": dyn.max_speed_down_m_s, "land_speed_m_s": p.land_speed_m_s,
            "rtl_alt_m": p.rtl_alt_m, "takeoff_alt_m": p.takeoff_alt_m,
            "guided_timeout_s": p.guided_timeout_s, "offboard_loss_s": p.offboard_loss_s,
            "disarm_delay_s": p.disarm_delay_s, "disarm_land_s": 2.0, "alt_acceptance_m": 0.1,
            "land_drift_m": 0.0, "prearm_wait_s": p.prearm_wait_s,
            "capacity_mah": p.battery.capacity_ah * 1000.0, "cells": float(p.battery.cells),
            "low_voltage_v": p.low_voltage_v, "critical_voltage_v": p.critical_voltage_v,
            "low_remaining_frac": p.low_remaining_frac,
            "critical_remaining_frac": p.critical_remaining_frac,
            "low_battery_timer_s": p.low_battery_timer_s,
            "low_battery_action": float(self.personality.failsafe_map[
                {"none": 0, "land": 1, "rtl": 2}[p.low_battery_action]]),
        }
        self.settings.update(self.personality.defaults)
        for name, raw in (p.firmware_params or {}).items():
            spec = self.personality.spec(name)
            if spec is None or not math.isfinite(float(raw)):
                raise ValueError(f"firmware_params: {name!r} is not a finite {self.personality.name} parameter")
            self.settings[spec.key] = float(round(raw)) / spec.scale if spec.integer else float(raw) / spec.scale
        self.fixed_settings: set[str] = set()
        """Settings this firmware keeps whatever it is sent (as a read-only parameter, or firmware that
        ignores the set): a fault for read-back checks; PARAM_SET answers with the value kept."""
        self.offboard_min_rate_hz = p.offboard_min_rate_hz
        self._tau = dyn.time_constant_s
        self.land_detect_s = self.personality.land_detect_s if p.land_detect_s is None else p.land_detect_s
        self._takeoff_go_s: float | None = None     # an accepted takeoff leaves the ground then (takeoff_spool_s)
        self.armed = False
        self.mode = self.personality.default_mode
        self.landed = True               # land complete (debounced on_ground)
        self._ground_since_s: float | None = 0.0
        self._armed_ground_since_s: float | None = None
        self._phase = _Phase.NONE
        self._hold_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._target_alt_m = 0.0
        self._land_resume_s = 0.0
        self._setpoint: Setpoint | None = None
        self._last_sp_s = -math.inf
        self._command = Command()
        self._dirty = True
        self.motors_failed = False
        self._has_flown = False
        self.px4 = Px4Commander(self.mode) if self.personality is PX4 else None
        self._landings = 0
        self._system_id = p.system_id
        self.mission = MissionFlight(self.personality, p.home_lat_deg, p.home_lon_deg, p.home_alt_m)
        self.auto_armed = False  # ArduCopter: a takeoff may start in AUTO (set by MISSION_START, a takeoff)
        self.home_ned_m: tuple[float, float] = (0.0, 0.0)  # where RTL returns (DO_SET_HOME moves it)

    # ---- queries -------------------------------------------------------------------------
    def setting(self, key: str) -> float:
        return self.settings[key]

    def mode_name(self) -> str:
        return self.personality.mode_names[self.mode]

    def custom_mode(self) -> int:
        return self.personality.custom_mode(self.mode)

    def base_mode(self) -> int:
        b = self.personality.base_flags[self.mode]
        return b | F_ARMED if self.armed else b

    def is_landing(self) -> bool:
        """In LAND, or in the final descent of RTL or of AUTO's land or RTL (Mode::is_landing)."""
        return self.mode == FlightMode.LAND or self._phase == _DESCEND

    def landed_state(self, dyn: DynState) -> int:
        if self.landed:
            return int(mavlink.MAV_LANDED_STATE_ON_GROUND)
        if self._phase == _Phase.TAKEOFF:
            return int(mavlink.MAV_LANDED_STATE_TAKEOFF)
        if self.mode == FlightMode.LAND or self._phase == _Phase.DESCEND:
            return int(mavlink.MAV_LANDED_STATE_LANDING)
        return int(mavlink.MAV_LANDED_STATE_IN_AIR)

    # ---- requests (each returns a MAV_RESULT) --------------------------------------------
    def request_arm(self, arm: bool, force: bool, now_s: float, dyn: DynState,
                    prearm_failure: str | None = None) -> int:
        """Arm or disarm; `prearm_failure` is the text of a failed pre-arm check (the failsafes'
        `prearm_failure`), which refuses an arm unless forced."""
        if arm:
            if self.armed:
                return ACCEPTED
            if prearm_failure is not None and not force:
                self.notify("rejected", prearm_failure)
                return self.personality.refuse_result
            if self.personality is ARDUCOPTER and (
                    self.mode in (FlightMode.RTL, FlightMode.LAND)
                    or (self.mode == _AUTO and not int(self.settings["auto_options"]) & 1)):
                self.notify("rejected", "Arm: Mode not armable")  # AUTO: AUTO_OPTIONS bit 0
                return FAILED
            px4 = self.px4
            refused = None if px4 is None else px4.arm_refused(self, now_s)
            if refused is not None:
                return refused
            self.armed = True
            self.motors_failed = False
            self._armed_ground_since_s = now_s if self.landed else None
            self._dirty = True
            if px4 is None:
                self.notify("armed", "Arming motors")  # AP_Arming::arm's text
            else:
                px4.armed(self, dyn)
            return ACCEPTED
        if not self.armed:
            return ACCEPTED
        if not self.landed and not force:
            self.notify("rejected", "Disarm: vehicle in flight")
            return self.personality.refuse_result
        self.disarm()
        if self.px4 is not None:
            self.notify("info", "Disarmed by external command" + PX4_TAB)
        return ACCEPTED

    def disarm(self, kind: str = "disarming") -> None:
        """Disarm; ArduCopter says "Disarming motors" whatever the reason (an event of ``kind``)."""
        if self.armed and self.personality is ARDUCOPTER:
            self.notify(kind, "Disarming motors")
        if self.px4 is not None:
            self.px4.disarmed(self)
        else:
            self.mission.reset()  # AP_Arming_Copter::disarm resets the mission to its first item
        self.auto_armed = False
        self.armed = False
        self._has_flown = False
        self._phase = _Phase.NONE
        self._armed_ground_since_s = None
        self._dirty = True

    def request_mode(self, mode: FlightMode, now_s: float, dyn: DynState) -> int:
        if mode not in self.personality.modes:
            return DENIED
        if mode == self.mode:
            return ACCEPTED
        if mode == FlightMode.OFFBOARD and not self.offboard_available(now_s):
            self.notify("rejected", "Switching to Offboard is currently not available")
            return TEMPORARILY_REJECTED
        if mode == FlightMode.TAKEOFF:
            return self.request_takeoff(self.settings["takeoff_alt_m"], now_s, dyn)
        if mode == _AUTO:
            refused = self._auto_refused()
            if refused is not None:
                return refused
        self._enter(mode, dyn)
        self._note_user_mode(mode)
        return ACCEPTED

    def _auto_refused(self) -> int | None:
        """Why AUTO / AUTO.MISSION cannot be entered now (a MAV_RESULT), None if it can: no mission;
        ArduCopter armed on the ground with a mission that does not start with a takeoff."""
        if self.px4 is not None:
            return self.px4.auto_refused(self)
        items = self.mission.items
        if items and self.armed and self.landed and not self.mission.starts_with_takeoff():
            self.notify("rejected", "Auto: Missing Takeoff Cmd")
        elif items:
            return None
        self.notify("mission", "Mode change to AUTO failed: init failed")
        return FAILED

    def start_mission(self, now_s: float, dyn: DynState) -> int:
        """ArduCopter MAV_CMD_MISSION_START: AUTO, "auto armed" (so a landed vehicle takes off)."""
        result = self.request_mode(_AUTO, now_s, dyn)
        if result == ACCEPTED:
            self.auto_armed = self.armed
            if not self.mission.running:
                self.begin_mission()
        return result

    def _note_user_mode(self, mode: FlightMode) -> None:
        if self.px4 is not None:
            self.px4.in_failsafe = False  # the user's mode takes over
            self.px4.note_user_mode(mode)

    def request_takeoff(self, alt_m: float, now_s: float, dyn: DynState) -> int:
        """NAV_TAKEOFF to alt_m above home (ArduCopter: in GUIDED; PX4: enters AUTO.TAKEOFF, NaN:
        MIS_TAKEOFF_ALT)."""
        if not self.armed:
            self.notify("rejected", "Takeoff: vehicle not armed")
            return FAILED if self.personality is ARDUCOPTER else DENIED
        if not self.landed:
            return FAILED if self.personality is ARDUCOPTER else ACCEPTED
        if self.personality is ARDUCOPTER and self.mode not in (FlightMode.GUIDED, FlightMode.LOITER):
            return FAILED
        px4 = self.px4
        if not (alt_m > 0.0 and math.isfinite(alt_m)) and not (px4 is not None and math.isnan(alt_m)):
            return DENIED
        if px4 is not None:
            alt_m = px4.takeoff(self, alt_m, now_s)
        self.auto_armed = True
        self.nav_climb(alt_m, dyn)
        spool_s = self.personality.takeoff_spool_s
        if self._takeoff_go_s is None:  # a copy accepted while spooling up goes on with the throttle it has
            self._takeoff_go_s = now_s + spool_s if spool_s > 0.0 else None
        self._setpoint = None
        return ACCEPTED

    def set_setting(self, key: str, value: float) -> None:
        """Change a setting (from PARAM_SET or a command); it takes effect at the next tick. One
        of `fixed_settings` is left as it is."""
        if key in self.fixed_settings:
            return
        self.settings[key] = float(value)  # a float either way (compiled code would make an int one)
        self._dirty = True

    def request_reposition(self, pos_ned_m: tuple[float, float, float], dyn: DynState) -> int:
        """MAV_CMD_DO_REPOSITION: ArduCopter flies there in GUIDED; PX4 holds there (AUTO.LOITER)."""
        if not self.armed or self.landed:
            return self.personality.refuse_result
        if self.personality is ARDUCOPTER:
            if self.mode != FlightMode.GUIDED:
                return FAILED
            self._phase = _Phase.NONE
            self._setpoint = Setpoint(pos_ned_m, None, None, None, self._last_sp_s)
        elif self.px4 is not None:
            self.px4.reposition(self, pos_ned_m, dyn)
        self._dirty = True
        return ACCEPTED

    def offboard_available(self, now_s: float) -> bool:
        """PX4: the setpoint signal is present, i.e. the last setpoint is younger than one period of
        the minimum stream rate (2 Hz: 0.5 s), as PX4's commander checks offboard_control_mode."""
        return now_s - self._last_sp_s <= 1.0 / self.offboard_min_rate_hz

    def handle_setpoint(self, sp: Setpoint) -> bool:
        """SET_POSITION_TARGET_*: returns whether it was taken (flown now or counted for OFFBOARD)."""
        if self.px4 is not None:
            self._last_sp_s = sp.t_s
            self._setpoint = sp
            if self.mode == _OFFBOARD:
                self._dirty = True
            return True
        if self.mode != _GUIDED or not self.armed or self.landed or self._phase == _TAKEOFF:
            return False
        self._setpoint = sp
        self._last_sp_s = sp.t_s
        self._dirty = True
        return True

    def enter_failsafe(self, action: str, dyn: DynState, now_s: float, land_pause_s: float = 0.0) -> None:
        """A failsafe's action: 'land', 'rtl', 'hold' (ArduCopter BRAKE, PX4 AUTO.LOITER), 'disarm'
        or 'terminate' (motors off: it falls); 'none' does nothing. A mode already held is kept.
        `land_pause_s`: a LAND entered now holds that long before it descends (ArduCopter's failsafe
        LAND, `LAND_PAUSE_S`)."""
        if action == "land" and self.mode != FlightMode.LAND:
            self._enter(FlightMode.LAND, dyn)
            if land_pause_s > 0.0 and not self.landed:
                p = dyn.pos_ned_m
                self._phase = _LAND_PAUSE
                self._hold_ned_m = (p[0], p[1], p[2])
                self._land_resume_s = now_s + land_pause_s
        elif action == "rtl" and self.mode != FlightMode.RTL:
            self._enter(FlightMode.RTL, dyn)
        elif action == "hold" and self.mode != self.personality.hold_mode:
            self._enter(self.personality.hold_mode, dyn)
        elif action in ("disarm", "terminate") and self.armed:
            self.disarm()

    def rtl_alt_m(self, alt_m: float) -> float:
        """The altitude an RTL from alt_m (above home) returns at: RTL_ALT / RTL_RETURN_ALT, or alt_m
        if higher; ArduCopter caps it at FENCE_ALT_MAX - FENCE_MARGIN while an altitude fence is
        enabled, never below alt_m (ModeRTL::compute_return_target)."""
        s = self.settings
        target = max(alt_m, s["rtl_alt_m"])
        if (self.personality is ARDUCOPTER and s["fence_enable"] >= 0.5 and int(s["fence_type"]) & 1):
            target = max(min(target, s["fence_alt_max_m"] - s["fence_margin_m"]), alt_m)
        return target

    def fail_motors(self) -> None:
        """Depleted pack: motors stop and the vehicle falls. PX4 disarms at once; ArduCopter stays
        armed until its crash check disarms it on the ground ("Crash: Disarming", ``crash``)."""
        self.motors_failed = True
        if self.personality is ARDUCOPTER and self.armed and not self.landed:
            self._dirty = True
        else:
            self.disarm()

    def crash(self) -> None:
        """Hit the ground without power. Armed ArduCopter (its motors failed on a depleted pack):
        its crash check (crash_check.cpp) reports "Crash: Disarming" at MAV_SEVERITY_EMERGENCY and
        disarms; a vehicle already disarmed (PX4 at depletion, or disarmed in the air) has no crash
        check running: the simulator's own report."""
        if self.personality is ARDUCOPTER and self.armed:
            self.notify("crash", "Crash: Disarming")
            self.disarm()
        else:
            self.notify("crash", "Crashed: hit the ground without power")

    def reboot(self) -> None:
        self.mission.stop()  # the mission's progress is RAM; the plan is stored
        self.mode = self.personality.default_mode if self.landed else self.personality.hold_mode
        if self.px4 is not None:
            self.px4.user_mode = self.mode
        self._setpoint = None
        self._last_sp_s = -math.inf
        if self.landed:
            self.disarm()
        self._dirty = True

    # ---- internals -----------------------------------------------------------------------
    def _enter(self, mode: FlightMode, dyn: DynState) -> None:
        if self.mode == _AUTO and mode != _AUTO:
            self.mission.stop()
        self.mode = mode
        if self.px4 is not None:
            self.px4.clear_transients()
        self._phase = _Phase.NONE
        self._dirty = True
        p = dyn.pos_ned_m
        if mode == FlightMode.RTL:
            self.nav_return(dyn)
        elif mode == FlightMode.LAND:
            self._phase = _Phase.DESCEND
            self._hold_ned_m = self._land_point((p[0], p[1]))
        else:
            self._hold_at_stopping_point(dyn)
        if mode == FlightMode.GUIDED:
            self._setpoint = None
        if mode == _AUTO and (self.personality is ARDUCOPTER or self.armed):
            self.begin_mission()  # ArduCopter runs its mission at once; PX4 once armed

    def begin_mission(self) -> None:
        """The uploaded mission starts from its current item (PX4 says so)."""
        self.mission.start()
        if self.px4 is not None and self.mission.running:
            self.notify("info", "Executing Mission")

    # ---- primitives the firmware's own logic (px4_commander) acts through ----------------------
    def enter_mode(self, mode: FlightMode, dyn: DynState) -> None:
        """Switch to mode as the autopilot itself does (no checks, not the user's choice)."""
        self._enter(mode, dyn)

    def spooling_up(self) -> bool:
        """An accepted takeoff is still spooling up on the ground."""
        return self._takeoff_go_s is not None

    def nav_climbing(self) -> bool:
        """A takeoff climb (or its spool-up) is under way."""
        return self._phase == _TAKEOFF

    def mark_airborne(self) -> None:
        """The land detector says in the air (PX4's "Takeoff detected" while still ramping up)."""
        self.landed = False
        self._armed_ground_since_s = None
        self._dirty = True

    def nav_release(self) -> None:
        """End any navigation phase: the mode's own control (setpoints, hold) flies."""
        self._phase = _NONE
        self._dirty = True

    # ---- navigation primitives (RTL and the mission fly through these) ------------------------
    def nav_busy(self) -> bool:
        """A takeoff climb, a return or a descent is under way."""
        return self._phase != _NONE

    def nav_climb(self, alt_m: float, dyn: DynState) -> None:
        """Climb at the current position to alt_m above home (done within `alt_acceptance_m`)."""
        self._phase = _TAKEOFF
        self._target_alt_m = alt_m
        self._hold_ned_m = (dyn.pos_ned_m[0], dyn.pos_ned_m[1], -alt_m)
        self._dirty = True

    def nav_to(self, pos_ned_m: tuple[float, float, float]) -> None:
        """Fly to pos_ned_m and hold there."""
        self._phase = _NONE
        self._hold_ned_m = pos_ned_m
        self._dirty = True

    def nav_land(self, dyn: DynState, aim_ned_m: tuple[float, float] | None = None) -> None:
        """Descend onto aim_ned_m (None: where the vehicle is), touching down `land_drift_m` off."""
        p = dyn.pos_ned_m
        self._phase = _DESCEND
        self._hold_ned_m = self._land_point((p[0], p[1]) if aim_ned_m is None else aim_ned_m)
        self._dirty = True

    def nav_return(self, dyn: DynState) -> None:
        """RTL: climb to the return altitude, fly to home (`home_ned_m`), descend there."""
        p = dyn.pos_ned_m
        self._dirty = True
        if self.landed:
            self._phase = _DESCEND          # already down: nothing to fly
            self._hold_ned_m = (p[0], p[1], 0.0)
            return
        self._phase = _RTL_CLIMB
        self._target_alt_m = self.rtl_alt_m(-p[2])
        self._hold_ned_m = (p[0], p[1], -self._target_alt_m)

    def nav_hold(self, dyn: DynState) -> None:
        """Hold at the stopping point (ArduCopter's AUTO at the end of its mission)."""
        self._phase = _NONE
        self._hold_at_stopping_point(dyn)
        self._dirty = True

    def mission_disarm(self) -> None:
        """ArduCopter: the mission's landing (or its end on the ground) disarms."""
        self.disarm()
        self.notify("landed", "Disarming motors")

    def mission_end_loiter(self, dyn: DynState) -> None:
        """PX4: the mission finished in the air; commander switches to AUTO.LOITER at the last target."""
        if self.px4 is not None:
            self.px4.mission_end_loiter(self)

    def mission_rtl(self, dyn: DynState) -> None:
        """PX4: a mission's NAV_RETURN_TO_LAUNCH, carried out by commander as AUTO.RTL."""
        self._enter(FlightMode.RTL, dyn)

    def _land_point(self, aim_ned_m: tuple[float, float]) -> tuple[float, float, float]:
        """Where a landing aimed at aim_ned_m touches down: `land_drift_m` off, its direction turning
        by the golden angle each landing (deterministic)."""
        drift = self.settings["land_drift_m"]
        if drift <= 0.0:
            return aim_ned_m[0], aim_ned_m[1], 0.0
        self._landings += 1
        a = _GOLDEN_RAD * (self._landings + self._system_id)
        return aim_ned_m[0] + drift * math.cos(a), aim_ned_m[1] + drift * math.sin(a), 0.0

    def _hold_at_stopping_point(self, dyn: DynState) -> None:
        tau = self._tau
        p, v = dyn.pos_ned_m, dyn.vel_ned_m_s
        self._hold_ned_m = (p[0] + v[0] * tau, p[1] + v[1] * tau, min(0.0, p[2] + v[2] * tau))

    def update(self, now_s: float, dyn: DynState) -> Command:
        """One physics tick: land detection, auto-disarm, timeouts and phases; the command to fly."""
        s = self.settings
        spooling = self._takeoff_go_s is not None and self._phase == _TAKEOFF  # still on the ground
        px4 = self.px4
        if px4 is not None and px4.takeoff_detect_s is not None and now_s >= px4.takeoff_detect_s:
            px4.takeoff_detected(self, dyn)  # PX4's land detector: no longer landed while it ramps up
        if px4 is not None and px4.home_check and self.landed and not self.armed:
            px4.check_home(self, dyn)
        if spooling and not self.landed:
            self._ground_since_s = None  # on the ground by its own choice: not a landing
        if dyn.on_ground:
            if self._ground_since_s is None:
                self._ground_since_s = now_s
            if not self.landed and not spooling and now_s - self._ground_since_s >= self.land_detect_s:
                self.landed = True
                self._dirty = True
                if self.armed:
                    self._armed_ground_since_s = now_s
                    if self.mode in (_LAND, _RTL) and self.personality is ARDUCOPTER:
                        self.disarm("landed")
                    elif px4 is not None:
                        self.notify("info", "Landing detected" + PX4_TAB)
        else:
            self._ground_since_s = None
            if self.armed:
                self._has_flown = True
            if self.landed:
                self.landed = False
                self._armed_ground_since_s = None
                self._dirty = True

        if self.armed and self.landed and self._phase != _TAKEOFF:
            t0 = self._armed_ground_since_s
            if t0 is None:
                self._armed_ground_since_s = t0 = now_s
            # PX4: COM_DISARM_LAND after a landing, COM_DISARM_PRFLT if it never took off;
            # ArduCopter: DISARM_DELAY either way (LAND/RTL disarm at touchdown above).
            landing = px4 is not None and self._has_flown
            delay = s["disarm_land_s"] if landing else s["disarm_delay_s"]
            if delay > 0.0 and now_s - t0 >= delay:
                if px4 is None:
                    self.disarm("disarmed")
                else:
                    self.disarm()
                    self.notify("disarmed", px4.disarm_text(landing))

        if px4 is not None:
            if self.mode == _OFFBOARD and self.armed and now_s - self._last_sp_s > s["offboard_loss_s"]:
                px4.offboard_lost(self, dyn)
            elif px4.offboard_fallback and self.offboard_available(now_s):
                px4.offboard_back(self)
        if (self.mode == _GUIDED and self._setpoint is not None
                and self._setpoint.vel_ned_m_s is not None
                and now_s - self._last_sp_s > s["guided_timeout_s"]):
            sp = self._setpoint
            if sp.pos_ned_m is not None:
                self._setpoint = Setpoint(sp.pos_ned_m, None, sp.yaw_rad, None, sp.t_s)
            else:
                self._setpoint = None
                self._hold_at_stopping_point(dyn)
            self._dirty = True

        p = dyn.pos_ned_m
        if px4 is not None and px4.loiter_due_s is not None and now_s >= px4.loiter_due_s:
            px4.loiter_after_takeoff(self)
        if self._phase == _TAKEOFF and -p[2] >= self._target_alt_m - s["alt_acceptance_m"]:
            self._phase = _NONE
            if px4 is not None:
                px4.takeoff_done(self, now_s, self._hold_ned_m)
            self._dirty = True
        elif self._phase == _RTL_CLIMB and -p[2] >= self._target_alt_m - 0.1:
            self._phase = _RTL_RETURN
            home = self.home_ned_m
            self._hold_ned_m = (home[0], home[1], -self._target_alt_m)
            self._dirty = True
        elif self._phase == _RTL_RETURN and math.hypot(p[0] - self.home_ned_m[0], p[1] - self.home_ned_m[1]) < 0.2:
            self._phase = _DESCEND
            self._hold_ned_m = (self.home_ned_m[0], self.home_ned_m[1], 0.0)
            self._dirty = True
        elif self._phase == _LAND_PAUSE and now_s >= self._land_resume_s:
            self._phase = _DESCEND
            self._dirty = True
        if self._takeoff_go_s is not None and (self._phase != _TAKEOFF or now_s >= self._takeoff_go_s):
            self._takeoff_go_s = None   # spooled up (or the takeoff was left): the climb begins
            self._dirty = True
        if self.mode == _AUTO and self.mission.running:
            self.mission.step(self, now_s, dyn)
        if self._dirty:
            self._command = self._make_command()
            self._dirty = False
        return self._command

    def _make_command(self) -> Command:
        s = self.settings
        if not self.armed or self.motors_failed:
            return Command(_MOTORS_OFF)
        vxy, vup, vdn = s["speed_xy_m_s"], s["speed_up_m_s"], s["speed_down_m_s"]
        if self._phase == _LAND_PAUSE:
            return Command(_POSITION, pos_ned_m=self._hold_ned_m, speed_xy_m_s=vxy,
                           speed_up_m_s=vup, speed_down_m_s=vdn)
        if self._phase == _DESCEND or self.mode == _LAND:
            h = self._hold_ned_m
            return Command(_POSITION, (0.0, 0.0, s["land_speed_m_s"]), (h[0], h[1], 0.0),
                           speed_xy_m_s=vxy, speed_up_m_s=vup, speed_down_m_s=s["land_speed_m_s"])
        if self._phase == _TAKEOFF and self._takeoff_go_s is not None:  # spooling up: still on the ground
            h = self._hold_ned_m
            return Command(_POSITION, pos_ned_m=(h[0], h[1], 0.0), speed_xy_m_s=vxy, speed_up_m_s=vup,
                           speed_down_m_s=vdn)
        if self._phase == _TAKEOFF and self.px4 is not None:  # the climb at MPC_TKO_SPEED
            return Command(_POSITION, pos_ned_m=self._hold_ned_m, speed_xy_m_s=vxy,
                           speed_up_m_s=min(vup, PX4_TAKEOFF_SPEED_M_S), speed_down_m_s=vdn)
        if self._phase != _NONE:
            return Command(_POSITION, pos_ned_m=self._hold_ned_m, speed_xy_m_s=vxy,
                           speed_up_m_s=vup, speed_down_m_s=vdn)
        if self.landed and self.mode != _OFFBOARD:
            return Command(_VELOCITY, speed_xy_m_s=vxy)
        sp = self._setpoint
        if self.mode in (_GUIDED, _OFFBOARD) and sp is not None:
            yaw_rate = sp.yaw_rate_rad_s if sp.yaw_rate_rad_s is not None else 0.0
            if sp.pos_ned_m is not None:
                return Command(_POSITION, sp.vel_ned_m_s or (0.0, 0.0, 0.0), sp.pos_ned_m,
                               sp.yaw_rad, yaw_rate, vxy, vup, vdn)
            if sp.vel_ned_m_s is not None:
                return Command(_VELOCITY, sp.vel_ned_m_s, None, sp.yaw_rad, yaw_rate,
                               vxy, vup, vdn)
        if self.mode == _OFFBOARD and self.landed:
            return Command(_VELOCITY, speed_xy_m_s=vxy)
        return Command(_POSITION, pos_ned_m=self._hold_ned_m, speed_xy_m_s=vxy,
                       speed_up_m_s=vup, speed_down_m_s=vdn)
