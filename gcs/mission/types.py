"""Value types of the mission state machine (``gcs.mission``): phases, the results of the actions
it asks the service to execute (the actions themselves are ``gcs.common.actions``, shared with
the MAVLink layer that translates them), the observations it consumes, its events, the per-tick
view the controller reads and what it needs to know of a vehicle's autopilot. Pure data, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from enum import Enum
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from gcs.common.actions import Action, Arm, Disarm, Land, SetMode, Takeoff


class Phase(str, Enum):
    """Per-vehicle mission phase (DESIGN.md, "Mission phases")."""

    STANDBY = "standby"        # docked, waiting to be released
    LAUNCH = "launch"          # mode, arm, take off above x_B
    TRANSIT_IN = "transit_in"  # x_B -> x_E, not a generator
    COVER = "cover"            # generator (continuous law); 'returning' when alpha < 0.5
    FAILSAFE = "failsafe"      # v <= v_crit: docking law to x_E, latched, not a generator
    EXIT = "exit"              # x_E -> x_B (via x_E if it left from inside Q)
    LAND = "land"              # land and disarm at x_B
    SWAP = "swap"              # landed, disarmed: waiting for a fresh pack
    DONE = "done"              # flew its last cycle (or landed away from base): stays docked
    FAULTED = "faulted"        # actions failed on the ground, or an inconsistent state
    LOST = "lost"              # link down: overlays the phase it was in (``resume_phase``)
    RELEASED = "released"      # someone else flies it (override, disarmed in the air, landed away,
    #                            crashed): never commanded until seen disarmed and landed at base


FIELD_PHASES = frozenset({Phase.LAUNCH, Phase.TRANSIT_IN, Phase.COVER, Phase.FAILSAFE})
"""Phases that hold one of the ``field_count`` slots."""
FLYING_PHASES = frozenset({Phase.TRANSIT_IN, Phase.COVER, Phase.FAILSAFE, Phase.EXIT})
GROUND_PHASES = frozenset({Phase.STANDBY, Phase.SWAP, Phase.DONE, Phase.FAULTED})
RELEASE_REASONS = ("override", "disarmed_in_air", "landed_away", "crashed", "failsafe_readback")
"""Why a vehicle is RELEASED (``VehicleMission.release_reason``)."""


ACTION_TYPES: dict[str, type] = {"arm": Arm, "disarm": Disarm, "set_mode": SetMode,
                                 "takeoff": Takeoff, "land": Land}


def action_kind(action: Action) -> str:
    """'arm' | 'disarm' | 'set_mode' | 'takeoff' | 'land'."""
    for kind, cls in ACTION_TYPES.items():
        if isinstance(action, cls):
            return kind
    raise TypeError(f"not an action: {action!r}")


@dataclass(frozen=True)
class ActionResult:
    """What became of an action: ``ok`` (accepted) or failed with ``reason``; ``resent``: the
    command went out more than once (a refusal may answer a copy of one already carried out);
    ``temporary``: the autopilot's last answer was "temporarily rejected" (it may take it later)."""
    action_id: int
    system_id: int
    ok: bool
    reason: str = ""
    resent: bool = False
    temporary: bool = False


@dataclass(frozen=True)
class Observation:
    """What the service knows of one vehicle at ``now_s`` (None = unknown).

    ``switched_to_docking`` and ``v_crit_v`` come from the latest control step; ``alpha`` too
    (if None the machine computes alpha from the voltage). ``landed`` is None while the vehicle
    reported no landed state (the machine then decides from ``altitude_m``). ``guided``: the
    HEARTBEAT's flight mode is the station's own (its autopilot's guided mode), ``mode_name`` that
    mode, ``mode_rx_s`` when that HEARTBEAT arrived (mission time); ``crash_rx_s`` when the latest
    crash report came (``AutopilotProfile.is_crash_report``), ``failsafe_rx_s`` and
    ``failsafe_text`` the latest report of the autopilot's own failsafe (``is_failsafe_report``).
    """
    system_id: int
    alive: bool
    position_ned_m: tuple[float, float] | None = None
    altitude_m: float | None = None
    armed: bool | None = None
    landed: bool | None = None
    voltage_v: float | None = None
    v_crit_v: float | None = None
    alpha: float | None = None
    switched_to_docking: bool = False
    guided: bool | None = None
    mode_name: str = ""
    mode_rx_s: float | None = None
    crash_rx_s: float | None = None
    """When the autopilot last reported a crash (its STATUSTEXT; None: never)."""
    failsafe_rx_s: float | None = None
    """When the autopilot last said its own failsafe took over (its STATUSTEXT; None: never)."""
    failsafe_text: str = ""
    setpoint_gap_s: float | None = None
    """When the station's own setpoint stream to it last stopped for longer than its autopilot's
    setpoint timeout while it flew (the start of the ``setpoint_gap`` invariant's gap; None: never)."""
    prearm_ok: bool | None = None
    """The autopilot says its pre-arm checks pass (None: it does not say, or its profile's launch
    does not wait for it): a vehicle is launched only once this is not False."""


LAUNCH_STEPS = ("mode", "arm", "takeoff", "climb")
"""The steps a launch program is made of: switch to the guided mode, arm, the autopilot's own
takeoff, and the wait until the vehicle is at its altitude."""
OPTIONAL_LAUNCH_STEPS = ("hold",)
"""Steps a launch program may add: "hold", the autopilot's position hold before its arm step."""


def check_launch_program(system_id: int, steps: tuple[str, ...], streams_from: str | None) -> None:
    """ValueError unless ``steps`` orders every :data:`LAUNCH_STEPS` once (plus at most one
    "hold", before "arm") and ``streams_from`` is one of them or None."""
    core = [s for s in steps if s not in OPTIONAL_LAUNCH_STEPS]
    holds = len(steps) - len(core)
    if sorted(core) != sorted(LAUNCH_STEPS) or holds > 1 or (holds and steps.index("hold") > steps.index("arm")) \
            or (streams_from is not None and streams_from not in steps):
        raise ValueError(f"vehicle {system_id}: a launch program orders {LAUNCH_STEPS} (and a 'hold' before "
                         f"'arm') and streams from one of them or none, got {steps} streaming from "
                         f"{streams_from!r}")


class LaunchProgram(Protocol):
    """What the mission needs of a vehicle's autopilot to launch it; the mission never names a
    firmware (``gcs.mavlink.profiles.AutopilotProfile`` is one, passed in by the station).

    ``launch_steps``: the order of :data:`LAUNCH_STEPS` this autopilot needs.
    ``launch_streams_from``: the first of them during which setpoints stream (None: none does).
    Optional attributes the machine reads when present (``gcs.mavlink.profiles``): ``climb_acceptance_m``
    (a climb is done this far below the altitude, in the air; None: the altitude tolerance),
    ``takeoff_done_mode`` (the mode its takeoff ends in by itself: re-requested, not an
    override), ``setpoint_loss_modes`` (the modes it falls back to by itself when the setpoints
    stop: after the station's own setpoint gap, re-requested, not an override), ``return_modes``
    (its own return and landing modes: never fought), ``failsafe_hold_s`` (how long after its
    failsafe report it may hold before it acts) and ``swap_radius_m`` (its default docking radius).
    """

    @property
    def launch_steps(self) -> tuple[str, ...]: ...

    @property
    def launch_streams_from(self) -> str | None: ...


@dataclass(frozen=True)
class MissionEvent:
    """One record for the JSON-lines events log."""
    t_s: float
    kind: str
    system_id: int | None = None
    detail: dict[str, Any] = field(default_factory=dict)

    def to_record(self) -> dict[str, Any]:
        rec: dict[str, Any] = {"t_s": self.t_s, "event": self.kind}
        if self.system_id is not None:
            rec["system_id"] = self.system_id
        rec.update(self.detail)
        return rec


@dataclass(frozen=True)
class ControlView:
    """Per-vehicle masks for one control tick, in config order.

    system_ids : (N,) int. covering : (N,) bool (generators, continuous law). docking : (N,) bool
    (fail-safe docking law to x_E). goal_ned_m : (N, 2) float, the point a transit/hold phase
    flies to, NaN where none. streaming : (N,) bool, vehicles that must get setpoints this tick.
    altitude_m : (N,) float, the altitude to hold.
    """
    system_ids: NDArray[np.int64]
    covering: NDArray[np.bool_]
    docking: NDArray[np.bool_]
    goal_ned_m: NDArray[np.float64]
    streaming: NDArray[np.bool_]
    altitude_m: NDArray[np.float64]


@dataclass
class PendingAction:
    """An action sent and not yet resolved."""
    action_id: int
    kind: str
    sent_s: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def alpha_of(voltage_v: float, v_s_v: float, gamma_alpha: float) -> float:
    """Energy weight alpha(v) = 1 / (1 + exp(-gamma_alpha (v - v_s))) (eq 7, SPEC §3), on one float:
    ``gcs.control.energy.alpha``'s bits (scipy's expit), which the mission layer may not import."""
    z = -gamma_alpha * (voltage_v - v_s_v)
    try:
        return 1.0 / (1.0 + math.exp(z))
    except OverflowError:  # exp(z) beyond the floats: 1 / (1 + inf), as expit gives
        return 0.0
