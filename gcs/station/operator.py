"""The operator's commands to a running mission, sans-I/O: one entry point for every front end (the
web page's controls; anything else that speaks for a person at the ground station).

``apply_operator_command(station, command, now_s, system_id=None, via="")`` goes through the
mission's own paths: ``return_vehicle`` and ``hold_launches`` / ``resume_launches``
(``gcs.mission.operator``), ``return_all`` and ``land_all`` (``MissionPlanner.request_shutdown``
with ``return`` or ``land``, what Ctrl-C and the mission's end do). Every command, accepted or
refused, becomes one ``operator_command`` event (``command``, ``system_id``, ``accepted``,
``detail``, ``via``) in the station's events, and so in ``events.jsonl``. A command that is not
one of ``OPERATOR_COMMANDS``, or a vehicle not in the fleet, raises ``OperatorCommandError``
(nothing is logged: the front end refuses the request).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from gcs.common.errors import GcsError
from gcs.mission.operator import hold_launches, return_vehicle

if TYPE_CHECKING:
    from gcs.station.ground_station import GroundStation

OPERATOR_COMMANDS = ("return_vehicle", "return_all", "land_all", "hold_launches", "resume_launches")


class OperatorCommandError(GcsError, ValueError):
    """An operator command that names no known command or no vehicle of the fleet."""


def apply_operator_command(station: GroundStation, command: str, now_s: float, system_id: int | None = None,
                           via: str = "") -> dict[str, Any]:
    """Apply one operator command at mission time ``now_s``; returns its event record (also
    queued in the station's events)."""
    if command not in OPERATOR_COMMANDS:
        raise OperatorCommandError(f"command: unknown operator command {command!r}; one of {', '.join(OPERATOR_COMMANDS)}")
    plan = station.planner
    if command == "return_vehicle":
        if system_id is None or system_id not in station.cfg_ids:
            raise OperatorCommandError(f"system_id: {system_id!r} is not a vehicle of the fleet "
                                       f"({', '.join(str(s) for s in sorted(station.cfg_ids))})")
        accepted, detail = return_vehicle(plan, system_id, now_s)
    elif command in ("return_all", "land_all"):
        mode = "return" if command == "return_all" else "land"
        if plan.finished:
            accepted, detail = False, "the mission has ended"
        elif plan.ending and plan.end_mode == mode and plan.end_reason == "shutdown":
            accepted, detail = False, f"already bringing every vehicle down ({mode})"
        else:
            plan.request_shutdown(now_s, mode)
            accepted = True
            detail = ("every airborne vehicle returns to its base; no more launches" if mode == "return"
                      else "every airborne vehicle lands where it is; no more launches")
        system_id = None
    else:
        accepted, detail = hold_launches(plan, command == "hold_launches")
        system_id = None
    station._event(now_s, "operator_command", system_id,
                   {"command": command, "accepted": accepted, "detail": detail, "via": via})
    return station._events[-1]
