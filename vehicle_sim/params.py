"""Parameters of one simulated vehicle: dynamics, battery and autopilot settings (frozen dataclasses).

`VehicleParams` is what a runner or a test builds; `DynamicsParams` and `BatteryParams` are the
parts the pure modules (`physics.dynamics`, `physics.battery`) see. Home is the base station: the vehicle
boots landed there, LOCAL_POSITION_NED is relative to it and battery swaps happen within
`swap_radius_m` of it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields

PERSONALITIES = ("arducopter", "px4")

# Calibration of the Tremblay-Dessaint pack to the bundled hover curve
# (gcs/data/lipo3s-hover-discharge.csv): with these values the model reproduces the CSV to ~0.06 mV.
HOVER_POWER_W = 79.3538
CELL_RESISTANCE_OHM = 0.01221


def _require_ints(params: object) -> None:
    """Every field declared ``int`` holds an int (not a bool, not 4.0): the compiled simulator
    (`vehicle_sim.compiled`) refuses anything else where it reads one, so it is refused here, by name."""
    for f in fields(params):  # type: ignore[arg-type]
        value = getattr(params, f.name)
        if f.type == "int" and (isinstance(value, bool) or not isinstance(value, int)):
            raise ValueError(f"{type(params).__name__}.{f.name} must be an integer, got {value!r}")


@dataclass(frozen=True, slots=True)
class DynamicsParams:
    """Multirotor translational dynamics: first-order velocity tracking with limits."""

    time_constant_s: float = 0.4
    max_accel_m_s2: float = 4.0
    max_speed_xy_m_s: float = 5.0
    max_speed_up_m_s: float = 2.5
    max_speed_down_m_s: float = 1.5
    position_gain_1_s: float = 1.0
    max_yaw_rate_rad_s: float = math.radians(90.0)
    wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std_m_s: float = 0.0
    gust_time_constant_s: float = 2.0
    position_noise_m_sqrt_s: float = 0.0
    fall_drag_1_s: float = 0.6

    def __post_init__(self) -> None:
        for name in ("time_constant_s", "max_accel_m_s2", "max_speed_xy_m_s", "max_speed_up_m_s",
                     "max_speed_down_m_s", "position_gain_1_s", "gust_time_constant_s"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"DynamicsParams.{name} must be > 0, got {getattr(self, name)!r}")
        if len(self.wind_ned_m_s) != 3:
            raise ValueError("DynamicsParams.wind_ned_m_s must have 3 components")
        if self.gust_std_m_s < 0.0 or self.position_noise_m_sqrt_s < 0.0:
            raise ValueError("noise levels must be >= 0")


@dataclass(frozen=True, slots=True)
class BatteryParams:
    """Tremblay-Dessaint LiPo pack (SPEC section 5) and the power the airframe draws from it.

    Per cell: v = e0 - k * g * (x + i / q_as) - r * i + a * exp(-b * x), with x = used charge /
    capacity (0 full, 1 empty), g = soc_full / (soc_full - x), q_as the capacity in A*s and i the
    pack current; the pack is `cells` such cells in series and delivers the demanded power, so
    i = P / V_pack.
    """

    cells: int = 3
    capacity_ah: float = 2.1
    capacity_scale: float = 1.0
    e0_v: float = 4.00
    a_v: float = 0.20
    k_v: float = 0.09
    b: float = 14.4
    soc_full: float = 1.13
    cell_resistance_ohm: float = CELL_RESISTANCE_OHM
    voltage_bias_v: float = 0.0
    cell_noise_v: float = 0.0
    quantum_v: float = 0.001
    hover_power_w: float = HOVER_POWER_W
    power_speed_w_s2_m2: float = 2.0
    power_climb_w_s_m: float = 15.0
    power_descent_w_s_m: float = 5.0
    armed_idle_power_w: float = 10.0
    idle_power_w: float = 2.0

    def __post_init__(self) -> None:
        _require_ints(self)
        if self.cells < 1:
            raise ValueError("BatteryParams.cells must be >= 1")
        if not (self.capacity_ah > 0.0 and self.capacity_scale > 0.0):
            raise ValueError("capacity_ah and capacity_scale must be > 0")
        if not self.soc_full > 1.0:
            raise ValueError("soc_full must be > 1 (the model's singularity lies beyond empty)")
        if self.cell_noise_v < 0.0 or self.quantum_v < 0.0:
            raise ValueError("cell_noise_v and quantum_v must be >= 0")

    @property
    def capacity_as(self) -> float:
        """Usable charge of this (possibly worn) pack in A*s."""
        return self.capacity_ah * self.capacity_scale * 3600.0


@dataclass(frozen=True, slots=True)
class SigningParams:
    """MAVLink 2 signing of one vehicle (`vehicle_sim.signing`): the 32-byte secret (never shown
    in a repr), whether unsigned input is refused (`require`), and the link id it signs with."""

    key: bytes = field(repr=False)
    require: bool = True
    link_id: int = 0

    def __post_init__(self) -> None:
        _require_ints(self)
        if not isinstance(self.key, bytes) or len(self.key) != 32:
            raise ValueError("SigningParams.key must be 32 bytes")
        if not 0 <= self.link_id <= 255:
            raise ValueError("SigningParams.link_id must be in 0..255")


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """Everything one `SimVehicle` needs. Units in the names; angles in degrees at the edges.

    `stream_rates_hz` maps MAVLink message ids to the rates streamed after boot (and after a
    reboot) without any request; None selects the personality's default (ArduCopter: nothing but
    the 1 Hz HEARTBEAT; PX4: a modest set, as PX4 streams on its own).
    Failsafe: `low_battery_action` is "none" (default: the ground station decides), "land" or
    "rtl" (BATT_FS_LOW_ACT / COM_LOW_BAT_ACT); the ArduPilot trigger is `low_voltage_v`
    (BATT_LOW_VOLT) held for `low_battery_timer_s`, `critical_voltage_v` (BATT_CRT_VOLT, 0 off as
    in the firmware) likewise, the PX4 one the remaining charge below `critical_remaining_frac`
    (BAT_CRIT_THR; `low_remaining_frac` only warns).
    `ardupilot_stream_buckets` (ArduCopter only): streams start as ArduPilot's deferred-message
    buckets do, the first message of a newly requested rate one interval after the request (a rate
    that already has a bucket joins its ticks), so an arm sent right after asking for
    EXTENDED_SYS_STATE is always acked before the first landed state, as against SITL. Off by
    default: streams of one rate then tick on multiples of their interval, the schedule the ground
    station's own tests were written against (on, its first launch sees BATTERY_STATUS later and
    may pick other vehicles first).
    `firmware_params`: parameters by their firmware name (e.g. {"FS_GCS_ENABLE": 1,
    "FENCE_ENABLE": 1}) set at boot over the defaults, as a SITL `--defaults` file does; a name the
    personality does not have is a ValueError when the vehicle is built.
    `signing`: None (no signing) or the vehicle's key and policy; with it every frame sent is
    signed and, with `require`, unsigned or wrongly signed input and replays are rejected.
    `land_detect_s`: on the ground this long before the autopilot says landed (None: the
    personality's, ArduCopter 2 s, PX4 1 s). `position_fix_s` / `prearm_wait_s` (ArduCopter; 0:
    ready at boot): a boot as real SITL boots, GLOBAL_POSITION_INT at 0/0 (no fix) for
    `position_fix_s` after boot, and until `prearm_wait_s` arming refused (FAILED, "Arm: Need
    Position Estimate") with SYS_STATUS's PREARM_CHECK unhealthy (4.5.4 SITL at 1x: 10 s and 42 s);
    PX4 refuses it TEMPORARILY_REJECTED, "Preflight Fail: horizontal velocity unstable" (v1.14.3
    SIH failed EKF2's checks so for tens of seconds at a time, on the ground between sorties).
    """

    system_id: int = 1
    component_id: int = 1
    personality: str = "arducopter"
    home_lat_deg: float = 47.3977
    home_lon_deg: float = 8.5456
    home_alt_m: float = 0.0
    dynamics: DynamicsParams = field(default_factory=DynamicsParams)
    battery: BatteryParams = field(default_factory=BatteryParams)
    swap_s: float = 25.0
    swap_radius_m: float = 1.5   # the pad the ground crew serves (PX4 SIH lands ~1 m off its target)
    stream_rates_hz: Mapping[int, float] | None = None
    physics_step_s: float = 0.1
    takeoff_alt_m: float = 2.5
    land_speed_m_s: float = 0.5
    rtl_alt_m: float = 15.0
    guided_timeout_s: float = 3.0
    offboard_loss_s: float = 1.0
    offboard_min_rate_hz: float = 2.0
    disarm_delay_s: float = 10.0
    land_detect_s: float | None = None
    position_fix_s: float = 0.0
    prearm_wait_s: float = 0.0
    low_voltage_v: float = 10.5
    critical_voltage_v: float = 0.0
    low_remaining_frac: float = 0.15
    critical_remaining_frac: float = 0.07
    low_battery_timer_s: float = 10.0
    low_battery_action: str = "none"
    gcs_system_id: int = 255
    signing: SigningParams | None = None
    ardupilot_stream_buckets: bool = False
    firmware_params: Mapping[str, float] | None = None

    def __post_init__(self) -> None:
        _require_ints(self)
        if self.personality not in PERSONALITIES:
            raise ValueError(f"personality must be one of {PERSONALITIES}, got {self.personality!r}")
        if not (1 <= self.system_id <= 255 and 0 <= self.component_id <= 255):
            raise ValueError("system_id must be in 1..255 and component_id in 0..255")
        if not -90.0 <= self.home_lat_deg <= 90.0:
            raise ValueError("home_lat_deg out of range")
        if self.swap_s < 0.0 or self.swap_radius_m < 0.0:
            raise ValueError("swap_s and swap_radius_m must be >= 0")
        if not 0.0 < self.physics_step_s <= 0.2:
            raise ValueError("physics_step_s must be in (0, 0.2]")
        if self.low_battery_action not in ("none", "land", "rtl"):
            raise ValueError("low_battery_action must be 'none', 'land' or 'rtl'")
        if self.position_fix_s < 0.0 or self.prearm_wait_s < 0.0 or (self.land_detect_s or 0.0) < 0.0:
            raise ValueError("position_fix_s, prearm_wait_s and land_detect_s must be >= 0")
        if self.offboard_min_rate_hz <= 0.0 or self.offboard_loss_s <= 0.0 or self.guided_timeout_s <= 0.0:
            raise ValueError("offboard/guided timing parameters must be > 0")
