"""What an operator may ask of the mission beyond its own plan (pure): send one vehicle home, hold
or resume launches. Bringing everyone down (return all, land all now) is the mission's own
shutdown, ``MissionPlanner.request_shutdown``, as on Ctrl-C and at the mission's end.

Each function returns ``(accepted, detail)``: whether the mission changed, and what it did or why
not (a one-line reason for the operator). Nothing here sends a command: the vehicle's machine
changes phase and the next tick's actions and setpoints follow from it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from gcs.mission.types import Phase

if TYPE_CHECKING:
    from gcs.mission.planner import MissionPlanner

RETURN_REASON = "operator: return"


def return_vehicle(plan: MissionPlanner, system_id: int, now_s: float) -> tuple[bool, str]:
    """Send one vehicle home as a low battery would: from COVER via its access point to its base
    (EXIT, leg ``to_access``), from TRANSIT_IN straight back to its base, a launch aborted into a
    landing at its base. Its slot is freed as by any exit, so a standby vehicle takes it (unless
    launches are held). Refused for a vehicle already on its way home, lost, or not flying.
    ``KeyError`` for a system id not in the fleet."""
    vm = plan.vehicle(system_id)
    phase = vm.phase
    if plan.finished:
        return False, "the mission has ended"
    if phase == Phase.COVER:
        vm.returning = False
        vm.go_exit(now_s, RETURN_REASON, plan, "to_access")
        return True, "cover -> exit (via its access point to its base)"
    if phase == Phase.TRANSIT_IN:
        vm.go_exit(now_s, RETURN_REASON, plan, "to_base")
        return True, "transit_in -> exit (back to its base)"
    if phase == Phase.LAUNCH:
        vm.go_land(now_s, f"{RETURN_REASON}: launch aborted", plan)
        return True, "launch -> land (at its base)"
    if phase in (Phase.EXIT, Phase.FAILSAFE, Phase.LAND):
        return False, f"already on its way home ({phase.value})"
    if phase == Phase.LOST:
        return False, "its link is lost: nothing can be sent to it"
    return False, f"not flying ({phase.value})"


def hold_launches(plan: MissionPlanner, hold: bool) -> tuple[bool, str]:
    """Hold every launch (``hold``) or let them go on. While held, no vehicle is launched and a
    freed slot waits (``pending_releases`` keeps counting); resumed, the waiting launches go."""
    if plan.launches_held == hold:
        return False, "launches are already held" if hold else "launches are not held"
    plan.launches_held = hold
    return True, "launches held" if hold else "launches resumed"
