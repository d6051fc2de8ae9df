"""Pure mission state machine: the fleet scheduler :class:`MissionPlanner` over one
:class:`~gcs.mission_vehicle.VehicleMission` per vehicle.

No I/O and no clock. Each tick the service calls ``update(now_s, observations)`` and executes the
returned actions; it reports what became of each with ``handle_result(result, now_s)``; it reads
``control_view()`` for the controller's masks and goals, and ``drain_events()`` for the events log.
Phases: STANDBY -> LAUNCH -> TRANSIT_IN -> COVER [-> FAILSAFE] -> EXIT -> LAND -> SWAP -> STANDBY
(or DONE after the last cycle); LOST overlays any phase while the link is down.

Scheduler: the first ``field_count`` launches are staggered by ``launch_interval_s``; afterwards
a vehicle leaving the field (a return that reaches x_E, a fail-safe docking, a launch fault) frees
one slot, taken by the charged standby vehicle that has waited longest. The mission ends when
every vehicle has flown its cycles, when ``duration_s`` has elapsed (airborne vehicles return
home), or on ``request_shutdown`` (return home, or land in place).

Predictive hand-over (``mission.handover: predictive``, beyond the paper): the scheduler does not
wait for the returning vehicle to reach x_E. For each covering vehicle it predicts the time left
until its voltage reaches v_s (where alpha = 1/2 and it turns for home) from the battery model,
t = F^-1(v_s) - F^-1(v), scaled by the vehicle's own discharge rate measured since it entered Q
(model seconds per mission second); once that time is no more than the standby vehicle's
launch-to-entry time (measured on earlier sorties; estimated from the climb and the x_B -> x_E
leg before any), it releases the standby vehicle, which then enters Q as the other one leaves.
The returning vehicle's slot, when freed, is already taken, so the field briefly holds
``field_count + 1`` vehicles and never fewer than ``field_count`` in steady state.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from gcs.battery.budget import travel_time_s
from gcs.battery.model import VoltageModel
from gcs.common.actions import Action, Arm, Disarm, Land, SetMode, Takeoff
from gcs.config.schema import MissionConfig
from gcs.mission.supervision import release
from gcs.mission.types import (
    ACTION_TYPES,
    FIELD_PHASES,
    FLYING_PHASES,
    GROUND_PHASES,
    ActionResult,
    ControlView,
    LaunchProgram,
    MissionEvent,
    Observation,
    Phase,
    action_kind,
)
from gcs.mission.vehicle import VehicleMission

__all__ = ["MissionPlanner", "VehicleMission", "Phase", "Observation", "ActionResult",
           "ControlView", "MissionEvent", "Action", "Arm", "Disarm", "SetMode", "Takeoff", "Land",
           "ACTION_TYPES", "action_kind", "FIELD_PHASES", "FLYING_PHASES", "GROUND_PHASES",
           "LaunchProgram"]

STATE_VERSION = 1
RATE_BASELINE_S = 60.0
"""Seconds in COVER before a vehicle's own discharge rate replaces the hover model's."""
LOST_RELEASE_S = 15.0
"""Seconds a vehicle may be lost in the field before a standby vehicle takes its slot (longer
than a link dropout it should ride out, far shorter than a sortie)."""
ENTRY_OVERHEAD_S = 5.0
ESTIMATED_CLIMB_M_S = 0.5
"""Launch-to-entry estimate before any is measured: commands + climb + the x_B -> x_E leg."""
_COUNTERS = ("launches", "dockings_attempted", "dockings_succeeded", "failsafe_activations",
             "swaps", "overrides", "released")


class MissionPlanner:
    """The whole fleet's mission: per-vehicle machines plus launch/release/end scheduling."""

    def __init__(self, cfg: MissionConfig, models: Mapping[int, VoltageModel] | None = None, *,
                 launch: Mapping[int, LaunchProgram]) -> None:
        """``models``: each vehicle's voltage model by system id, used by the predictive
        hand-over; by default the config's (``cfg.vehicles[i].voltage_model``).
        ``launch``: each vehicle's launch program by system id (its autopilot profile)."""
        self.cfg = cfg
        self.settings = cfg.mission
        self.models: Mapping[int, VoltageModel] = (
            {v.system_id: v.voltage_model for v in cfg.vehicles} if models is None else models)
        self.entry_s: dict[int, float] = {}
        """Per vehicle, its last measured launch-to-COVER time (s)."""
        missing = [v.system_id for v in cfg.vehicles if v.system_id not in launch]
        if missing:
            raise ValueError(f"no launch program for vehicles {missing}")
        self.launch = dict(launch)
        self.vehicles = [VehicleMission(v, self.launch[v.system_id]) for v in cfg.vehicles]
        self._by_id = {vm.system_id: vm for vm in self.vehicles}
        radius, floor_m = self.settings.swap_radius_m, max(0.5, 5.0 * cfg.control.arrive_radius_m)
        for vm in self.vehicles:  # a vehicle landed within this distance (m) of its x_B is docked
            vm.swap_radius_m = radius if radius is not None else max(
                floor_m, getattr(self.launch[vm.system_id], "swap_radius_m", floor_m))
        self.swap_radius_m = max(vm.swap_radius_m for vm in self.vehicles)
        """The largest docking radius of the fleet (``mission.swap_radius_m``, else each vehicle's
        autopilot profile's, at least ``5 * arrive_radius_m``): ``VehicleMission.swap_radius_m``."""
        self.started = False
        self.start_s = 0.0
        self.initial_left = self.settings.field_count
        self.next_launch_s = 0.0
        self.pending_releases = 0
        self.ending = False
        self.end_reason = ""
        self.end_mode = "return"
        self.finished = False
        self.launches = self.dockings_attempted = self.dockings_succeeded = 0
        self.failsafe_activations = self.swaps = 0
        self.overrides = self.released = 0
        """Operator overrides seen (released or re-asserted); vehicles RELEASED (any reason)."""
        self._next_id = 1
        self._events: list[MissionEvent] = []
        self.launch_gate: dict[int, bool] = {}
        """Per vehicle, whether it may be launched (``set_launch_gate``); absent: it may."""
        self.launches_held = False
        """The operator holds every launch (``gcs.mission.operator.hold_launches``): releases wait."""

    # ----------------------------------------------------------------- helpers for vehicles
    def event(self, t_s: float, kind: str, system_id: int | None = None,
              detail: dict[str, Any] | None = None) -> None:
        """Record an event for the log."""
        self._events.append(MissionEvent(t_s, kind, system_id, dict(detail or {})))

    def next_action_id(self) -> int:
        aid = self._next_id
        self._next_id += 1
        return aid

    def vehicle(self, system_id: int) -> VehicleMission:
        """The machine of one vehicle (KeyError for an unknown system id)."""
        return self._by_id[system_id]

    # ----------------------------------------------------------------- service API
    def start(self, now_s: float) -> None:
        """Start the mission clock: the first launch is due at ``now_s``."""
        if self.started:
            return
        self.started, self.start_s, self.next_launch_s = True, now_s, now_s
        for vm in self.vehicles:
            vm.standby_since_s = now_s
        self.event(now_s, "mission_start", None, {"vehicles": len(self.vehicles),
                                                  "field_count": self.settings.field_count})

    def update(self, now_s: float, observations: Iterable[Observation] = ()) -> list[Action]:
        """Advance every vehicle with its latest observation; returns the actions to execute."""
        by_id = {o.system_id: o for o in observations if o.system_id in self._by_id}
        if self.started and not self.ending and self.settings.duration_s is not None \
                and now_s - self.start_s >= self.settings.duration_s:
            self._begin_end(now_s, "duration", "return")
        actions: list[Action] = []
        for vm in self.vehicles:
            actions += vm.update(now_s, by_id.get(vm.system_id), self)
            self._collect_slots(now_s, vm)
            if self.started and not self.ending:
                self._release_lost(now_s, vm)
        if self.started and not self.ending and self.settings.handover == "predictive":
            self._predictive_release(now_s)
        if self.started and not self.ending:
            for vm in self._schedule(now_s):
                actions += vm.update(now_s, None, self)
        self._check_end(now_s)
        return actions

    def handle_result(self, result: ActionResult, now_s: float) -> None:
        """An action's outcome (accepted, or failed with a reason)."""
        vm = self._by_id.get(result.system_id)
        if vm is None:
            self.event(now_s, "stale_result", result.system_id, {"action_id": result.action_id})
            return
        vm.handle_result(result, now_s, self)
        self._collect_slots(now_s, vm)

    def request_shutdown(self, now_s: float, mode: str | None = None) -> None:
        """Stop launching and bring every airborne vehicle down: 'return' home (via x_E) or
        'land' in place; default ``mission.shutdown``. Takes effect at the next ``update``."""
        mode = mode or self.settings.shutdown
        if mode not in ("return", "land"):
            raise ValueError(f"shutdown mode must be 'return' or 'land', got {mode!r}")
        if self.ending and self.end_reason == "shutdown" and self.end_mode == mode:
            return
        self._begin_end(now_s, "shutdown", mode)

    def handle_reboot(self, system_id: int, now_s: float) -> None:
        """The vehicle's autopilot rebooted (time_boot went backwards): its phase is kept, the
        commands the phase needs are sent again (a reboot in the air drops out of GUIDED/OFFBOARD)."""
        vm = self._by_id.get(system_id)
        if vm is not None:
            vm.handle_reboot(now_s, self)

    def set_launch_gate(self, system_id: int, ok: bool, now_s: float = 0.0, refused: str = "") -> None:
        """Whether the scheduler may launch this vehicle (False: it is skipped). ``refused``: why
        it may not be launched at all (its autopilot failsafes could not be verified): a vehicle on
        the ground is RELEASED ('failsafe_readback'); a gate opened again makes it STANDBY."""
        vm = self._by_id[system_id]  # KeyError for an unknown vehicle
        self.launch_gate[system_id] = ok
        if refused and not ok and vm.phase in (Phase.STANDBY, Phase.SWAP):
            release(vm, now_s, "failsafe_readback", self, {"why": refused})
        elif ok and vm.phase == Phase.RELEASED and vm.release_reason == "failsafe_readback":
            vm.set_phase(Phase.STANDBY, now_s, "autopilot failsafes verified", self)

    def reset_pending_actions(self, now_s: float) -> None:
        """Forget actions in flight (after a restart nobody will report them): resend each."""
        for vm in self.vehicles:
            if vm.pending is not None:
                vm.pending, vm.retry_at_s = None, now_s

    def control_view(self) -> ControlView:
        """Masks and goals for this tick, in config order (see :class:`ControlView`)."""
        vehicles = self.vehicles
        n = len(vehicles)
        no_goal = (np.nan, np.nan)
        goals, covering, docking, streaming = [], [], [], []
        for vm in vehicles:  # one pass (called twice per control tick)
            g = vm.goal_ned_m()
            goals.append(no_goal if g is None else g)
            phase = vm.phase
            covering.append(phase == Phase.COVER)
            docking.append(phase == Phase.FAILSAFE)
            streaming.append(vm.streaming())
        return ControlView(
            system_ids=np.array([vm.system_id for vm in vehicles], dtype=np.int64),
            covering=np.array(covering, dtype=bool),
            docking=np.array(docking, dtype=bool),
            goal_ned_m=np.array(goals, dtype=np.float64).reshape(n, 2),
            streaming=np.array(streaming, dtype=bool),
            altitude_m=np.array([vm.cfg.altitude_m for vm in vehicles], dtype=float))

    def status(self) -> list[dict[str, Any]]:
        """One row per vehicle for a status view."""
        return [{"system_id": vm.system_id, "phase": vm.phase.value,
                 "resume_phase": None if vm.resume_phase is None else vm.resume_phase.value,
                 "returning": vm.returning, "cycles_done": vm.cycles_done, "reason": vm.reason,
                 "alive": vm.obs.alive, "voltage_v": vm.obs.voltage_v, "v_crit_v": vm.obs.v_crit_v,
                 "alpha": vm.obs.alpha,
                 "release_reason": vm.release_reason if vm.phase == Phase.RELEASED else ""}
                for vm in self.vehicles]

    def counters(self) -> dict[str, int]:
        """Mission totals: launches, dockings attempted/succeeded, fail-safe activations, swaps."""
        return {name: int(getattr(self, name)) for name in _COUNTERS}

    def drain_events(self) -> list[dict[str, Any]]:
        """Events since the last call, as JSON-ready records."""
        out = [e.to_record() for e in self._events]
        self._events.clear()
        return out

    # ----------------------------------------------------------------- scheduling
    def _collect_slots(self, now_s: float, vm: VehicleMission) -> None:
        freed, vm.slots_freed = vm.slots_freed, 0
        if freed and vm.replaced:  # its successor was released early: the slot is taken
            vm.replaced, freed = False, freed - 1
            self.event(now_s, "slot_prefilled", vm.system_id, {})
        if freed:
            self.pending_releases += freed
            self.event(now_s, "slot_freed", vm.system_id, {"pending_releases":
                                                           self.pending_releases})

    def _release_lost(self, now_s: float, vm: VehicleMission) -> None:
        """A vehicle lost in the field for ``LOST_RELEASE_S`` gives its slot to a standby one.

        Its slot is marked taken (``replaced``), so if it comes back and later leaves the field
        no second vehicle is released for it; meanwhile the field may hold one vehicle too many."""
        if vm.phase != Phase.LOST or vm.replaced or vm.resume_phase not in FIELD_PHASES \
                or now_s - vm.lost_since_s < LOST_RELEASE_S:
            return
        vm.replaced = True
        self.pending_releases += 1
        self.event(now_s, "lost_slot_released", vm.system_id,
                   {"lost_s": now_s - vm.lost_since_s, "pending_releases": self.pending_releases})

    # ----------------------------------------------------------------- predictive hand-over
    def time_to_v_s_s(self, vm: VehicleMission, now_s: float) -> float | None:
        """Predicted mission seconds until ``vm``'s voltage reaches v_s (None: unknown)."""
        model, v = self.models.get(vm.system_id), vm.obs.voltage_v
        if model is None or v is None:
            return None
        t_now = float(model.time_at_voltage_s(v))
        left = float(model.time_at_voltage_s(self.cfg.control.v_s_v)) - t_now
        rate = 1.0  # model seconds per mission second: > 1 for a pack drained faster than hover
        if vm.cover_ref is not None and now_s - vm.cover_ref[0] >= RATE_BASELINE_S:
            spent = t_now - float(model.time_at_voltage_s(vm.cover_ref[1]))
            rate = min(max(spent / (now_s - vm.cover_ref[0]), 0.1), 10.0)
        return left / rate

    def entry_time_s(self, vm: VehicleMission) -> float:
        """How long ``vm`` takes from launch to COVER: measured, else the fleet's, else estimated."""
        if vm.system_id in self.entry_s:
            return self.entry_s[vm.system_id]
        if self.entry_s:
            return max(self.entry_s.values())
        c, v = self.cfg.control, vm.cfg
        leg_m = float(np.hypot(v.base_ned_m[0] - v.access_ned_m[0], v.base_ned_m[1] - v.access_ned_m[1]))
        return (ENTRY_OVERHEAD_S + v.altitude_m / ESTIMATED_CLIMB_M_S
                + float(travel_time_s(leg_m, c.kappa, v.speed_limit_m_s, c.arrive_radius_m)))

    def _predictive_release(self, now_s: float) -> None:
        """Release the standby vehicle once a covering one is due to turn within its entry time."""
        if self.initial_left > 0 or self.pending_releases > 0:
            return
        ready = sorted((vm for vm in self.vehicles if self._launchable(vm, now_s)),
                       key=lambda vm: vm.standby_since_s)
        if not ready:
            return
        lead_s = self.entry_time_s(ready[0])
        for vm in self.vehicles:
            if vm.phase != Phase.COVER or vm.replaced:
                continue
            left_s = self.time_to_v_s_s(vm, now_s)
            if left_s is not None and left_s <= lead_s:
                vm.replaced = True
                self.pending_releases += 1
                self.event(now_s, "predictive_release", vm.system_id,
                           {"successor": ready[0].system_id, "time_to_v_s_s": left_s,
                            "lead_s": lead_s, "voltage_v": vm.obs.voltage_v})
                return

    def _launchable(self, vm: VehicleMission, now_s: float) -> bool:
        s, o = self.settings, vm.obs
        return (vm.phase == Phase.STANDBY and not self.launches_held and self.launch_gate.get(vm.system_id, True)
                and now_s >= vm.launch_not_before_s
                and o.alive and o.prearm_ok is not False and o.voltage_v is not None
                and o.voltage_v >= s.charged_voltage_v
                and (s.cycles is None or vm.cycles_done < s.cycles))

    def _schedule(self, now_s: float) -> list[VehicleMission]:
        launched: list[VehicleMission] = []
        while self.initial_left > 0 and now_s >= self.next_launch_s:
            ready = [vm for vm in self.vehicles if self._launchable(vm, now_s)]
            if not ready:
                break
            if now_s - self.next_launch_s >= self.settings.launch_interval_s:
                self.next_launch_s = now_s  # held (pre-arm checks, a pack): the stagger starts again from now
            ready[0].launch(now_s, self, f"initial launch {self.settings.field_count - self.initial_left + 1}"
                            f" of {self.settings.field_count}")
            launched.append(ready[0])
            self.initial_left -= 1
            self.next_launch_s += self.settings.launch_interval_s
        while self.pending_releases > 0:
            ready = sorted((vm for vm in self.vehicles if self._launchable(vm, now_s)),
                           key=lambda vm: vm.standby_since_s)
            if not ready:
                break
            self.pending_releases -= 1
            self.event(now_s, "release", ready[0].system_id,
                       {"pending_releases": self.pending_releases})
            ready[0].launch(now_s, self, "released by a vehicle leaving the field")
            launched.append(ready[0])
        return launched

    def _begin_end(self, now_s: float, reason: str, mode: str) -> None:
        self.ending, self.end_reason, self.end_mode = True, reason, mode
        self.event(now_s, "mission_ending", None, {"reason": reason, "mode": mode})

    def _effective(self, vm: VehicleMission) -> Phase:
        return vm.resume_phase if vm.phase == Phase.LOST and vm.resume_phase else vm.phase

    def _check_end(self, now_s: float) -> None:
        phases = [self._effective(vm) for vm in self.vehicles]
        if self.started and not self.ending and all(p in (Phase.DONE, Phase.FAULTED, Phase.RELEASED)
                                                    for p in phases):
            self._begin_end(now_s, "cycles", "return")
        # a RELEASED vehicle is someone else's: the mission never waits for it
        if self.ending and not self.finished and all(p in GROUND_PHASES or p == Phase.RELEASED
                                                     for p in phases):
            self.finished = True
            self.event(now_s, "mission_end", None, {"reason": self.end_reason,
                                                    **self.counters()})

    # ----------------------------------------------------------------- state
    def to_dict(self) -> dict[str, Any]:
        """Everything needed to resume (JSON-ready); events already drained are not included."""
        return {"version": STATE_VERSION, "started": self.started, "start_s": self.start_s,
                "initial_left": self.initial_left, "next_launch_s": self.next_launch_s,
                "pending_releases": self.pending_releases, "ending": self.ending,
                "end_reason": self.end_reason, "end_mode": self.end_mode,
                "finished": self.finished, "next_action_id": self._next_id,
                "launches_held": self.launches_held,
                "entry_s": {str(k): v for k, v in self.entry_s.items()},
                "counters": self.counters(),
                "vehicles": [vm.to_dict() for vm in self.vehicles]}

    @classmethod
    def from_dict(cls, cfg: MissionConfig, data: dict[str, Any], *,
                  launch: Mapping[int, LaunchProgram]) -> MissionPlanner:
        """Rebuild a planner saved by ``to_dict`` for the same fleet (ValueError otherwise)."""
        if data.get("version") != STATE_VERSION:
            raise ValueError(f"mission state version {data.get('version')!r} is not "
                             f"{STATE_VERSION}")
        ids = [v["system_id"] for v in data["vehicles"]]
        if ids != [v.system_id for v in cfg.vehicles]:
            raise ValueError(f"mission state is for vehicles {ids}, the config has "
                             f"{[v.system_id for v in cfg.vehicles]}")
        plan = cls(cfg, launch=launch)
        for key in ("started", "start_s", "initial_left", "next_launch_s", "pending_releases",
                    "ending", "end_reason", "end_mode", "finished"):
            setattr(plan, key, data[key])
        plan._next_id = data["next_action_id"]
        plan.launches_held = bool(data.get("launches_held", False))
        plan.entry_s = {int(k): float(v) for k, v in data.get("entry_s", {}).items()}
        for name in _COUNTERS:
            setattr(plan, name, data["counters"].get(name, 0))
        radii = {vm.system_id: vm.swap_radius_m for vm in plan.vehicles}
        plan.vehicles = [VehicleMission.from_dict(v, plan.launch[v.system_id], d) for v, d in
                         zip(cfg.vehicles, data["vehicles"])]
        for vm in plan.vehicles:
            vm.swap_radius_m = radii[vm.system_id]
        plan._by_id = {vm.system_id: vm for vm in plan.vehicles}
        return plan
