"""Supervision of one vehicle's mission by what it reports (pure; called by
``gcs.mission.vehicle.VehicleMission.update`` every tick, before its step program runs).

- A vehicle found disarmed in a flying phase (TRANSIT_IN, COVER, FAILSAFE, EXIT), landed away
  from its base, or disarmed on the ground away from it (crashed) is RELEASED at once; so is one
  whose autopilot reported a crash during this sortie (ArduCopter's "Crash: Disarming"), in a
  flying phase, its launch or its landing (reason 'crashed').
- A HEARTBEAT flight mode that is not the station's, received ``OVERRIDE_GRACE_S`` or more after
  the station's own mode step succeeded (in flight, or in a launch past its mode step; never in
  LAND, where the station commands LAND itself) is an operator override: RELEASED, or with
  ``mission.on_override: reassert`` the mode is sent again.
- A vehicle whose autopilot failsafes could not be verified (``failsafe_readback``) is RELEASED on
  the ground (``MissionPlanner.set_launch_gate``) and stays so until its setup verifies.
- The autopilot's own end-of-takeoff mode (PX4: AUTO.TAKEOFF -> AUTO.LOITER, which can undo an
  OFFBOARD acked just before) in a HEARTBEAT received after the station's mode step succeeded,
  in LAUNCH or TRANSIT_IN, is a planned transition: the mode step is redone at once (event
  ``mode_rerequested``), at most ``MAX_MODE_REREQUESTS`` times a launch; then it is judged as above.
- The autopilot's own setpoint-loss fallback (PX4: POSCTL when no setpoint came for COM_OF_LOSS_T,
  back in OFFBOARD once they stream again) in a HEARTBEAT received within ``FALLBACK_WINDOW_S``
  of the start of a gap beyond that timeout in the station's own setpoint stream (the
  ``setpoint_gap`` invariant: a stalled station, not an operator) is explained: the mode step is redone (event
  ``mode_rerequested`` with ``cause: setpoint_gap``), at most ``MAX_FALLBACK_REREQUESTS`` times a
  sortie; then it is judged as above.
- The autopilot's own failsafe (its report, PX4's "Failsafe activated", ``is_failsafe_report``),
  reported after the station's mode step succeeded, is no override (PX4 v1.14.3 SIH measured: a
  geofence breach, Hold 5 s, Return). It is judged before the planned transitions above (its
  Hold is PX4's takeoff-done LOITER too), and never counted as an override:
  - in one of the autopilot's return modes (``return_modes``: RTL, LAND) the vehicle is RELEASED
    (event ``autopilot_failsafe``): the autopilot brings it down; back on the ground at its base
    it is swapped and flies its unfinished cycle again;
  - in another mode (its Hold) within ``failsafe_hold_s`` of the report, nothing is fought nor
    judged: the setpoints stream on, the autopilot acts;
  - still in it after that (the failsafe's cause went away, no return came), the mode step is
    redone (``mode_rerequested`` with ``cause: autopilot_failsafe``), at most
    ``MAX_FAILSAFE_REREQUESTS`` times a sortie; then the station lands it where it is
    (``autopilot_failsafe`` with ``action: land``): a vehicle is never left hovering.
- A vehicle in one of its autopilot's return modes is never re-asserted out of it, even with
  ``on_override: reassert`` and no failsafe report received (it may have been lost): RELEASED.
- One RELEASED as ``autopilot_failsafe`` yet seen armed in the air, out of the return modes,
  ``AUTOPILOT_RETURN_NET_S`` after its release, is landed where it is.
- RELEASED: its field slot is freed (a standby vehicle is launched), nothing is commanded, until
  it is seen disarmed and on the ground within the swap radius of its base: then SWAP.
- A vehicle disarmed during its launch after it was seen armed (ArduCopter's DISARM_DELAY) goes
  back to the arm step, at most ``MAX_REARMS`` times a launch.
- A FAULTED vehicle seen armed in the air (its landed state says so, or its relative altitude is
  above the tolerance) is landed: it was faulted on a belief (a stale landed state) that it was
  on the ground, and a flying vehicle is never abandoned.

A disarmed HEARTBEAT counts once this sortie has been seen armed, or when it was received
``ARM_GRACE_S`` or more after the arm was acknowledged: the armed HEARTBEATs may all have been
lost (30 % loss), and the last one received, from before the arm, is no disarm; one received
after the acknowledgement is.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from gcs.mission.types import FLYING_PHASES, Phase

if TYPE_CHECKING:
    from gcs.mission.planner import MissionPlanner
    from gcs.mission.vehicle import VehicleMission

OVERRIDE_GRACE_S = 1.5
"""Seconds after the station's own mode command succeeded during which another mode in a
HEARTBEAT is not an override (the HEARTBEAT that shows the new mode may be on its way)."""
ARM_GRACE_S = 1.0
"""Seconds after the arm's COMMAND_ACK within which a disarmed HEARTBEAT may still be one sent
before the arm (reordered on the way)."""
MAX_MODE_REREQUESTS = 3
"""Mode steps a launch may redo after the autopilot's own takeoff-done mode showed."""
MAX_FALLBACK_REREQUESTS = 5
"""Mode steps a sortie may redo after the autopilot's setpoint-loss fallback showed."""
FALLBACK_WINDOW_S = 10.0
"""Seconds from the start of the station's own setpoint gap within which a setpoint-loss fallback
mode in a HEARTBEAT is the autopilot's answer to it (PX4 falls back 1 s into the gap, and stays
until the setpoints are back; its HEARTBEAT comes at 1 Hz)."""
MAX_FAILSAFE_REREQUESTS = 2
"""Mode steps a sortie may redo after the autopilot's failsafe held without acting."""
AUTOPILOT_RETURN_NET_S = 30.0
"""Seconds after a release to the autopilot's failsafe by which it should be on its way down."""
MAX_REARMS = 3
"""Arm steps a launch may redo after the vehicle disarmed itself (DISARM_DELAY) or failed."""
CRASH_PHASES = FLYING_PHASES | {Phase.LAUNCH, Phase.LAND}
"""Phases in which an autopilot's crash report releases the vehicle."""


def supervise(vm: VehicleMission, now_s: float, plan: MissionPlanner) -> bool:
    """Compare what the vehicle reports with the phase; True: it is (now) RELEASED, nothing
    is commanded this tick."""
    o, tol = vm.obs, plan.settings.altitude_tolerance_m
    pos = o.position_ned_m
    at_base = pos is not None and math.dist(pos, vm.cfg.base_ned_m) <= vm.swap_radius_m
    if vm.phase == Phase.RELEASED:
        if vm.release_reason == "failsafe_readback":
            return True  # on the ground, never launched: its launch gate decides (set_launch_gate)
        if o.armed is False and vm.on_ground(tol) and at_base:
            vm.set_phase(Phase.SWAP, now_s, "released vehicle disarmed and landed at its base", plan)
        elif vm.release_reason == "autopilot_failsafe" and o.armed is True and vm.airborne(tol) \
                and o.mode_name not in vm.return_modes and now_s - vm.phase_since_s >= AUTOPILOT_RETURN_NET_S:
            plan.event(now_s, "autopilot_failsafe", vm.system_id, {"mode": o.mode_name, "action": "land"})
            vm.go_land(now_s, "released to its autopilot's failsafe, yet hovering", plan)
            return False
        return True
    if o.crash_rx_s is not None and o.crash_rx_s >= vm.launch_s and vm.phase in CRASH_PHASES:
        release(vm, now_s, "crashed", plan, {"report": "autopilot"})
        return True
    if vm.phase in FLYING_PHASES:
        if o.armed is True:
            vm.armed_seen = True
        # a HEARTBEAT from before the arm (its armed one lost on the way) is not a disarm
        if o.armed is False and disarm_seen(vm):
            crashed = vm.on_ground(tol) and not at_base
            release(vm, now_s, "crashed" if crashed else "disarmed_in_air", plan)
            return True
        low = o.altitude_m is None or o.altitude_m <= tol  # a landed state may lag the climb
        if vm.on_ground(tol) and low and not at_base:
            release(vm, now_s, "landed_away", plan)
            return True
    if vm.phase == Phase.LAUNCH and "arm" in vm.steps and vm.step > vm.steps.index("arm"):
        if o.armed is True:
            vm.armed_seen = True
        elif o.armed is False and disarm_seen(vm):
            if vm.airborne(tol):
                release(vm, now_s, "disarmed_in_air", plan)
                return True
            rearm(vm, now_s, "disarmed during launch", plan)
    if vm.phase == Phase.FAULTED and o.armed is True and (o.landed is False or (o.altitude_m or 0.0) > tol):
        # faulted on a belief that it was on the ground (a stale landed state), yet armed in the
        # air: a flying vehicle is never abandoned
        vm.go_land(now_s, "armed in the air though faulted", plan)
        return False
    if vm.phase in FLYING_PHASES or vm.phase == Phase.LAUNCH:
        return _check_mode(vm, now_s, plan)
    return False


def disarm_seen(vm: VehicleMission) -> bool:
    """Whether the disarmed HEARTBEAT in ``vm.obs`` is a disarm of this sortie (see the module
    docstring): it was seen armed since, or the HEARTBEAT came ``ARM_GRACE_S`` after the arm ack."""
    if vm.armed_seen:
        return True
    rx_s, arm_s = vm.obs.mode_rx_s, vm.arm_acked_s
    return rx_s is not None and arm_s is not None and rx_s >= arm_s + ARM_GRACE_S


def _check_mode(vm: VehicleMission, now_s: float, plan: MissionPlanner) -> bool:
    """An override: a HEARTBEAT past the grace after the station's mode step shows another mode."""
    o, owned = vm.obs, vm.mode_owned_s
    if owned is None or o.guided is not False or o.mode_rx_s is None:
        return False
    if o.mode_rx_s > owned:
        judged = _autopilot_failsafe(vm, owned, now_s, plan)
        if judged is not None:
            return judged
    if o.mode_rx_s > owned and o.mode_name == vm.takeoff_done_mode and vm.phase in (Phase.LAUNCH, Phase.TRANSIT_IN) \
            and vm.mode_rerequests < MAX_MODE_REREQUESTS:
        vm.mode_rerequests += 1
        plan.event(now_s, "mode_rerequested", vm.system_id, {"mode": o.mode_name, "phase": vm.phase.value,
                                                             "tries": vm.mode_rerequests})
        _redo_mode_step(vm, now_s)
        return False
    gap_s = o.setpoint_gap_s
    if o.mode_rx_s > owned and o.mode_name in vm.setpoint_loss_modes and gap_s is not None \
            and 0.0 <= o.mode_rx_s - gap_s <= FALLBACK_WINDOW_S and vm.fallback_rerequests < MAX_FALLBACK_REREQUESTS:
        vm.fallback_rerequests += 1
        plan.event(now_s, "mode_rerequested", vm.system_id, {"mode": o.mode_name, "phase": vm.phase.value,
                                                             "tries": vm.fallback_rerequests, "cause": "setpoint_gap",
                                                             "gap_at_s": gap_s})
        _redo_mode_step(vm, now_s)
        return False
    if o.mode_rx_s < owned + OVERRIDE_GRACE_S:
        return False
    plan.overrides += 1
    fight = plan.settings.on_override == "reassert" and o.mode_name not in vm.return_modes
    plan.event(now_s, "override", vm.system_id, {"mode": o.mode_name, "phase": vm.phase.value,
                                                 "action": "reassert" if fight else "release"})
    if fight:
        plan.event(now_s, "override_reasserted", vm.system_id, {"mode": o.mode_name})
        _redo_mode_step(vm, now_s)
        return False
    release(vm, now_s, "override", plan)
    return True


def _autopilot_failsafe(vm: VehicleMission, owned_s: float, now_s: float, plan: MissionPlanner) -> bool | None:
    """The autopilot's own failsafe, reported since the station's mode step succeeded at
    ``owned_s`` (see the module docstring); None: none was, the mode is judged as any other."""
    o = vm.obs
    fs_s = o.failsafe_rx_s
    if fs_s is None or fs_s < owned_s or o.mode_name in vm.setpoint_loss_modes:
        return None
    detail = {"mode": o.mode_name, "report": o.failsafe_text}
    if o.mode_name in vm.return_modes:
        release(vm, now_s, "autopilot_failsafe", plan, detail)
        return True
    if now_s - fs_s <= vm.failsafe_hold_s:
        return False
    if vm.failsafe_rerequests < MAX_FAILSAFE_REREQUESTS:
        vm.failsafe_rerequests += 1
        plan.event(now_s, "mode_rerequested", vm.system_id, {**detail, "phase": vm.phase.value,
                                                             "tries": vm.failsafe_rerequests,
                                                             "cause": "autopilot_failsafe"})
        _redo_mode_step(vm, now_s)
        return False
    plan.event(now_s, "autopilot_failsafe", vm.system_id, {**detail, "phase": vm.phase.value, "action": "land"})
    vm.go_land(now_s, "its autopilot's failsafe held and the mode could not be taken back", plan)
    return False


def _redo_mode_step(vm: VehicleMission, now_s: float) -> None:
    """Send the station's mode again: a launch goes back to its mode step, a flight runs it alone."""
    if vm.phase == Phase.LAUNCH:
        vm.step, vm.step_since_s = vm.steps.index("mode"), now_s
        vm.pending, vm.retry_at_s, vm.mode_owned_s = None, now_s, None
    else:
        vm.start_program(("mode",), now_s)


def release(vm: VehicleMission, now_s: float, reason: str, plan: MissionPlanner,
            detail: dict[str, Any] | None = None) -> None:
    """Leave the mission at once: RELEASED, its field slot freed, no command any more."""
    o = vm.obs
    plan.released += 1
    if reason != "override":
        plan.event(now_s, reason, vm.system_id, {"phase": vm.phase.value, "armed": o.armed,
                                                 "landed": o.landed, "altitude_m": o.altitude_m,
                                                 **(detail or {})})
    vm.release_reason, vm.returning, vm.flew = reason, False, False
    vm.set_phase(Phase.RELEASED, now_s, reason, plan)


def rearm(vm: VehicleMission, now_s: float, reason: str, plan: MissionPlanner) -> bool:
    """Redo a launch from its arm step (the vehicle disarmed itself); False: no re-arm left."""
    if vm.rearms >= MAX_REARMS or "arm" not in vm.steps:
        return False
    vm.rearms += 1
    vm.armed_seen, vm.arm_acked_s = False, None
    plan.event(now_s, "rearm", vm.system_id, {"reason": reason, "rearms": vm.rearms})
    vm.step, vm.step_since_s = vm.steps.index("arm"), now_s
    vm.pending, vm.retry_at_s = None, now_s
    return True
