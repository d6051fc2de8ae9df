"""Each autopilot profile's COMMAND_LONG for each mission action, against the MAVLink common message
set as pymavlink ships it (command ids by name, each param slot found by its label in the spec),
decoded from the bytes the codec puts on the wire; and the profiles' other quirks."""

from __future__ import annotations

import math

import pytest
from mav_helpers import ground_decoder
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.common.actions import GUIDED, HOLD, Action, Arm, Disarm, Land, SetMode, Takeoff
from gcs.mavlink.autopilots import MAV_CMD_DO_SET_MODE, MAV_CMD_NAV_LAND, AutopilotKind, px4_custom_mode
from gcs.mavlink.codec import MavlinkCodec
from gcs.mavlink.profiles import (
    ARDUCOPTER_PROFILE,
    PX4_PROFILE,
    ArduCopterProfile,
    AutopilotProfile,
    PX4Profile,
    profile_for,
)
from gcs.mission.types import LAUNCH_STEPS

HOME_AMSL_M = 488.0
NAN = math.nan
ACM_MODE = {name: number for number, name in mavutil.mode_mapping_acm.items()}


def slot(command: str, label: str) -> int:
    """The 1-based param slot of ``command`` whose spec description starts with ``label``."""
    params = mavlink2.enums["MAV_CMD"][getattr(mavlink2, command)].param
    found = [i for i, text in params.items() if text.lower().startswith(label.lower())]
    assert len(found) == 1, (command, label, params)
    return found[0]


def on_the_wire(profile: AutopilotProfile, action: Action) -> tuple[int, list[float]]:
    """(command id, params) of the COMMAND_LONG the codec encodes for the profile's command."""
    command = profile.command_for(action, home_amsl_m=HOME_AMSL_M)
    data = MavlinkCodec().encode_command_long(action.system_id, command.command_id, command.params)
    msg = ground_decoder().decode(bytearray(data))
    assert msg.get_type() == "COMMAND_LONG" and msg.target_system == action.system_id
    return msg.command, [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]


def same(got: list[float], want: list[float]) -> bool:
    return all((math.isnan(g) and math.isnan(w)) or g == w for g, w in zip(got, want, strict=True))


CUSTOM = float(mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
CASES = [
    (ARDUCOPTER_PROFILE, Arm(2, 1), "MAV_CMD_COMPONENT_ARM_DISARM", {"Arm": 1.0}),
    (ARDUCOPTER_PROFILE, Disarm(2, 1), "MAV_CMD_COMPONENT_ARM_DISARM", {"Arm": 0.0}),
    (ARDUCOPTER_PROFILE, SetMode(2, GUIDED, 1), "MAV_CMD_DO_SET_MODE",
     {"Mode flags": CUSTOM, "Custom system-specific mode": float(ACM_MODE["GUIDED"])}),
    (ARDUCOPTER_PROFILE, Takeoff(2, 2.5, 1), "MAV_CMD_NAV_TAKEOFF", {"Altitude": 2.5}),  # above home
    (ARDUCOPTER_PROFILE, Land(2, 1), "MAV_CMD_NAV_LAND", {"Desired yaw": NAN, "Latitude": NAN, "Longitude": NAN}),
    (PX4_PROFILE, Arm(7, 1), "MAV_CMD_COMPONENT_ARM_DISARM", {"Arm": 1.0}),
    (PX4_PROFILE, Disarm(7, 1), "MAV_CMD_COMPONENT_ARM_DISARM", {"Arm": 0.0}),
    (PX4_PROFILE, SetMode(7, GUIDED, 1), "MAV_CMD_DO_SET_MODE",
     {"Mode flags": CUSTOM, "Custom system-specific mode": float(mavutil.px4_map["OFFBOARD"][1]),
      "Custom sub mode": float(mavutil.px4_map["OFFBOARD"][2])}),
    (PX4_PROFILE, Takeoff(7, 2.5, 1), "MAV_CMD_NAV_TAKEOFF",  # AMSL, current yaw and position
     {"Yaw angle": NAN, "Latitude": NAN, "Longitude": NAN, "Altitude": HOME_AMSL_M + 2.5}),
    (PX4_PROFILE, Land(7, 1), "MAV_CMD_NAV_LAND", {"Desired yaw": NAN, "Latitude": NAN, "Longitude": NAN}),
]


@pytest.mark.parametrize(("profile", "action", "command", "by_label"), CASES,
                         ids=[f"{p.kind.value}-{type(a).__name__}" for p, a, _, _ in CASES])
def test_command_long_of_each_action_matches_the_spec(profile: AutopilotProfile, action: Action, command: str,
                                                      by_label: dict[str, float]) -> None:
    command_id, params = on_the_wire(profile, action)
    assert command_id == getattr(mavlink2, command)
    want = [0.0] * 7
    for label, value in by_label.items():
        want[slot(command, label) - 1] = value
    assert same(params, want), (params, want)


def test_mav_cmd_ids_are_the_specs() -> None:
    assert (mavlink2.MAV_CMD_NAV_LAND, mavlink2.MAV_CMD_NAV_TAKEOFF) == (21, 22)
    assert (mavlink2.MAV_CMD_DO_SET_MODE, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM) == (176, 400)
    assert slot("MAV_CMD_NAV_TAKEOFF", "Altitude") == 7 and slot("MAV_CMD_COMPONENT_ARM_DISARM", "Arm") == 1


def test_force_arm_and_other_modes() -> None:
    forced = ARDUCOPTER_PROFILE.arm_params(False, force=True)
    assert forced[slot("MAV_CMD_COMPONENT_ARM_DISARM", "0: arm-disarm") - 1] == 21196.0
    assert "21196" in mavlink2.enums["MAV_CMD"][400].param[2]
    assert PX4_PROFILE.set_mode_params("RTL")[:3] == (CUSTOM, 4.0, 5.0)  # AUTO.RTL
    assert ARDUCOPTER_PROFILE.set_mode_params("rtl")[:2] == (CUSTOM, float(ACM_MODE["RTL"]))
    assert math.isnan(PX4_PROFILE.takeoff_params(2.0)[6])  # no home: PX4's MIS_TAKEOFF_ALT
    with pytest.raises(KeyError, match="FLYAWAY"):
        PX4_PROFILE.set_mode_params("FLYAWAY")
    with pytest.raises(KeyError, match="FLYAWAY"):
        ARDUCOPTER_PROFILE.mode_number("FLYAWAY")
    with pytest.raises(ValueError, match="'loiter'"):
        PX4_PROFILE.command_for(SetMode(7, "loiter", 1), HOME_AMSL_M)


def test_guided_mode_is_ours_and_nothing_else() -> None:
    assert ARDUCOPTER_PROFILE.is_guided(ACM_MODE["GUIDED"])
    assert not any(ARDUCOPTER_PROFILE.is_guided(ACM_MODE[m]) for m in ("LOITER", "RTL", "LAND", "BRAKE"))
    assert PX4_PROFILE.is_guided(px4_custom_mode(6)) and PX4_PROFILE.is_guided(px4_custom_mode(6, 1))
    loiter = px4_custom_mode(*mavutil.px4_map["LOITER"][1:])
    assert not PX4_PROFILE.is_guided(loiter) and not PX4_PROFILE.is_guided(px4_custom_mode(3))  # POSCTL
    assert PX4_PROFILE.mode_name(loiter) == "LOITER" and ARDUCOPTER_PROFILE.mode_name(4) == "GUIDED"


def test_timeouts_and_launch_programs() -> None:
    assert (ARDUCOPTER_PROFILE.guided_mode, ARDUCOPTER_PROFILE.setpoint_timeout_s) == ("GUIDED", 3.0)
    assert (PX4_PROFILE.guided_mode, PX4_PROFILE.setpoint_timeout_s) == ("OFFBOARD", 1.0)
    for profile in (ARDUCOPTER_PROFILE, PX4_PROFILE):
        assert sorted(s for s in profile.launch_steps if s != "hold") == sorted(LAUNCH_STEPS)
    # ArduCopter: GUIDED first, no setpoints while its takeoff runs
    assert ARDUCOPTER_PROFILE.launch_steps[0] == "mode" and ARDUCOPTER_PROFILE.launch_streams_from is None
    # PX4: OFFBOARD last, with setpoints streaming from before the switch
    steps = PX4_PROFILE.launch_steps
    assert steps[-1] == "mode" and PX4_PROFILE.launch_streams_from is not None
    assert steps.index(PX4_PROFILE.launch_streams_from) < steps.index("mode")
    # PX4: AUTO.LOITER before the arm (a disarm left it in OFFBOARD, where it refuses to arm)
    assert steps[0] == "hold" and PX4_PROFILE.hold_mode == "LOITER" and "hold" not in ARDUCOPTER_PROFILE.launch_steps


def test_hold_land_at_base_and_climb_acceptance() -> None:
    hold = PX4_PROFILE.command_for(SetMode(3, HOLD, 1), home_amsl_m=0.0)
    assert hold.command_id == MAV_CMD_DO_SET_MODE and hold.params[:3] == (1.0, 4.0, 3.0)   # AUTO, LOITER
    with pytest.raises(ValueError, match="mission mode 'hold'"):
        ARDUCOPTER_PROFILE.command_for(SetMode(1, HOLD, 1), home_amsl_m=0.0)
    # neither v1.14 nor ArduCopter flies to NAV_LAND's lat/lon: NaN, land where it is
    for profile in (PX4_PROFILE, ARDUCOPTER_PROFILE):
        here = profile.command_for(Land(1, 2), home_amsl_m=0.0, base_latlon_deg=(47.5, 8.25))
        assert here.command_id == MAV_CMD_NAV_LAND and all(math.isnan(x) for x in here.params[3:6])

    class Positioned(PX4Profile):   # a firmware whose NAV_LAND flies to its lat/lon
        land_at_position = True

    land = Positioned().command_for(Land(3, 2), home_amsl_m=0.0, base_latlon_deg=(47.5, 8.25))
    assert land.params[4:6] == (47.5, 8.25) and land.params[6] == 0.0
    assert all(math.isnan(x) for x in Positioned().land_params(math.nan, 8.0)[4:6])
    assert PX4_PROFILE.climb_acceptance_m == 0.8 and ARDUCOPTER_PROFILE.climb_acceptance_m is None
    assert PX4_PROFILE.swap_radius_m > 1.1 > ARDUCOPTER_PROFILE.swap_radius_m   # SIH lands up to 1.1 m off
    takeoff = PX4_PROFILE.command_for(Takeoff(3, 2.0, 3), home_amsl_m=408.5)
    assert takeoff.params[6] == pytest.approx(410.5)              # AMSL: the vehicle's home + 2 m


def test_profile_for_each_kind() -> None:
    assert isinstance(profile_for(AutopilotKind.ARDUCOPTER), ArduCopterProfile)
    assert isinstance(profile_for(AutopilotKind.PX4), PX4Profile)
    assert profile_for(AutopilotKind.PX4) is PX4_PROFILE
    with pytest.raises(ValueError, match="UNKNOWN"):
        profile_for(AutopilotKind.UNKNOWN)
