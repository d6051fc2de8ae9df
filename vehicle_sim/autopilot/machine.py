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

PX4 v1.14 commander/navigator behaviour it imitates: a disarm returns to the last mode the user
asked for that allows arming (UserModeIntention: OFFBOARD after an offboard sortie, never LAND or
RTL); an arm in OFFBOARD without an offboard signal is refused ("No offboard signal"); a takeoff
is raised to MIS_TAKEOFF_ALT and ends within NAV_MC_ALT_RAD of its target, after which commander
switches to AUTO.LOITER on its next cycle (`COMMANDER_CYCLE_S`), undoing a mode requested in
between; NAV_LAND lands at the current position whatever its lat/lon ("Landing at current
position") and touches down `land_drift_m` from there (SIH ~1 m). Measured on v1.14.3 SIH and
imitated here: it boots in AUTO.LOITER (UserModeIntention's initial mode); a takeoff spools up and
ramps (COM_SPOOLUP_TIME, MPC_TKO_RAMP_T) on the ground, "Takeoff detected" `PX4_TAKEOFF_DETECTED_S`
after the command (landed no more), lifts off `Personality.takeoff_spool_s` after it and climbs at
MPC_TKO_SPEED; offboard lost for COM_OF_LOSS_T falls back to POSCTL (COM_OBL_RC_ACT 0) while the
user's mode stays OFFBOARD, and is back in OFFBOARD as soon as setpoints stream again; commander's
texts end in a tab (sent as events too): "Armed by external command", "Takeoff detected",
"Landing detected", "Disarmed by landing", "Failsafe activated" (CRITICAL), "Using minimum
takeoff altitude" (CRITICAL).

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


COMMANDER_CYCLE_S = 0.01
"""PX4: commander acts on the navigator's finished takeoff on its next cycle (Commander.hpp
COMMANDER_MONITORING_INTERVAL 10 ms; here at the next physics step)."""
_GOLDEN_RAD = math.pi * (3.0 - math.sqrt(5.0))

PX4_TAKEOFF_DETECTED_S = 1.65
"""PX4 v1.14.3 SIH: "Takeoff detected" 1.42-1.69 s after a takeoff's ack (6 takeoffs measured)."""
PX4_TAKEOFF_SPEED_M_S = 1.5
"""MPC_TKO_SPEED (v1.14 default)."""
PX4_TAB = "\t"
"""PX4 ends a STATUSTEXT it also sends as an event with a tab (QGC then shows the event instead)."""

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
        self._user_mode = self.mode                 # PX4: the mode a disarm returns to
        self._offboard_fallback = False             # PX4: in POSCTL because offboard was lost
        self._takeoff_detect_s: float | None = None  # PX4: when its land detector says "Takeoff detected"
        self._loiter_due_s: float | None = None     # PX4: takeoff done, commander's switch pending
        self._takeoff_target_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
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
            if self.mode == _OFFBOARD and not self.offboard_available(now_s):
                # modeCheck.cpp: an arming-check failure reported as an EVENT only (no STATUSTEXT)
                self.notify("rejected_event", "check_modes_offboard_signal: No offboard signal")
                return TEMPORARILY_REJECTED
            self.armed = True
            self.motors_failed = False
            self._armed_ground_since_s = now_s if self.landed else None
            self._dirty = True
            if self.personality is ARDUCOPTER:
                self.notify("armed", "Arming motors")  # AP_Arming::arm's text
            else:
                self.notify("info", "Armed by external command" + PX4_TAB)
            if self.mode == _AUTO and self.personality is PX4:
                self._start_mission()  # PX4 armed in AUTO.MISSION: the mission (its takeoff) begins
            return ACCEPTED
        if not self.armed:
            return ACCEPTED
        if not self.landed and not force:
            self.notify("rejected", "Disarm: vehicle in flight")
            return self.personality.refuse_result
        self.disarm()
        if self.personality is PX4:
            self.notify("info", "Disarmed by external command" + PX4_TAB)
        return ACCEPTED

    def disarm(self, kind: str = "disarming") -> None:
        """Disarm; ArduCopter says "Disarming motors" whatever the reason (an event of ``kind``)."""
        if self.armed and self.personality is ARDUCOPTER:
            self.notify(kind, "Disarming motors")
        if self.personality is PX4:
            if self.mode == _AUTO:
                self.mission.stop()
            self.mode = self._user_mode
            self._loiter_due_s = None
            self._offboard_fallback = False
            self._takeoff_detect_s = None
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
        items = self.mission.items
        if self.personality is PX4:
            if not items:
                self.notify("rejected", "Switching to Mission is currently not available")
                return TEMPORARILY_REJECTED
            return None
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
                self._start_mission()
        return result

    def _note_user_mode(self, mode: FlightMode) -> None:
        """PX4: a mode the user asked for is where a disarm returns, unless it prevents arming."""
        if mode not in (FlightMode.LAND, FlightMode.RTL):
            self._user_mode = mode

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
        px4 = self.personality is PX4
        if not (alt_m > 0.0 and math.isfinite(alt_m)) and not (px4 and math.isnan(alt_m)):
            return DENIED
        if px4:
            self.mode = FlightMode.TAKEOFF
            self._note_user_mode(FlightMode.TAKEOFF)
            self._offboard_fallback = False
            if self._takeoff_go_s is None:
                self._takeoff_detect_s = now_s + PX4_TAKEOFF_DETECTED_S
            floor_m = self.settings["takeoff_alt_m"]
            # navigator takeoff.cpp: a target below the floor is raised and complained about; no
            # target at all is the floor, said as information
            if math.isnan(alt_m):
                self.notify("info", f"Using minimum takeoff altitude: {floor_m:.2f} m" + PX4_TAB)
            elif alt_m < floor_m - 0.1:
                self.notify("critical", f"Using minimum takeoff altitude: {floor_m:.2f} m" + PX4_TAB)
            alt_m = floor_m if math.isnan(alt_m) else max(alt_m, floor_m)
        self.auto_armed = True
        self.nav_climb(alt_m, dyn)
        spool_s = self.personality.takeoff_spool_s
        if self._takeoff_go_s is None:  # a copy accepted while spooling up goes on with the throttle it has
            self._takeoff_go_s = now_s + spool_s if spool_s > 0.0 else None
        self._setpoint = None
        return ACCEPTED

    def set_setting(self, key: str, value: float) -> None:
        """Change a setting (from PARAM_SET or a command); it takes effect at the next tick."""
        self.settings[key] = value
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
        else:
            self._enter(FlightMode.LOITER, dyn)
            self._hold_ned_m = pos_ned_m
        self._dirty = True
        return ACCEPTED

    def offboard_available(self, now_s: float) -> bool:
        """PX4: the setpoint signal is present, i.e. the last setpoint is younger than one period of
        the minimum stream rate (2 Hz: 0.5 s), as PX4's commander checks offboard_control_mode."""
        return now_s - self._last_sp_s <= 1.0 / self.offboard_min_rate_hz

    def handle_setpoint(self, sp: Setpoint) -> bool:
        """SET_POSITION_TARGET_*: returns whether it was taken (flown now or counted for OFFBOARD)."""
        if self.personality is PX4:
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
        self._user_mode = self.mode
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
        self._offboard_fallback = False
        self._takeoff_detect_s = None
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
            self._start_mission()  # ArduCopter runs its mission at once; PX4 once armed

    def _start_mission(self) -> None:
        self.mission.start()
        if self.personality is PX4 and self.mission.running:
            self.notify("info", "Executing Mission")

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
        self.mode = self._user_mode = FlightMode.LOITER
        self._phase = _NONE
        self._dirty = True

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
        if self._takeoff_detect_s is not None and now_s >= self._takeoff_detect_s:
            self._takeoff_detect_s = None  # PX4's land detector: no longer landed while it ramps up
            if self.landed and self._phase == _TAKEOFF:
                self.landed = False
                self._armed_ground_since_s = None
                self._dirty = True
                self.notify("info", "Takeoff detected" + PX4_TAB)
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
                    elif self.personality is PX4:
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
            landing = self.personality is PX4 and self._has_flown
            delay = s["disarm_land_s"] if landing else s["disarm_delay_s"]
            if delay > 0.0 and now_s - t0 >= delay:
                if self.personality is ARDUCOPTER:
                    self.disarm("disarmed")
                else:  # commander's arm_disarm_reason_str
                    self.disarm()
                    self.notify("disarmed", "Disarmed by " + ("landing" if landing else "auto preflight disarming")
                                + PX4_TAB)

        if self.mode == _OFFBOARD and self.armed and now_s - self._last_sp_s > s["offboard_loss_s"]:
            # failsafe.cpp checkModeFallback: COM_OBL_RC_ACT 0 -> Position mode; the user's mode stays OFFBOARD
            self._enter(FlightMode.POSCTL, dyn)
            self._offboard_fallback = True
            self.notify("failsafe_px4", "Failsafe activated" + PX4_TAB)
        elif self._offboard_fallback and self.offboard_available(now_s):
            self._offboard_fallback = False  # the fallback is not latched: OFFBOARD again
            self.mode = _OFFBOARD
            self._phase = _NONE
            self._dirty = True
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
        if self._loiter_due_s is not None and now_s >= self._loiter_due_s:
            self._loiter_due_s = None   # commander: takeoff finished -> AUTO.LOITER, whatever was asked
            self.mode = self._user_mode = FlightMode.LOITER
            self._phase = _NONE
            self._hold_ned_m = self._takeoff_target_ned_m
            self._dirty = True
        if self._phase == _TAKEOFF and -p[2] >= self._target_alt_m - s["alt_acceptance_m"]:
            self._phase = _NONE
            if self.mode == FlightMode.TAKEOFF:
                self._loiter_due_s = now_s + COMMANDER_CYCLE_S
                self._takeoff_target_ned_m = self._hold_ned_m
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
        if self._phase == _TAKEOFF and self.personality is PX4:  # the climb at MPC_TKO_SPEED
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
