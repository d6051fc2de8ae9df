"""One vehicle's mission state machine (pure; driven by ``gcs.mission.MissionPlanner``).

A phase may run a short step program (actions such as arm/takeoff/land and waits such as "climb"
or "touchdown"); each action waits for its :class:`ActionResult`. Once the program is done, the
phase's own logic decides the next phase. The launch program is the vehicle's autopilot's
(:class:`~gcs.mission.types.LaunchProgram`, handed in): the machine never names a firmware.

Failures are not retried here: the link has already resent a failed command as often as
``link.command_retries`` allows (``gcs.mavlink.commands``), so a failed result is definitive,
and so is a wait that timed out. The machine decides what it means: a launch is aborted (the
vehicle lands if it is in the air, else it is faulted), a flying vehicle whose mode cannot be
re-asserted lands, and a vehicle in the air whose landing failed is never abandoned: it is sent a
new land ``mission.action_backoff_s`` later, as often as it takes.

Supervision (what the vehicle reports, not what the plan believes: disarmed in the air, landed
away, an operator override -> RELEASED; an auto-disarm during launch -> back to the arm step) runs
first every tick: ``gcs.mission.supervision``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from gcs.common.actions import GUIDED, HOLD, Action, Arm, Disarm, Land, SetMode, Takeoff
from gcs.config.schema import VehicleConfig
from gcs.mission.supervision import rearm, supervise
from gcs.mission.types import (
    FIELD_PHASES,
    FLYING_PHASES,
    GROUND_PHASES,
    ActionResult,
    LaunchProgram,
    Observation,
    PendingAction,
    Phase,
    action_kind,
    alpha_of,
    check_launch_program,
)
from gcs.mission.vehicle_state import dump_state, restore_state

if TYPE_CHECKING:
    from gcs.mission.planner import MissionPlanner

LAND_STEPS = ("land", "touchdown", "disarm", "disarmed")
WAIT_STEPS = frozenset({"climb", "touchdown", "disarmed"})
MAX_LAUNCH_DEFERRALS = 6
"""Launches in a row a vehicle may give back to STANDBY on a temporarily rejected arm; then it faults."""
LAUNCH_RETRY_S = 15.0
"""Mission seconds before a deferred launch is tried again (PX4 repeats its pre-arm report every few)."""


class VehicleMission:
    """One vehicle's phase, step program, pending action and counters (serialisable).

    ``launch``: its autopilot's launch program (ValueError if it is not made of LAUNCH_STEPS)."""

    def __init__(self, cfg: VehicleConfig, launch: LaunchProgram) -> None:
        steps, streams_from = tuple(launch.launch_steps), launch.launch_streams_from
        check_launch_program(cfg.system_id, steps, streams_from)
        self.climb_acceptance_m: float | None = getattr(launch, "climb_acceptance_m", None)
        self.takeoff_done_mode: str | None = getattr(launch, "takeoff_done_mode", None)
        self.setpoint_loss_modes: tuple[str, ...] = tuple(getattr(launch, "setpoint_loss_modes", ()))
        self.return_modes: tuple[str, ...] = tuple(getattr(launch, "return_modes", ()))
        self.failsafe_hold_s = float(getattr(launch, "failsafe_hold_s", 0.0))
        self.swap_radius_m = 0.5  # the planner sets it (mission.swap_radius_m or the profile's)
        self.cfg = cfg
        self.launch_steps, self.launch_streams_from = steps, streams_from
        self.phase = Phase.STANDBY
        self.resume_phase: Phase | None = None
        self.phase_since_s = 0.0
        self.steps: tuple[str, ...] = ()
        self.step = 0
        self.step_since_s = 0.0
        self.retry_at_s = 0.0
        self.pending: PendingAction | None = None
        self.exit_leg = "to_base"
        self.returning = False
        self.cycles_done = 0
        self.standby_since_s = 0.0
        self.swap_saw_low = False
        self.reason = ""
        self.slots_freed = 0
        self.seen = False
        self.flew = False
        self.launch_s = 0.0
        self.replaced = False
        """A standby vehicle was released early (predictive hand-over) to take this one's slot."""
        self.lost_since_s = 0.0
        """When the link was last lost (LOST keeps the phase's own timers)."""
        self.cover_ref: tuple[float, float] | None = None
        """(t_s, voltage_v) when this sortie entered COVER: the baseline of its discharge rate."""
        self.obs = Observation(system_id=cfg.system_id, alive=False)
        self.release_reason = ""
        """Why the vehicle is (or last was) RELEASED: one of ``RELEASE_REASONS``."""
        self.mode_owned_s: float | None = None
        """When the station's own mode step last succeeded (None: the station does not own the
        mode now: before it, or while it re-asserts it, or outside the flying phases)."""
        self.armed_seen = False
        """This launch has seen the vehicle armed after its arm step."""
        self.arm_acked_s: float | None = None
        """When this sortie's arm was acknowledged (None: not yet, or skipped: it was armed)."""
        self.rearms = 0
        self.mode_rerequests = 0
        """Mode steps redone this launch after the autopilot's own takeoff-done mode showed."""
        self.fallback_rerequests = 0
        """Mode steps redone this sortie after the autopilot's setpoint-loss fallback showed."""
        self.failsafe_rerequests = 0
        """Mode steps redone this sortie after the autopilot's failsafe held and did not act."""
        self.launch_deferrals = 0
        """Launches of this cycle given back to STANDBY because the arm stayed temporarily rejected."""
        self.launch_not_before_s = -math.inf
        """A deferred launch is not tried again before this (mission time)."""

    @property
    def system_id(self) -> int:
        return self.cfg.system_id

    # ----------------------------------------------------------------- queries
    def airborne(self, settings_tol_m: float) -> bool:
        """Best knowledge of whether the vehicle is in the air."""
        if self.obs.landed is not None:
            return not self.obs.landed
        return self.obs.altitude_m is not None and self.obs.altitude_m > settings_tol_m

    def on_ground(self, settings_tol_m: float) -> bool:
        """Known to be on the ground: its landed state, else its relative altitude."""
        if self.obs.landed is not None:
            return self.obs.landed
        return self.obs.altitude_m is not None and self.obs.altitude_m <= settings_tol_m

    def goal_ned_m(self) -> tuple[float, float] | None:
        """The point a transit or hold phase flies to (None for the laws' own targets)."""
        if self.phase == Phase.TRANSIT_IN:
            return self.cfg.access_ned_m
        if self.phase == Phase.EXIT:
            return self.cfg.access_ned_m if self.exit_leg == "to_access" else self.cfg.base_ned_m
        if self.phase == Phase.LAUNCH:
            return self.cfg.base_ned_m
        return None

    def streaming(self) -> bool:
        """Whether the vehicle must get setpoints: in flight, and during launch from the step its
        launch program streams from."""
        if self.phase in FLYING_PHASES:
            return True
        if self.phase == Phase.LAUNCH and self.launch_streams_from is not None:
            return self.step >= self.steps.index(self.launch_streams_from)
        return False

    def _dist_m(self, point: tuple[float, float]) -> float:
        pos = self.obs.position_ned_m
        return math.inf if pos is None else math.dist(pos, point)

    # ----------------------------------------------------------------- transitions
    def set_phase(self, phase: Phase, now_s: float, reason: str, plan: MissionPlanner,
                  steps: tuple[str, ...] = ()) -> None:
        old = self.resume_phase if self.phase == Phase.LOST else self.phase
        if phase != Phase.LOST and old in FIELD_PHASES and phase not in FIELD_PHASES \
                and not plan.ending:
            self.slots_freed += 1
        plan.event(now_s, "phase", self.system_id, {"from": self.phase.value, "to": phase.value,
                                                    "reason": reason})
        if phase != Phase.LOST:
            self.resume_phase = None
        self.phase, self.phase_since_s, self.reason = phase, now_s, reason
        if phase not in FLYING_PHASES and phase not in (Phase.LAUNCH, Phase.LOST):
            self.mode_owned_s = None  # LAND: the station commands LAND itself; the ground: no mode
        self.start_program(steps, now_s)
        if phase == Phase.STANDBY:
            self.standby_since_s = now_s
        if phase == Phase.COVER and old == Phase.TRANSIT_IN:
            plan.entry_s[self.system_id] = now_s - self.launch_s
            v = self.obs.voltage_v
            self.cover_ref = None if v is None else (now_s, v)
        if phase == Phase.SWAP:  # landed on a depleted pack: a high voltage later is a fresh one
            v = self.obs.voltage_v
            self.swap_saw_low = v is not None and v < plan.settings.charged_voltage_v

    def start_program(self, steps: tuple[str, ...], now_s: float) -> None:
        self.steps, self.step, self.step_since_s = steps, 0, now_s
        self.retry_at_s, self.pending = now_s, None
        if "mode" in steps:
            self.mode_owned_s = None  # owned again once this mode step succeeds

    def launch(self, now_s: float, plan: MissionPlanner, why: str) -> None:
        plan.launches += 1
        self.launch_s, self.replaced, self.cover_ref = now_s, False, None
        self.armed_seen, self.rearms, self.arm_acked_s, self.mode_rerequests = False, 0, None, 0
        self.fallback_rerequests = self.failsafe_rerequests = 0
        plan.event(now_s, "launch", self.system_id, {"why": why, "cycle": self.cycles_done + 1})
        self.set_phase(Phase.LAUNCH, now_s, why, plan, self.launch_steps)

    def go_exit(self, now_s: float, reason: str, plan: MissionPlanner, leg: str) -> None:
        self.exit_leg = leg
        if leg == "to_base":
            plan.dockings_attempted += 1
            plan.event(now_s, "docking_attempted", self.system_id, {"reason": reason})
        if self.phase == Phase.EXIT:  # x_E reached on the way home: only the leg changes
            plan.event(now_s, "exit_leg", self.system_id, {"leg": leg, "reason": reason})
            return
        self.set_phase(Phase.EXIT, now_s, reason, plan)

    def go_land(self, now_s: float, reason: str, plan: MissionPlanner) -> None:
        self.set_phase(Phase.LAND, now_s, reason, plan, LAND_STEPS)

    # ----------------------------------------------------------------- results
    def handle_result(self, result: ActionResult, now_s: float, plan: MissionPlanner) -> None:
        if self.pending is None or result.action_id != self.pending.action_id:
            plan.event(now_s, "stale_result", self.system_id, {"action_id": result.action_id})
            return
        kind = self.pending.kind
        self.pending = None
        if result.ok:
            plan.event(now_s, "action_ok", self.system_id, {"action": kind})
            if kind == "mode":
                self.mode_owned_s = now_s
            elif kind == "arm":
                self.arm_acked_s, self.launch_deferrals = now_s, 0
            self.step, self.step_since_s = self.step + 1, now_s
        elif kind == "arm" and result.temporary and self.phase == Phase.LAUNCH and self.obs.armed is not True \
                and not self.airborne(plan.settings.altitude_tolerance_m) \
                and self.launch_deferrals < MAX_LAUNCH_DEFERRALS:
            # "temporarily rejected" to the end: its pre-arm checks fail for now (PX4 v1.14 SIH
            # measured: EKF2's "High Accelerometer Bias" / "horizontal velocity unstable" for
            # tens of seconds on the ground). Nothing flew: back to STANDBY, its slot freed, to
            # be launched again after LAUNCH_RETRY_S.
            self.launch_deferrals += 1
            plan.event(now_s, "launch_deferred", self.system_id, {"reason": result.reason,
                                                                  "tries": self.launch_deferrals})
            self.launch_not_before_s = now_s + LAUNCH_RETRY_S
            self.set_phase(Phase.STANDBY, now_s, f"launch deferred: {result.reason}", plan)
        elif kind == "takeoff" and result.resent and self.obs.armed is not False:
            # ArduCopter refuses a takeoff once it is in the air: a resent copy (the first one's
            # ack lost) is refused by a vehicle that is climbing, while its landed state may still
            # say ON_GROUND. The climb wait decides (it times out if the vehicle did not take off).
            plan.event(now_s, "takeoff_unconfirmed", self.system_id, {"reason": result.reason})
            self.step, self.step_since_s = self.step + 1, now_s
        else:
            self._fail(now_s, f"{kind} failed: {result.reason}", plan)

    def _fail(self, now_s: float, reason: str, plan: MissionPlanner) -> None:
        """A command definitively failed, or a wait timed out: decide what it means (see the module
        docstring; nothing is retried)."""
        s = plan.settings
        plan.event(now_s, "action_failed", self.system_id, {"reason": reason, "phase": self.phase.value})
        landed_at_disarm = self.steps[self.step] in ("disarm", "disarmed") and self.on_ground(s.altitude_tolerance_m)
        if self.phase == Phase.LAND and not landed_at_disarm:  # never abandon a flying vehicle
            if self.steps[self.step] in WAIT_STEPS:
                self.step -= 1  # a touchdown that did not come: land again
            self.retry_at_s = now_s + s.action_backoff_s
            return
        if self.phase == Phase.LAUNCH and self.steps[self.step] == "takeoff" and self.airborne(s.altitude_tolerance_m):
            self.step, self.step_since_s = self.step + 1, now_s  # it took off: the first ack was lost
            return
        if self.phase == Phase.LAUNCH and self.obs.armed is False and "arm" in self.steps \
                and self.step > self.steps.index("arm") and rearm(self, now_s, reason, plan):
            return
        plan.event(now_s, "fault", self.system_id, {"reason": reason, "phase": self.phase.value})
        if self.phase == Phase.LAUNCH:
            if self.airborne(s.altitude_tolerance_m):
                self.go_land(now_s, f"launch aborted: {reason}", plan)
            else:
                self.set_phase(Phase.FAULTED, now_s, reason, plan, ("disarm",))
        elif self.phase == Phase.LAND:
            self.set_phase(Phase.FAULTED, now_s, f"landed but {reason}", plan)
        elif self.phase in FLYING_PHASES:
            self.go_land(now_s, reason, plan)
        else:  # FAULTED's best-effort disarm: give up quietly
            self.start_program((), now_s)

    # ----------------------------------------------------------------- the tick
    def update(self, now_s: float, obs: Observation | None, plan: MissionPlanner) -> list[Action]:
        if obs is not None:
            self.obs = obs
            self.seen = self.seen or obs.alive
        if not self.obs.alive:
            if self.phase != Phase.LOST and (self.seen or self.phase not in GROUND_PHASES):
                self._enter_lost(now_s, plan)
            return []
        if self.phase == Phase.LOST:
            self._recover(now_s, plan)
        if supervise(self, now_s, plan):
            return []
        if plan.ending and self.phase == Phase.LAUNCH:
            self.go_land(now_s, f"mission ending ({plan.end_reason}): launch aborted", plan)
        actions = self._run_program(now_s, plan)
        if self.pending is None and self.step >= len(self.steps):
            self._advance(now_s, plan)
        return actions

    def _enter_lost(self, now_s: float, plan: MissionPlanner) -> None:
        """Overlay LOST: the phase's timers stay (a swap goes on), actions in flight are void."""
        plan.event(now_s, "lost", self.system_id, {"phase": self.phase.value})
        plan.event(now_s, "phase", self.system_id, {"from": self.phase.value,
                                                    "to": Phase.LOST.value, "reason": "link down"})
        self.resume_phase, self.phase, self.reason = self.phase, Phase.LOST, "link down"
        self.lost_since_s = now_s
        self.pending, self.retry_at_s = None, now_s

    def _recover(self, now_s: float, plan: MissionPlanner) -> None:
        """Back from LOST: resume the previous phase unless the vehicle changed meanwhile."""
        prev = self.resume_phase or Phase.STANDBY
        tol = plan.settings.altitude_tolerance_m
        plan.event(now_s, "recovered", self.system_id, {"phase": prev.value})
        near_base = self._dist_m(self.cfg.base_ned_m) <= self.swap_radius_m
        if prev == Phase.RELEASED:  # still someone else's: supervision decides when it is back
            plan.event(now_s, "phase", self.system_id, {"from": Phase.LOST.value, "to": prev.value,
                                                        "reason": "link back"})
            self.phase, self.resume_phase, self.reason = prev, None, "link back"
        elif prev in GROUND_PHASES:
            if self.obs.armed:
                self.set_phase(Phase.FAULTED, now_s, "armed while lost though it was docked", plan)
            else:  # keep the swap timer and the standby queue position (a swap may reboot it)
                plan.event(now_s, "phase", self.system_id, {"from": Phase.LOST.value,
                                                            "to": prev.value,
                                                            "reason": "link back"})
                self.phase, self.resume_phase, self.reason = prev, None, "link back"
        elif prev in FLYING_PHASES and not self.airborne(tol):
            if near_base:
                self.go_land(now_s, "landed at base while lost", plan)
            else:
                self.set_phase(Phase.FAULTED, now_s, "landed away from base while lost", plan)
        elif prev == Phase.LAUNCH:
            self.set_phase(prev, now_s, "link back: launch resumed", plan, self.launch_steps)
        elif prev == Phase.LAND:
            self.go_land(now_s, "link back: landing resumed", plan)
        else:
            self.set_phase(prev, now_s, "link back: mode re-asserted", plan, ("mode",))

    def handle_reboot(self, now_s: float, plan: MissionPlanner) -> None:
        """Autopilot rebooted: keep the phase, void the action in flight, redo what the phase needs.

        In the air a reboot leaves GUIDED/OFFBOARD for a hold mode: the mode is re-asserted
        (setpoints keep streaming, as PX4 requires). A launch or landing program restarts (its
        steps skip what is already done); a ground phase needs nothing."""
        phase = self.resume_phase if self.phase == Phase.LOST else self.phase
        plan.event(now_s, "reboot", self.system_id, {"phase": phase.value if phase else None})
        if self.phase == Phase.LOST:
            return  # _recover re-asserts the mode when the link comes back
        if self.phase in FLYING_PHASES:
            self.start_program(("mode",), now_s)
            plan.event(now_s, "mode_reasserted", self.system_id, {"phase": self.phase.value})
        elif self.phase == Phase.LAUNCH:
            self.start_program(self.launch_steps, now_s)
        elif self.phase == Phase.LAND:
            self.start_program(LAND_STEPS, now_s)

    def _run_program(self, now_s: float, plan: MissionPlanner) -> list[Action]:
        s = plan.settings
        while self.pending is None and self.step < len(self.steps):
            name = self.steps[self.step]
            if name in WAIT_STEPS:
                if not self._wait_done(name, plan):
                    if now_s - self.step_since_s > s.action_timeout_s:
                        self._fail(now_s, f"{name} not reached in {s.action_timeout_s:g} s", plan)
                    return []
                self.step, self.step_since_s = self.step + 1, now_s
                continue
            if self._skip(name, plan):
                self.step, self.step_since_s = self.step + 1, now_s
                continue
            if now_s < self.retry_at_s:
                return []
            return [self._send(name, now_s, plan)]
        if self.pending is not None and now_s - self.pending.sent_s > s.action_timeout_s:
            kind = self.pending.kind
            self.pending = None
            self._fail(now_s, f"{kind}: no result in {s.action_timeout_s:g} s", plan)
        return []

    def _wait_done(self, name: str, plan: MissionPlanner) -> bool:
        o, tol = self.obs, plan.settings.altitude_tolerance_m
        if name == "climb":  # the autopilot's acceptance radius, in the air (None: the tolerance)
            acc = self.climb_acceptance_m
            return o.altitude_m is not None and o.altitude_m >= self.cfg.altitude_m - (tol if acc is None else acc) \
                and (acc is None or o.landed is not True)
        if name == "touchdown":
            return bool(o.landed) if o.landed is not None else \
                (o.altitude_m is not None and o.altitude_m <= tol)
        return o.armed is False

    def _skip(self, name: str, plan: MissionPlanner) -> bool:
        o = self.obs
        return ((name in ("arm", "hold") and o.armed is True)
                or (name == "hold" and self.airborne(plan.settings.altitude_tolerance_m))
                or (name == "disarm" and o.armed is False)
                or (name == "takeoff" and self.airborne(plan.settings.altitude_tolerance_m))
                or (name == "land" and o.landed is True))

    def _send(self, name: str, now_s: float, plan: MissionPlanner) -> Action:
        aid, sid = plan.next_action_id(), self.system_id
        action: Action
        if name in ("mode", "hold"):
            action = SetMode(sid, GUIDED if name == "mode" else HOLD, aid)
        elif name == "arm":
            action = Arm(sid, aid)
        elif name == "takeoff":
            action = Takeoff(sid, self.cfg.altitude_m, aid)
        elif name == "land":
            action = Land(sid, aid)
        else:
            action = Disarm(sid, aid)
        self.pending = PendingAction(aid, name, now_s)
        plan.event(now_s, "action", sid, {"action": action_kind(action), "action_id": aid})
        return action

    def _advance(self, now_s: float, plan: MissionPlanner) -> None:
        """Phase logic once the step program (if any) has completed."""
        o, ctl, s = self.obs, plan.cfg.control, plan.settings
        arrive = ctl.arrive_radius_m
        low = o.switched_to_docking or (o.v_crit_v is not None and o.voltage_v is not None
                                        and o.voltage_v <= o.v_crit_v)
        if self.phase == Phase.LAUNCH:
            if plan.ending:
                self.go_land(now_s, f"mission ending ({plan.end_reason})", plan)
            else:
                self.flew = True
                self.set_phase(Phase.TRANSIT_IN, now_s, "at altitude", plan)
        elif self.phase == Phase.TRANSIT_IN:
            if plan.ending and plan.end_mode == "land":
                self.go_land(now_s, "shutdown: land in place", plan)
            elif plan.ending or low:
                self.go_exit(now_s, "mission ending" if plan.ending else "low voltage", plan,
                             "to_base")
            elif self._dist_m(self.cfg.access_ned_m) <= arrive:
                self.set_phase(Phase.COVER, now_s, "reached access point", plan)
        elif self.phase == Phase.COVER:
            self._advance_cover(now_s, plan, low)
        elif self.phase == Phase.FAILSAFE:
            if plan.ending and plan.end_mode == "land":
                self.go_land(now_s, "shutdown: land in place", plan)
            elif self._dist_m(self.cfg.access_ned_m) <= arrive:
                self.go_exit(now_s, "fail-safe reached access point", plan, "to_base")
        elif self.phase == Phase.EXIT:
            if plan.ending and plan.end_mode == "land":
                self.go_land(now_s, "shutdown: land in place", plan)
            elif self.exit_leg == "to_access" and self._dist_m(self.cfg.access_ned_m) <= arrive:
                self.go_exit(now_s, "reached access point", plan, "to_base")
            elif self.exit_leg == "to_base" and self._dist_m(self.cfg.base_ned_m) <= arrive:
                self.go_land(now_s, "reached base station", plan)
        elif self.phase == Phase.LAND:
            self._landed(now_s, plan)
        elif self.phase == Phase.SWAP:
            v = o.voltage_v
            if v is not None and v < s.charged_voltage_v:
                self.swap_saw_low = True
            fresh = v is not None and v >= s.charged_voltage_v and (
                self.swap_saw_low or now_s - self.phase_since_s >= s.swap_s)
            if fresh:
                plan.swaps += 1
                plan.event(now_s, "swap", self.system_id, {"voltage_v": v})
                if s.cycles is not None and self.cycles_done >= s.cycles:
                    self.set_phase(Phase.DONE, now_s, f"flew its {self.cycles_done} cycles", plan)
                else:
                    self.set_phase(Phase.STANDBY, now_s, "fresh pack", plan)

    def _advance_cover(self, now_s: float, plan: MissionPlanner, low: bool) -> None:
        o, ctl = self.obs, plan.cfg.control
        if plan.ending:
            if plan.end_mode == "land":
                self.go_land(now_s, "shutdown: land in place", plan)
            else:
                self.go_exit(now_s, f"mission ending ({plan.end_reason})", plan, "to_access")
            return
        if low:
            plan.failsafe_activations += 1
            plan.event(now_s, "failsafe", self.system_id,
                       {"voltage_v": o.voltage_v, "v_crit_v": o.v_crit_v})
            self.set_phase(Phase.FAILSAFE, now_s, "v <= v_crit", plan)
            return
        alpha = o.alpha if o.alpha is not None and math.isfinite(o.alpha) else (
            1.0 if o.voltage_v is None else alpha_of(o.voltage_v, ctl.v_s_v, ctl.gamma_alpha))
        if (alpha < 0.5) != self.returning:
            self.returning = alpha < 0.5
            plan.event(now_s, "returning" if self.returning else "covering", self.system_id,
                       {"alpha": alpha, "voltage_v": o.voltage_v})
        if self.returning and self._dist_m(self.cfg.access_ned_m) <= ctl.arrive_radius_m:
            self.returning = False
            self.go_exit(now_s, "returned to access point", plan, "to_base")

    def _landed(self, now_s: float, plan: MissionPlanner) -> None:
        flew, self.flew = self.flew, False
        self.cycles_done += int(flew)
        if self._dist_m(self.cfg.base_ned_m) <= self.swap_radius_m:
            if flew:
                plan.dockings_succeeded += 1
                plan.event(now_s, "docking_succeeded", self.system_id, {"cycles_done": self.cycles_done})
            self.set_phase(Phase.SWAP, now_s, "landed and disarmed at base", plan)
        else:
            self.set_phase(Phase.DONE, now_s, "landed away from base", plan)

    # ----------------------------------------------------------------- state
    def to_dict(self) -> dict[str, Any]:
        return dump_state(self)

    @classmethod
    def from_dict(cls, cfg: VehicleConfig, launch: LaunchProgram, data: dict[str, Any]) -> VehicleMission:
        vm = cls(cfg, launch)
        restore_state(vm, data)
        return vm
