"""PX4 v1.14 commander/navigator behaviour of the `machine.Autopilot` (its PX4 personality), apart
from the flight modes and navigation primitives both firmwares share.

`Px4Commander` holds what only PX4 keeps (the user's mode intention, the offboard-loss fallback,
the land detector's "Takeoff detected" time, the pending switch to AUTO.LOITER after a takeoff)
and acts on its `Autopilot` through the machine's primitives. What it imitates:

- a disarm returns to the last mode the user asked for that allows arming (UserModeIntention:
  OFFBOARD after an offboard sortie, never LAND or RTL); it boots in AUTO.LOITER;
- an arm in OFFBOARD without an offboard signal is refused ("No offboard signal", an EVENT only);
- a takeoff is raised to MIS_TAKEOFF_ALT (navigator takeoff.cpp, said CRITICAL when a lower target
  was given, INFO without one), ends within NAV_MC_ALT_RAD of its target, and commander switches to
  AUTO.LOITER on its next cycle (`COMMANDER_CYCLE_S`), undoing a mode requested in between;
- "Takeoff detected" `PX4_TAKEOFF_DETECTED_S` after the command while it spools up on the ground
  (the climb then at MPC_TKO_SPEED, `PX4_TAKEOFF_SPEED_M_S`);
- offboard lost for COM_OF_LOSS_T falls back to POSCTL (COM_OBL_RC_ACT 0) while the user's mode
  stays OFFBOARD, and is back in OFFBOARD as soon as setpoints stream again (not latched);
- DO_REPOSITION holds at the point in AUTO.LOITER; AUTO.MISSION needs a mission, starts once armed,
  ends in AUTO.LOITER; a mission's RTL is AUTO.RTL;
- home (HomePosition.cpp) is set where it arms and again at "Takeoff detected", and while it is
  disarmed on the ground it follows the vehicle once it is more than `PX4_HOME_MOVED_M` (2 eph)
  away (after a landing with drift: the landing point); a DO_SET_HOME at given coordinates pins it
  (manual home) until a DO_SET_HOME at the current position; the vehicle applies it (`rehome`);
- commander's texts end in a tab (sent as events too): "Armed by external command", "Takeoff
  detected", "Landing detected", "Disarmed by landing", "Failsafe activated" (CRITICAL), "Using
  minimum takeoff altitude".
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from vehicle_sim.autopilot.personality import TEMPORARILY_REJECTED, FlightMode
from vehicle_sim.physics.dynamics import DynState

if TYPE_CHECKING:
    from vehicle_sim.autopilot.machine import Autopilot

__all__ = ["COMMANDER_CYCLE_S", "PX4_HOME_MOVED_M", "PX4_TAB", "PX4_TAKEOFF_DETECTED_S", "PX4_TAKEOFF_SPEED_M_S",
           "Px4Commander"]

COMMANDER_CYCLE_S = 0.01
"""PX4: commander acts on the navigator's finished takeoff on its next cycle (Commander.hpp
COMMANDER_MONITORING_INTERVAL 10 ms; here at the next physics step)."""
PX4_TAKEOFF_DETECTED_S = 1.65
"""PX4 v1.14.3 SIH: "Takeoff detected" 1.42-1.69 s after a takeoff's ack (6 takeoffs measured)."""
PX4_TAKEOFF_SPEED_M_S = 1.5
"""MPC_TKO_SPEED (v1.14 default)."""
PX4_HOME_MOVED_M = 0.6
"""HomePosition::hasMovedFromCurrentHomeLocation: a disarmed, landed vehicle further than 2 eph from
its home is re-homed (v1.14.3 SIH on the ground: EKF2 eph ~0.3 m; measured re-homes after 0.2-0.6 m)."""
PX4_TAB = "\t"
"""PX4 ends a STATUSTEXT it also sends as an event with a tab (QGC then shows the event instead)."""

_OFFBOARD, _LOITER, _AUTO = FlightMode.OFFBOARD, FlightMode.LOITER, FlightMode.AUTO


class Px4Commander:
    """PX4's commander state of one Autopilot (see the module docstring); all times vehicle time (s)."""

    __slots__ = ("home_check", "in_failsafe", "loiter_due_s", "manual_home", "offboard_fallback", "rehome",
                 "takeoff_detect_s", "takeoff_target_ned_m", "user_mode")

    def __init__(self, boot_mode: FlightMode) -> None:
        self.user_mode = boot_mode                  # the mode a disarm returns to
        self.offboard_fallback = False              # in POSCTL because offboard was lost
        self.takeoff_detect_s: float | None = None  # when its land detector says "Takeoff detected"
        self.loiter_due_s: float | None = None      # takeoff done, commander's switch pending
        self.takeoff_target_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.manual_home = False                    # DO_SET_HOME at coordinates: no automatic home
        self.home_check = False                     # disarmed: see whether it moved from home once landed
        self.in_failsafe = False
        """vehicle_status.failsafe: a failsafe action (its Hold, Return, Land, the offboard-loss
        fallback) in effect, until a disarm or a mode the user asks for; an armed HEARTBEAT then
        says MAV_STATE_CRITICAL (streams/HEARTBEAT.hpp; measured on SIH through a geofence Hold
        and Return)."""
        self.rehome: Callable[[tuple[float, float, float]], None] | None = None
        """Sets the vehicle's home (reported and returned to) at a local NED position (the vehicle's)."""

    def set_home_here(self, dyn: DynState) -> None:
        """commander's setHomePosition(): home where the vehicle is, unless a manual home holds."""
        if not self.manual_home and self.rehome is not None:
            p = dyn.pos_ned_m
            self.rehome((p[0], p[1], p[2]))

    def check_home(self, ap: Autopilot, dyn: DynState) -> None:
        """Once, landed after a disarm: a home further than `PX4_HOME_MOVED_M` moves to the vehicle
        (PX4 keeps checking while disarmed; a disarmed vehicle does not move in the simulator)."""
        self.home_check = False
        p, home = dyn.pos_ned_m, ap.home_ned_m
        if math.hypot(p[0] - home[0], p[1] - home[1]) > PX4_HOME_MOVED_M:
            self.set_home_here(dyn)

    def note_user_mode(self, mode: FlightMode) -> None:
        """A mode the user asked for is where a disarm returns, unless it prevents arming."""
        if mode not in (FlightMode.LAND, FlightMode.RTL):
            self.user_mode = mode

    def clear_transients(self) -> None:
        """A new mode: no offboard fallback, no pending "Takeoff detected"."""
        self.offboard_fallback = False
        self.takeoff_detect_s = None

    # ---- arm / disarm -------------------------------------------------------------------------
    @staticmethod
    def mode_armable(ap: Autopilot, now_s: float) -> bool:
        """Whether the mode lets it arm now (health_report's can_arm_mode_flags for its mode: what
        SYS_STATUS's PREARM_CHECK bit says); no side effect."""
        return ap.mode != _OFFBOARD or ap.offboard_available(now_s)

    def arm_refused(self, ap: Autopilot, now_s: float) -> int | None:
        """Why an arm is refused in this mode (a MAV_RESULT), None if it is not."""
        if not self.mode_armable(ap, now_s):
            # modeCheck.cpp: an arming-check failure reported as an EVENT only (no STATUSTEXT)
            ap.notify("rejected_event", "check_modes_offboard_signal: No offboard signal")
            return TEMPORARILY_REJECTED
        return None

    def armed(self, ap: Autopilot, dyn: DynState) -> None:
        ap.notify("info", "Armed by external command" + PX4_TAB)
        self.set_home_here(dyn)  # commander: home on arming
        if ap.mode == _AUTO:
            ap.begin_mission()  # armed in AUTO.MISSION: the mission (its takeoff) begins

    def disarmed(self, ap: Autopilot) -> None:
        """Commander on a disarm: back to the user's mode intention."""
        if ap.mode == _AUTO:
            ap.mission.stop()
        ap.mode = self.user_mode
        self.loiter_due_s = None
        self.offboard_fallback = self.in_failsafe = False
        self.takeoff_detect_s = None
        self.home_check = True

    # ---- mode requests ------------------------------------------------------------------------
    def auto_refused(self, ap: Autopilot) -> int | None:
        """AUTO.MISSION without a mission is not available."""
        if not ap.mission.items:
            ap.notify("rejected", "Switching to Mission is currently not available")
            return TEMPORARILY_REJECTED
        return None

    def takeoff(self, ap: Autopilot, alt_m: float, now_s: float) -> float:
        """NAV_TAKEOFF accepted: AUTO.TAKEOFF, "Takeoff detected" scheduled; the altitude it climbs
        to (alt_m above home, NaN or below MIS_TAKEOFF_ALT: MIS_TAKEOFF_ALT)."""
        ap.mode = FlightMode.TAKEOFF
        self.note_user_mode(FlightMode.TAKEOFF)
        self.offboard_fallback = False
        if not ap.spooling_up():
            self.takeoff_detect_s = now_s + PX4_TAKEOFF_DETECTED_S
        floor_m = ap.settings["takeoff_alt_m"]
        # navigator takeoff.cpp: a target below the floor is raised and complained about; no
        # target at all is the floor, said as information
        if math.isnan(alt_m):
            ap.notify("info", f"Using minimum takeoff altitude: {floor_m:.2f} m" + PX4_TAB)
        elif alt_m < floor_m - 0.1:
            ap.notify("critical", f"Using minimum takeoff altitude: {floor_m:.2f} m" + PX4_TAB)
        return floor_m if math.isnan(alt_m) else max(alt_m, floor_m)

    def reposition(self, ap: Autopilot, pos_ned_m: tuple[float, float, float], dyn: DynState) -> None:
        """DO_REPOSITION: hold there in AUTO.LOITER."""
        ap.enter_mode(_LOITER, dyn)
        ap.nav_to(pos_ned_m)

    # ---- each tick ----------------------------------------------------------------------------
    def takeoff_detected(self, ap: Autopilot, dyn: DynState) -> None:
        """The land detector's "Takeoff detected" (the takeoff ramps up on the ground still);
        commander sets home again on leaving the ground."""
        self.takeoff_detect_s = None
        if ap.landed and ap.nav_climbing():
            ap.mark_airborne()
            ap.notify("info", "Takeoff detected" + PX4_TAB)
            self.set_home_here(dyn)

    def takeoff_done(self, ap: Autopilot, now_s: float, target_ned_m: tuple[float, float, float]) -> None:
        """The navigator's takeoff reached its target: commander switches to AUTO.LOITER next cycle."""
        if ap.mode == FlightMode.TAKEOFF:
            self.loiter_due_s = now_s + COMMANDER_CYCLE_S
            self.takeoff_target_ned_m = target_ned_m

    def loiter_after_takeoff(self, ap: Autopilot) -> None:
        """Commander: takeoff finished -> AUTO.LOITER, whatever was asked meanwhile."""
        self.loiter_due_s = None
        ap.mode = self.user_mode = _LOITER
        ap.nav_to(self.takeoff_target_ned_m)

    def offboard_lost(self, ap: Autopilot, dyn: DynState) -> None:
        """failsafe.cpp checkModeFallback: COM_OBL_RC_ACT 0 -> Position mode; the user's mode stays OFFBOARD."""
        ap.enter_mode(FlightMode.POSCTL, dyn)
        self.offboard_fallback = self.in_failsafe = True
        ap.notify("failsafe_px4", "Failsafe activated" + PX4_TAB)

    def offboard_back(self, ap: Autopilot) -> None:
        """The fallback is not latched: OFFBOARD again once setpoints stream."""
        self.offboard_fallback = self.in_failsafe = False
        ap.mode = _OFFBOARD
        ap.nav_release()

    @staticmethod
    def disarm_text(landing: bool) -> str:
        """commander's arm_disarm_reason_str of an automatic disarm."""
        return "Disarmed by " + ("landing" if landing else "auto preflight disarming") + PX4_TAB

    # ---- the mission --------------------------------------------------------------------------
    def mission_end_loiter(self, ap: Autopilot) -> None:
        """The mission finished in the air; commander switches to AUTO.LOITER at the last target."""
        ap.mode = self.user_mode = _LOITER
        ap.nav_release()
