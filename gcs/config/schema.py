"""The mission config as frozen dataclasses (schema in docs/DESIGN.md; mission frame NED,
points are ``(north_m, east_m)``). Built and validated by ``gcs.config.loader``.

Resolved: besides what the file says, a config carries what the rest of the ground station
uses, built once by the loader from the files it names, so that nothing above reads a file:
``cfg.region.shape`` (the ``ConvexRegion``), ``cfg.density.phi`` (the density object),
``cfg.vehicles[i].voltage_model`` (each vehicle's ``VoltageModel``; vehicles naming one file share
one object) and ``cfg.link.signing.key`` (the ``SigningKey``). The paths stay as provenance."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

from gcs.mavlink.autopilots import AutopilotKind

if TYPE_CHECKING:
    from gcs.battery.model import VoltageModel
    from gcs.control.density import Density
    from gcs.control.region import ConvexRegion
    from gcs.mavlink.signing import SigningKey

AUTOPILOTS = tuple(k.value for k in AutopilotKind if k is not AutopilotKind.UNKNOWN)
"""The config's spellings of ``vehicles[].autopilot`` ("arducopter", "px4")."""
DENSITY_KINDS = ("uniform", "gaussian", "grid")
SHUTDOWN_MODES = ("return", "land")
HANDOVER_MODES = ("reactive", "predictive")
OVERRIDE_MODES = ("release", "reassert")
OUTPUT_ERROR_MODES = ("continue", "return")
Point = tuple[float, float]


@dataclass(frozen=True)
class MissionSettings:
    """Mission timing and the scheduler: at most ``field_count`` vehicles in the field.

    ``handover``: 'reactive' (the paper: a standby vehicle is released when a returning one
    reaches its access point) or 'predictive' (released early, from the battery model, so that it
    enters Q as the returning one starts to leave; see ``gcs.mission``).

    Commands are resent by the link only (``link.command_retries``); ``action_backoff_s`` is how
    long the mission waits before it sends a new land to a vehicle in the air whose landing
    failed; ``action_timeout_s`` bounds every wait (climb, touchdown, disarm) and every action
    without a result.

    ``on_override``: what the station does when a vehicle it flies shows a flight mode it did not
    command (an RC switch, another GCS, an unreported autopilot failsafe): 'release' it (it leaves the
    partition and is not commanded again until it is back at its base) or 'reassert' its mode. The
    autopilot's own failsafe (PX4's "Failsafe activated") and its return or land modes are never
    fought either way (``gcs.mission.supervision``).

    ``swap_radius_m``: a vehicle landed within this distance (m) of its base is docked; None: the
    largest default of the fleet's autopilot profiles, and at least ``5 * arrive_radius_m``."""
    duration_s: float | None
    cycles: int | None
    field_count: int
    control_rate_hz: float = 10.0
    launch_interval_s: float = 120.0
    swap_s: float = 25.0
    charged_voltage_v: float = 12.0
    altitude_tolerance_m: float = 0.3
    action_backoff_s: float = 2.0
    action_timeout_s: float = 30.0
    shutdown: str = "return"
    handover: str = "reactive"
    on_override: str = "release"
    swap_radius_m: float | None = None


@dataclass(frozen=True)
class OriginConfig:
    """Mission origin (the tangent point of the NED frame)."""
    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0


@dataclass(frozen=True)
class RegionConfig:
    """Q as NED vertices; ``vertices_latlon_deg`` kept when the file gave lat/lon; ``shape`` the
    control core's ``ConvexRegion`` of the vertices."""
    vertices_ned_m: tuple[Point, ...]
    vertices_latlon_deg: tuple[Point, ...] | None = None
    shape: ConvexRegion = field(kw_only=True, repr=False, compare=False)


@dataclass(frozen=True)
class GaussianComponent:
    centre_ned_m: Point
    sigma_m: float
    weight: float


@dataclass(frozen=True)
class DensityConfig:
    """phi on Q: ``uniform``, ``gaussian`` (components + floor) or ``grid`` (a file, read once
    into ``phi``); ``phi`` is the control core's density object."""
    kind: str = "uniform"
    floor: float = 0.0
    components: tuple[GaussianComponent, ...] = ()
    file: Path | None = None
    phi: Density = field(kw_only=True, repr=False, compare=False)


@dataclass(frozen=True)
class ControlConfig:
    """Control-law gains and the energy model's voltages (SPEC §3-§4)."""
    law: str = "lloyd"
    gamma: float = 1.0
    kappa: float = 1.0
    gamma_alpha: float = 10.0
    eps: float = 1.0e-3
    v_s_v: float = 11.0
    v_empty_v: float = 9.9
    margin_s: float = 30.0
    sensor_radius_m: float = 1.0
    arrive_radius_m: float = 0.1


@dataclass(frozen=True)
class SigningConfig:
    """MAVLink 2 signing (``link.signing``): the key file (never a key inline; see
    ``gcs.config.files`` for its formats and the permission check), whether unsigned telemetry
    is refused, and the link id we sign with. ``key`` is read from the file by the loader."""
    key_file: Path
    key: SigningKey = field(repr=False, compare=False)
    require: bool = True
    link_id: int = 0


@dataclass(frozen=True)
class LinkConfig:
    """The shared MAVLink endpoint and link timing; ``signing`` None: frames are not signed.

    ``allow_roaming``: accept a fleet system id from a new source address at any time (vehicles
    whose radio legitimately changes address); by default such messages are ignored and logged
    (``link_roaming_rejected``) unless the vehicle was lost first (``gcs.fleet``)."""
    connection: str | None = None
    gcs_system_id: int = 255
    heartbeat_timeout_s: float = 3.0
    telemetry_rate_hz: float = 10.0
    command_timeout_s: float = 1.0
    command_retries: int = 15
    """How often a command is resent (same COMMAND_LONG, confirmation + 1) after no ack within
    ``command_timeout_s`` or a temporary rejection: at most 1 + this many sends of each, the only
    resends there are (16 by default: as many as the 4 x 4 of the link's and the mission's retries
    before, so that a 30 % lossy link still gets each command through)."""
    signing: SigningConfig | None = None
    allow_roaming: bool = False
    position_stale_s: float | None = None
    """A position older than this (s) is stale: the vehicle is held and leaves the partition
    (None: 3 telemetry periods, at least 0.3 s; see :meth:`position_stale_bound_s`)."""
    voltage_stale_s: float = 5.0
    """A voltage older than this (s) counts as v_crit (the fail-safe switch triggers)."""

    def position_stale_bound_s(self) -> float:
        """``position_stale_s``, or its default: 3 telemetry periods, at least 0.3 s."""
        if self.position_stale_s is not None:
            return self.position_stale_s
        return max(0.3, 3.0 / self.telemetry_rate_hz)


@dataclass(frozen=True)
class VehicleConfig:
    """One vehicle; ``connection`` and ``battery_model`` are resolved (never None);
    ``voltage_model`` is the model read from ``battery_model`` (the path is not read again)."""
    system_id: int
    base_ned_m: Point
    access_ned_m: Point
    altitude_m: float
    speed_limit_m_s: float
    connection: str
    battery_model: Path
    autopilot: AutopilotKind = AutopilotKind.ARDUCOPTER
    access_edge: int = 0
    address: tuple[str, int] | None = None
    """The source (IPv4, port) the vehicle's datagrams come from on its ``udpin`` connection: its
    slot listens to nothing else (None: the source that earns the slot, ``gcs.station.binding``)."""
    voltage_model: VoltageModel = field(kw_only=True, repr=False, compare=False)


@dataclass(frozen=True)
class SimVehicleConfig:
    capacity_scale: float = 1.0
    voltage_bias_v: float = 0.0


@dataclass(frozen=True)
class SimConfig:
    speedup: float = 1.0
    seed: int = 0
    vehicles: Mapping[int, SimVehicleConfig] = field(default_factory=dict)


FAILSAFE_ACTIONS = ("rtl", "land", "none")


@dataclass(frozen=True)
class FailsafeGcsLossConfig:
    """The autopilot's own reaction to losing the station's HEARTBEAT for ``timeout_s``."""
    action: str = "rtl"
    timeout_s: float = 5.0


@dataclass(frozen=True)
class FailsafeBatteryConfig:
    """The autopilot's low-battery failsafe; ``low_voltage_v`` None: ``control.v_empty_v``.

    Default land: the station returns a vehicle at its v_crit, above v_empty; a pack at v_empty
    means that return did not happen, and there is no energy budget left for one."""
    action: str = "land"
    low_voltage_v: float | None = None


@dataclass(frozen=True)
class FailsafeFenceConfig:
    """The geofence: convex hull of Q and the bases grown by ``margin_m``, ceiling ``max_alt_m``
    above home (None: the highest ``vehicles[].altitude_m`` + 3 m). Needs ``origin``."""
    enabled: bool = True
    margin_m: float = 2.0
    action: str = "rtl"
    max_alt_m: float | None = None


@dataclass(frozen=True)
class AutopilotFailsafesConfig:
    """Failsafes the station sets and verifies on every autopilot before its first launch.

    On by default (``autopilot_failsafes: {enabled: false}`` or ``--no-autopilot-failsafes``
    for benches that want none); a resumed mission (``--resume``) sets each vehicle up again on
    the ground, and a vehicle verified before the restart flies on."""
    enabled: bool = True
    gcs_loss: FailsafeGcsLossConfig = field(default_factory=FailsafeGcsLossConfig)
    battery: FailsafeBatteryConfig = field(default_factory=FailsafeBatteryConfig)
    fence: FailsafeFenceConfig = field(default_factory=FailsafeFenceConfig)


@dataclass(frozen=True)
class OutputsConfig:
    """What a write failure of the run's files (events, metrics, tlog, journal: a full disk, an
    I/O error, a read-only filesystem) does: 'continue' (default: one warning, the mission goes
    on, what could not be written is counted) or 'return' (the mission ends as a normal shutdown
    does: every vehicle is sent home)."""
    on_error: str = "continue"


@dataclass(frozen=True)
class MissionConfig:
    mission: MissionSettings
    region: RegionConfig
    density: DensityConfig
    control: ControlConfig
    link: LinkConfig
    vehicles: tuple[VehicleConfig, ...]
    sim: SimConfig
    origin: OriginConfig | None = None
    battery_model: Path | None = None
    base_dir: Path = Path(".")
    autopilot_failsafes: AutopilotFailsafesConfig = field(default_factory=AutopilotFailsafesConfig)
    outputs: OutputsConfig = field(default_factory=OutputsConfig)

    def vehicle(self, system_id: int) -> VehicleConfig:
        """The vehicle with this system id (KeyError if none)."""
        for v in self.vehicles:
            if v.system_id == system_id:
                return v
        raise KeyError(system_id)


def without_autopilot_failsafes(cfg: MissionConfig) -> MissionConfig:
    """The mission with ``autopilot_failsafes.enabled`` false (``--no-autopilot-failsafes``)."""
    return replace(cfg, autopilot_failsafes=replace(cfg.autopilot_failsafes, enabled=False))
