"""A vehicle's mission state as plain data (the journal's ``planner.vehicles[i]``) and back.

Pure: no I/O.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from gcs.mission.types import Observation, PendingAction, Phase

if TYPE_CHECKING:
    from gcs.mission.vehicle import VehicleMission


def dump_state(vm: VehicleMission) -> dict[str, Any]:
    """JSON-ready state of ``vm`` (its observation included)."""
    o = vm.obs
    return {
        "system_id": vm.system_id, "phase": vm.phase.value,
        "resume_phase": None if vm.resume_phase is None else vm.resume_phase.value,
        "phase_since_s": vm.phase_since_s, "steps": list(vm.steps), "step": vm.step,
        "step_since_s": vm.step_since_s, "retry_at_s": vm.retry_at_s,
        "pending": None if vm.pending is None else vm.pending.to_dict(),
        "exit_leg": vm.exit_leg, "returning": vm.returning,
        "cycles_done": vm.cycles_done, "standby_since_s": vm.standby_since_s,
        "swap_saw_low": vm.swap_saw_low, "reason": vm.reason,
        "slots_freed": vm.slots_freed, "seen": vm.seen, "flew": vm.flew,
        "launch_s": vm.launch_s, "replaced": vm.replaced, "lost_since_s": vm.lost_since_s,
        "cover_ref": None if vm.cover_ref is None else list(vm.cover_ref),
        "release_reason": vm.release_reason,
        "armed_seen": vm.armed_seen, "rearms": vm.rearms, "arm_acked_s": vm.arm_acked_s,
        "obs": {"alive": o.alive, "position_ned_m": None if o.position_ned_m is None
                else list(o.position_ned_m), "altitude_m": o.altitude_m, "armed": o.armed,
                "landed": o.landed, "voltage_v": o.voltage_v, "v_crit_v": o.v_crit_v,
                "alpha": o.alpha, "switched_to_docking": o.switched_to_docking,
                "guided": o.guided, "mode_name": o.mode_name, "mode_rx_s": o.mode_rx_s},
    }


def restore_state(vm: VehicleMission, data: dict[str, Any]) -> None:
    """Put a ``dump_state`` into a fresh ``vm`` of the same vehicle."""
    vm.phase = Phase(data["phase"])
    vm.resume_phase = None if data["resume_phase"] is None else Phase(data["resume_phase"])
    for key in ("phase_since_s", "step", "step_since_s", "retry_at_s",
                "exit_leg", "returning", "cycles_done", "standby_since_s", "swap_saw_low",
                "reason", "slots_freed", "seen", "flew"):
        setattr(vm, key, data[key])
    vm.launch_s, vm.replaced = data.get("launch_s", 0.0), data.get("replaced", False)
    vm.lost_since_s = data.get("lost_since_s", 0.0)
    # not mode_owned_s: after a restart the vehicle may have left the mode meanwhile (PX4 does,
    # without setpoints); the station owns it again once its own mode step succeeds
    vm.release_reason = data.get("release_reason", "")
    vm.armed_seen, vm.rearms = data.get("armed_seen", False), data.get("rearms", 0)
    vm.arm_acked_s = data.get("arm_acked_s")
    ref = data.get("cover_ref")
    vm.cover_ref = None if ref is None else (float(ref[0]), float(ref[1]))
    vm.steps = tuple(data["steps"])
    vm.pending = None if data["pending"] is None else PendingAction(**data["pending"])
    o = dict(data["obs"])
    pos = o.pop("position_ned_m")
    vm.obs = Observation(system_id=vm.system_id,
                         position_ned_m=None if pos is None else (pos[0], pos[1]), **o)
