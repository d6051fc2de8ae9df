"""One class per autopilot firmware, holding every quirk the ground side must know to fly it with
velocity setpoints. Everyone else asks a vehicle's profile (``profile_for(kind)``, the kind from
the config); no other module compares firmware names.

==========================  ==================================  ==================================
quirk                       ArduCopter                          PX4
==========================  ==================================  ==================================
guided mode (setpoints fly) GUIDED (custom mode 4)              OFFBOARD (main mode 6, any sub)
MAV_CMD_DO_SET_MODE (176)   p1 = 1 (custom), p2 = custom mode   p1 = 1, p2 = main mode, p3 = sub
MAV_CMD_NAV_TAKEOFF (22)    p7 = altitude above home            p7 = AMSL (home + altitude), p4-p6
                                                                NaN (current yaw and position)
setpoint timeout            3 s (GUID_TIMEOUT: then it brakes,  1 s (COM_OF_LOSS_T: POSCTL until
                            still GUIDED)                       they stream again, COM_OBL_RC_ACT)
launch order                mode, arm, takeoff, climb (GUIDED   hold, arm, takeoff, climb, mode
                            first: its takeoff runs in it)      (AUTO.LOITER first: after a disarm
                                                                it is back in OFFBOARD, where it
                                                                refuses to arm without setpoints;
                                                                AUTO.TAKEOFF, then OFFBOARD)
climb done                  within the mission's altitude       within NAV_MC_ALT_RAD (0.8 m) of
                            tolerance of the altitude           the altitude, in the air (PX4
                                                                ends its takeoff there and goes
                                                                to AUTO.LOITER by itself)
MAV_CMD_NAV_LAND (21)       p5/p6 NaN: lands where it is        p5/p6 NaN: v1.14 lands where it is
                                                                ("Landing at current position")
swap radius (default)       0.5 m                               1.5 m (SIH lands ~1 m off)
setpoints during launch     none (they would end the takeoff)   from the climb on: OFFBOARD is
                                                                refused unless they already stream
==========================  ==================================  ==================================

Both: MAV_CMD_COMPONENT_ARM_DISARM (400) p1 = 1 arm / 0 disarm, p2 = 21196 forces past the checks;
MAV_CMD_NAV_LAND (21) p4 = NaN (keep the yaw), p7 = 0.
Param slots per the MAVLink common message set; ``tests/mavlink/test_mav_profiles.py`` checks each
command of each profile against those definitions.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import ClassVar

from gcs.common.actions import GUIDED, HOLD, Action, Arm, Disarm, Land, SetMode, Takeoff
from gcs.mavlink.autopilots import (
    ARDUCOPTER_MODES,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_TAKEOFF,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    PX4_MODES,
    AutopilotKind,
    Params7,
    mode_name,
    px4_custom_mode,
)
from gcs.mavlink.params import (
    MAV_PARAM_TYPE_INT8,
    MAV_PARAM_TYPE_INT32,
    MAV_PARAM_TYPE_REAL32,
    ParamEncoding,
)

ARM_FORCE_MAGIC = 21196.0
"""COMPONENT_ARM_DISARM p2 that forces arming/disarming past pre-arm checks (both stacks)."""
LAND_HERE: Params7 = (0.0, 0.0, 0.0, math.nan, math.nan, math.nan, 0.0)
"""MAV_CMD_NAV_LAND params: no abort altitude, normal landing, current yaw and position."""


MAV_SEVERITY_CRITICAL = 2
"""STATUSTEXT severities at or below this (EMERGENCY 0, ALERT 1, CRITICAL 2) are the serious ones."""
MAV_STATE_CRITICAL = 5
"""HEARTBEAT.system_status: the system is in a failsafe or emergency mode (MAV_STATE)."""
FAILSAFE_ACTIONS = ("rtl", "land", "none")
"""What a firmware failsafe does, as the config names it."""


@dataclass(frozen=True)
class FailsafeSettings:
    """The autopilot failsafes a mission asks for (``gcs.config``'s ``autopilot_failsafes``).

    ``*_action``: 'rtl' | 'land' | 'none'; ``fence_max_alt_m``: metres above home."""

    gcs_loss_action: str
    gcs_loss_timeout_s: float
    battery_action: str
    battery_low_voltage_v: float
    fence_enabled: bool
    fence_action: str
    fence_max_alt_m: float


@dataclass(frozen=True)
class CommandLong:
    """One COMMAND_LONG to send: the MAV_CMD id and its seven params."""

    command_id: int
    params: Params7


class AutopilotProfile(abc.ABC):
    """What the ground side needs to know to fly one firmware (see the module's table).

    ``guided_mode``: the mode in which SET_POSITION_TARGET_LOCAL_NED velocity setpoints fly.
    ``setpoint_timeout_s``: vehicle time after the last setpoint at which the autopilot stops
    following them on its own.
    ``launch_steps`` / ``launch_streams_from``: the launch program for the mission machine (see
    ``gcs.mission.types.LaunchProgram``): the order of mode, arm, takeoff and climb, and the
    first step from which setpoints stream (None: not during launch). A profile whose
    ``launch_streams_from`` comes before its "mode" step streams setpoints before the mode switch.
    ``hold_mode``: the mode of a launch's "hold" step (None: the profile's launch has none).
    ``climb_acceptance_m``: how far below the altitude a climb counts as done (None: the
    mission's altitude tolerance). ``takeoff_done_mode``: the mode the autopilot enters by itself
    when its takeoff ends (a planned transition, not an override). ``setpoint_loss_modes``: the
    modes it falls back to by itself when the setpoints stop for ``setpoint_timeout_s`` (after
    the station's own gap, a planned transition). ``swap_radius_m``: the default
    distance from the base within which a landing counts as docked (``mission.swap_radius_m``).
    ``return_modes``: the modes in which the autopilot brings the vehicle home or down by itself
    (never fought: an override into one is released even with ``on_override: reassert``).
    ``failsafe_hold_s``: how long after its failsafe report (``is_failsafe_report``) it may hold
    before it acts, a HEARTBEAT's period included (the station waits that long before it judges).
    ``land_at_position``: its NAV_LAND flies to the given lat/lon. ``launch_waits_for_prearm``:
    a launch waits until the autopilot's SYS_STATUS says its pre-arm checks pass (it refuses an
    arm before, and the refusal faults the launch).
    """

    kind: ClassVar[AutopilotKind]
    guided_mode: ClassVar[str]
    setpoint_timeout_s: ClassVar[float]
    launch_steps: ClassVar[tuple[str, ...]]
    launch_streams_from: ClassVar[str | None]
    hold_mode: ClassVar[str | None] = None
    climb_acceptance_m: ClassVar[float | None] = None
    takeoff_done_mode: ClassVar[str | None] = None
    setpoint_loss_modes: ClassVar[tuple[str, ...]] = ()
    return_modes: ClassVar[tuple[str, ...]] = ()
    failsafe_hold_s: ClassVar[float] = 0.0
    swap_radius_m: ClassVar[float] = 0.5
    land_at_position: ClassVar[bool] = False
    launch_waits_for_prearm: ClassVar[bool] = False

    param_encoding: ClassVar[ParamEncoding]

    # ----------------------------------------------------------------- failsafes
    @abc.abstractmethod
    def failsafe_params(self, settings: FailsafeSettings) -> dict[str, float]:
        """The firmware parameters (name -> value) that arm the failsafes ``settings`` asks for."""

    cells_param: ClassVar[str | None] = None
    """The parameter that holds the pack's cell count, read before the per-cell ones are set."""

    def failsafe_per_cell_params(self, settings: FailsafeSettings) -> dict[str, float]:
        """Parameters set per cell (name -> pack value, divided by the ``cells_param`` read)."""
        return {}

    # ----------------------------------------------------------------- modes
    @abc.abstractmethod
    def mode_number(self, name: str) -> int:
        """HEARTBEAT.custom_mode of the named mode; raises KeyError naming the mode."""

    @abc.abstractmethod
    def set_mode_params(self, name: str) -> Params7:
        """MAV_CMD_DO_SET_MODE (176) params for the named mode."""

    def is_crash_report(self, severity: int, text: str) -> bool:
        """Whether a STATUSTEXT says the autopilot found its vehicle crashed (none by default)."""
        return False

    def is_failsafe_report(self, severity: int, text: str) -> bool:
        """Whether a STATUSTEXT says the autopilot's own failsafe took over (none by default): the
        mode change that follows is the autopilot's, not an operator's."""
        return False

    def is_failsafe_heartbeat(self, armed: bool, system_status: int) -> bool:
        """Whether a HEARTBEAT says the autopilot's own failsafe is in effect (none by default)."""
        return False

    def mode_name(self, custom_mode: int) -> str:
        """Mode name of a HEARTBEAT.custom_mode, or ``"MODE(<n>)"`` when unknown."""
        return mode_name(self.kind, custom_mode)

    def is_guided(self, custom_mode: int) -> bool:
        """Whether a HEARTBEAT.custom_mode is the mode our setpoints fly in (ours; any other mode
        while the station streams is someone else's: a pilot, another GCS, a failsafe)."""
        return self.mode_name(custom_mode) == self.guided_mode

    # ----------------------------------------------------------------- commands
    @abc.abstractmethod
    def takeoff_params(self, altitude_rel_m: float, home_amsl_m: float | None = None) -> Params7:
        """MAV_CMD_NAV_TAKEOFF (22) params to climb to ``altitude_rel_m`` above home."""

    def arm_params(self, arm: bool, force: bool = False) -> Params7:
        """MAV_CMD_COMPONENT_ARM_DISARM (400) params."""
        return (1.0 if arm else 0.0, ARM_FORCE_MAGIC if force else 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def land_params(self, lat_deg: float = math.nan, lon_deg: float = math.nan) -> Params7:
        """MAV_CMD_NAV_LAND (21) params: at (lat_deg, lon_deg) where the firmware takes a position
        (``land_at_position``) and both are finite, else where it is."""
        if not (self.land_at_position and math.isfinite(lat_deg) and math.isfinite(lon_deg)):
            return LAND_HERE
        return (0.0, 0.0, 0.0, math.nan, float(lat_deg), float(lon_deg), 0.0)

    def command_for(self, action: Action, home_amsl_m: float,
                    base_latlon_deg: tuple[float, float] | None = None) -> CommandLong:
        """The COMMAND_LONG that carries out a mission action (``home_amsl_m``: the vehicle's home
        altitude AMSL, for a takeoff that takes AMSL altitudes; ``base_latlon_deg``: where a land
        aims, None: where it is). ValueError for a mode the mission does not know."""
        if isinstance(action, Arm):
            return CommandLong(MAV_CMD_COMPONENT_ARM_DISARM, self.arm_params(True))
        if isinstance(action, Disarm):
            return CommandLong(MAV_CMD_COMPONENT_ARM_DISARM, self.arm_params(False))
        if isinstance(action, SetMode):
            mode = {GUIDED: self.guided_mode, HOLD: self.hold_mode}.get(action.mode)
            if mode is None:
                raise ValueError(f"no {self.kind.value} mode for the mission mode {action.mode!r}")
            return CommandLong(MAV_CMD_DO_SET_MODE, self.set_mode_params(mode))
        if isinstance(action, Takeoff):
            return CommandLong(MAV_CMD_NAV_TAKEOFF, self.takeoff_params(action.altitude_m, home_amsl_m))
        if isinstance(action, Land):
            return CommandLong(MAV_CMD_NAV_LAND, self.land_params(*(base_latlon_deg or (math.nan, math.nan))))
        raise TypeError(f"not an action: {action!r}")


class ArduCopterProfile(AutopilotProfile):
    """ArduCopter: GUIDED before arming, its takeoff in GUIDED, setpoints once it is up."""

    kind = AutopilotKind.ARDUCOPTER
    guided_mode = "GUIDED"
    setpoint_timeout_s = 3.0
    launch_steps = ("mode", "arm", "takeoff", "climb")
    launch_streams_from = None
    return_modes = ("RTL", "SMART_RTL", "AUTO_RTL", "LAND")
    # 4.5.4 SITL refuses arming (FAILED, "Arm: Need Position Estimate") for ~40 s after boot, its
    # SYS_STATUS PREARM_CHECK unhealthy meanwhile; PX4's pre-arm bit depends on the mode it is in
    launch_waits_for_prearm = True
    param_encoding = ParamEncoding({
        "FS_GCS_ENABLE": MAV_PARAM_TYPE_INT8, "FS_GCS_TIMEOUT": MAV_PARAM_TYPE_REAL32,
        "BATT_LOW_VOLT": MAV_PARAM_TYPE_REAL32, "BATT_FS_LOW_ACT": MAV_PARAM_TYPE_INT8,
        "FENCE_ENABLE": MAV_PARAM_TYPE_INT8, "FENCE_TYPE": MAV_PARAM_TYPE_INT8,
        "FENCE_ACTION": MAV_PARAM_TYPE_INT8, "FENCE_ALT_MAX": MAV_PARAM_TYPE_REAL32,
    }, bytewise_ints=False)
    _GCS_ACTION: ClassVar[Mapping[str, float]] = {"rtl": 1.0, "land": 5.0, "none": 0.0}  # FS_GCS_ENABLE: 1 RTL, 5 Land
    _BATT_ACTION: ClassVar[Mapping[str, float]] = {"rtl": 2.0, "land": 1.0, "none": 0.0}  # BATT_FS_LOW_ACT: 1 Land, 2 RTL
    # FENCE_ACTION: 0 report, 1 RTL or Land, 2 Land
    _FENCE_ACTION: ClassVar[Mapping[str, float]] = {"rtl": 1.0, "land": 2.0, "none": 0.0}
    FENCE_TYPE_ALT_POLYGON = 5.0                              # bits: 1 max altitude, 4 polygon

    def failsafe_params(self, settings: FailsafeSettings) -> dict[str, float]:
        """FS_GCS_*, BATT_LOW_VOLT / BATT_FS_LOW_ACT (BATT_LOW_TIMER keeps its default), FENCE_*."""
        out = {"FS_GCS_ENABLE": self._GCS_ACTION[settings.gcs_loss_action],
               "FS_GCS_TIMEOUT": float(settings.gcs_loss_timeout_s),
               "BATT_LOW_VOLT": float(settings.battery_low_voltage_v),
               "BATT_FS_LOW_ACT": self._BATT_ACTION[settings.battery_action]}
        if settings.fence_enabled:
            out.update({"FENCE_ENABLE": 1.0, "FENCE_TYPE": self.FENCE_TYPE_ALT_POLYGON,
                        "FENCE_ACTION": self._FENCE_ACTION[settings.fence_action],
                        "FENCE_ALT_MAX": float(settings.fence_max_alt_m)})
        return out

    def is_crash_report(self, severity: int, text: str) -> bool:
        """ArduCopter's crash check: "Crash: Disarming" at MAV_SEVERITY_EMERGENCY (crash_check.cpp);
        any "Crash: " report at CRITICAL or worse."""
        return severity <= MAV_SEVERITY_CRITICAL and text.startswith("Crash: ")

    def mode_number(self, name: str) -> int:
        key = name.upper()
        if key not in ARDUCOPTER_MODES:
            raise KeyError(f"unknown ArduCopter mode {name!r}")
        return ARDUCOPTER_MODES[key]

    def set_mode_params(self, name: str) -> Params7:
        return (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(self.mode_number(name)), 0.0, 0.0, 0.0, 0.0, 0.0)

    def takeoff_params(self, altitude_rel_m: float, home_amsl_m: float | None = None) -> Params7:
        """p7 is relative to home: ``home_amsl_m`` is not needed."""
        return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, float(altitude_rel_m))


class PX4Profile(AutopilotProfile):
    """PX4: AUTO.LOITER, arm, AUTO.TAKEOFF, setpoints streaming, then OFFBOARD."""

    kind = AutopilotKind.PX4
    guided_mode = "OFFBOARD"
    setpoint_timeout_s = 1.0
    launch_steps = ("hold", "arm", "takeoff", "climb", "mode")
    launch_streams_from = "climb"
    hold_mode = "LOITER"
    climb_acceptance_m = 0.8            # NAV_MC_ALT_RAD (v1.14 default)
    takeoff_done_mode = "LOITER"        # commander: AUTO.TAKEOFF done -> AUTO.LOITER
    # COM_OBL_RC_ACT 0 (v1.14 default): offboard lost -> Position mode, else Altitude, else
    # Stabilized (failsafe/framework.cpp); back in OFFBOARD once setpoints stream again
    setpoint_loss_modes = ("POSCTL", "ALTCTL", "STABILIZED")
    return_modes = ("RTL", "LAND", "PRECLAND")
    failsafe_hold_s = 8.0               # COM_FAIL_ACT_T 5 s (v1.14 default) + a 1 Hz HEARTBEAT + margin
    swap_radius_m = 1.5                 # SIH lands 0.85-1.1 m from where it was told
    land_at_position = False            # v1.14 Commander ignores NAV_LAND's lat/lon
    param_encoding = ParamEncoding({
        "NAV_DLL_ACT": MAV_PARAM_TYPE_INT32, "COM_DL_LOSS_T": MAV_PARAM_TYPE_INT32,
        "COM_LOW_BAT_ACT": MAV_PARAM_TYPE_INT32, "GF_ACTION": MAV_PARAM_TYPE_INT32,
        "GF_MAX_VER_DIST": MAV_PARAM_TYPE_REAL32, "BAT1_N_CELLS": MAV_PARAM_TYPE_INT32,
        "BAT1_V_EMPTY": MAV_PARAM_TYPE_REAL32,
    }, bytewise_ints=True)
    cells_param = "BAT1_N_CELLS"
    _GCS_ACTION: ClassVar[Mapping[str, float]] = {"rtl": 2.0, "land": 3.0, "none": 0.0}  # NAV_DLL_ACT: 2 Return, 3 Land
    _BATT_ACTION: ClassVar[Mapping[str, float]] = {"rtl": 3.0, "land": 2.0, "none": 0.0}  # COM_LOW_BAT_ACT: 2 Land, 3 Return
    # GF_ACTION: 1 warning, 3 Return, 5 Land
    _FENCE_ACTION: ClassVar[Mapping[str, float]] = {"rtl": 3.0, "land": 5.0, "none": 1.0}

    def failsafe_params(self, settings: FailsafeSettings) -> dict[str, float]:
        """NAV_DLL_ACT / COM_DL_LOSS_T (whole seconds, an INT32), COM_LOW_BAT_ACT, GF_*.

        PX4 triggers its battery failsafe on the estimated charge (BAT_CRIT_THR), not on a voltage;
        the charge estimate's empty voltage is BAT1_V_EMPTY, per cell: ``failsafe_per_cell_params``."""
        out = {"NAV_DLL_ACT": self._GCS_ACTION[settings.gcs_loss_action],
               "COM_DL_LOSS_T": float(max(1, math.ceil(settings.gcs_loss_timeout_s))),
               "COM_LOW_BAT_ACT": self._BATT_ACTION[settings.battery_action]}
        if settings.fence_enabled:
            out.update({"GF_ACTION": self._FENCE_ACTION[settings.fence_action],
                        "GF_MAX_VER_DIST": float(settings.fence_max_alt_m)})
        return out

    def failsafe_per_cell_params(self, settings: FailsafeSettings) -> dict[str, float]:
        """BAT1_V_EMPTY: the battery failsafe's v_empty over the cells of BAT1_N_CELLS."""
        return {"BAT1_V_EMPTY": float(settings.battery_low_voltage_v)}

    def mode_number(self, name: str) -> int:
        key = name.upper()
        if key not in PX4_MODES:
            raise KeyError(f"unknown PX4 mode {name!r}")
        return px4_custom_mode(*PX4_MODES[key])

    def set_mode_params(self, name: str) -> Params7:
        key = name.upper()
        if key not in PX4_MODES:
            raise KeyError(f"unknown PX4 mode {name!r}")
        main, sub = PX4_MODES[key]
        return (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub), 0.0, 0.0, 0.0, 0.0)

    def takeoff_params(self, altitude_rel_m: float, home_amsl_m: float | None = None) -> Params7:
        """p7 is AMSL: without ``home_amsl_m`` it is NaN (PX4 then climbs to MIS_TAKEOFF_ALT)."""
        p7 = math.nan if home_amsl_m is None else home_amsl_m + altitude_rel_m
        return (0.0, 0.0, 0.0, math.nan, math.nan, math.nan, p7)

    def is_failsafe_report(self, severity: int, text: str) -> bool:
        """commander's failsafe framework (failsafe/framework.cpp), CRITICAL: "Failsafe activated,
        entering Hold for N seconds" (COM_FAIL_ACT_T before a Return or Land) or "Failsafe
        activated" (measured on v1.14.3 SIH at a geofence breach: Hold, then Return)."""
        return severity <= MAV_SEVERITY_CRITICAL and text.startswith("Failsafe activated")

    def is_failsafe_heartbeat(self, armed: bool, system_status: int) -> bool:
        """streams/HEARTBEAT.hpp: armed, ``system_status`` is MAV_STATE_CRITICAL while
        vehicle_status.failsafe is set, else ACTIVE (measured on v1.14.3 SIH: CRITICAL from a
        geofence Hold through its Return to the disarm). A second report beside the STATUSTEXT,
        which a lossy link may drop."""
        return armed and system_status == MAV_STATE_CRITICAL


ARDUCOPTER_PROFILE = ArduCopterProfile()
PX4_PROFILE = PX4Profile()
_PROFILES: dict[AutopilotKind, AutopilotProfile] = {
    AutopilotKind.ARDUCOPTER: ARDUCOPTER_PROFILE, AutopilotKind.PX4: PX4_PROFILE}


def profile_for(kind: AutopilotKind) -> AutopilotProfile:
    """The profile of a firmware; ValueError for UNKNOWN (nothing is flown without knowing it)."""
    profile = _PROFILES.get(kind)
    if profile is None:
        raise ValueError(f"no autopilot profile for {kind}")
    return profile
