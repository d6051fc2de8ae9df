"""Fleet YAML for the simulator: origin, vehicles, battery knobs and link faults, validated up front.

```yaml
origin: {lat_deg: 47.3977, lon_deg: 8.5456, alt_m: 0.0}
seed: 1                      # optional, default 1
signing: {key_file: fleet.key, require: true, link_id: 0}   # optional MAVLink 2 signing, all vehicles
defaults:                    # optional; merged under every vehicle (vehicle keys win)
  personality: arducopter
  battery: {capacity_scale: 1.0, voltage_bias_v: 0.0, cell_noise_v: 0.002}
vehicles:
  - system_id: 1             # 1..254, unique
    personality: arducopter  # arducopter | px4
    home: {ned_m: [-1.0, 0.8]}           # or {lat_deg: .., lon_deg: ..}; optional alt_m (default origin's)
    port: 14561              # optional fixed local UDP port (per-vehicle mode); default ephemeral
    battery: {capacity_scale: 0.75, voltage_bias_v: 0.05, cell_noise_v: 0.002}
    faults:
      loss_prob: 0.1
      delay_s: 0.05
      jitter_s: 0.02
      duplicate_prob: 0.0
      reorder_prob: 0.0
      reorder_window_s: 0.2
      blackout_windows_s: [[100.0, 110.0]]   # vehicle time; outgoing telemetry lost
      silent_after_s: null                   # crash / dead radio from then on
      directions: [uplink, downlink]         # which way the random knobs act
    params:                  # optional: any other VehicleParams field, by name; nested dynamics/battery
      takeoff_alt_m: 2.0
      dynamics: {max_speed_xy_m_s: 2.0}
      firmware_params: {FS_GCS_ENABLE: 1, FENCE_ENABLE: 1}   # by the firmware's names, set at boot
```
`signing` (top level, or per vehicle to override): the key file is relative to the YAML's directory
(32 raw bytes, 64 hex digits or a passphrase; refused if group/world readable); a key inline is
refused. Every error is a `FleetConfigError` (a ValueError) whose `field` is the path of the offending key,
e.g. ``vehicles[2].faults.loss_prob``. Homes given in metres are placed by `vehicle_sim.geo` (the
equirectangular tangent plane of docs/DESIGN.md, the ground station's formula; no import of `gcs`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping

import yaml

from vehicle_sim import geo
from vehicle_sim.autopilot.personality import personality_for
from vehicle_sim.faults import Direction, Faults
from vehicle_sim.params import (
    PERSONALITIES,
    BatteryParams,
    DynamicsParams,
    SigningParams,
    VehicleParams,
)
from vehicle_sim.signing import load_key_file

EARTH_RADIUS_M = geo.EARTH_RADIUS_M


class FleetConfigError(ValueError):
    """A fleet config value is invalid; `field` is the path of the offending key."""

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        super().__init__(f"{field}: {message}")


@dataclass(frozen=True)
class Origin:
    """The mission origin: the tangent point of the local NED frame."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0


@dataclass(frozen=True)
class BatterySpec:
    """Per-vehicle battery knobs: a worn pack, a biased sensor, measurement noise (per cell)."""

    capacity_scale: float = 1.0
    voltage_bias_v: float = 0.0
    cell_noise_v: float | None = None  # None: the vehicle's default


@dataclass(frozen=True)
class VehicleSpec:
    """One simulated vehicle as the fleet YAML describes it."""

    system_id: int
    personality: str
    home_lat_deg: float
    home_lon_deg: float
    home_alt_m: float
    home_ned_m: tuple[float, float]
    battery: BatterySpec = field(default_factory=BatterySpec)
    faults: Faults = field(default_factory=Faults)
    port: int | None = None
    vehicle_params: VehicleParams = field(default_factory=VehicleParams)


@dataclass(frozen=True)
class FleetConfig:
    """A whole simulated fleet."""

    origin: Origin
    vehicles: tuple[VehicleSpec, ...]
    seed: int = 1
    source: str = "<memory>"


def ned_to_latlon(north_m: float, east_m: float, origin: Origin) -> tuple[float, float]:
    """Tangent-plane (north, east) in metres from `origin` -> (lat_deg, lon_deg)."""
    return geo.ned_to_latlon(origin.lat_deg, origin.lon_deg, north_m, east_m)


def latlon_to_ned(lat_deg: float, lon_deg: float, origin: Origin) -> tuple[float, float]:
    """(lat_deg, lon_deg) -> tangent-plane (north, east) in metres from `origin`."""
    return geo.latlon_to_ned(origin.lat_deg, origin.lon_deg, lat_deg, lon_deg)


# --------------------------------------------------------------------------- field readers


def _mapping(value: Any, path: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise FleetConfigError(path, f"expected a mapping, got {type(value).__name__}")
    for key in value:
        if not isinstance(key, str):
            raise FleetConfigError(path, f"keys must be strings, got {key!r}")
    return value


def _no_unknown(value: Mapping[str, Any], allowed: set[str], path: str) -> None:
    for key in value:
        if key not in allowed:
            where = f"{path}.{key}" if path else key
            raise FleetConfigError(where, f"unknown key (allowed: {', '.join(sorted(allowed))})")


def _number(value: Any, path: str, *, low: float | None = None, high: float | None = None,
            low_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise FleetConfigError(path, f"expected a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise FleetConfigError(path, f"must be finite, got {value!r}")
    if low is not None and (number <= low if low_open else number < low):
        raise FleetConfigError(path, f"must be {'>' if low_open else '>='} {low:g}, got {value!r}")
    if high is not None and number > high:
        raise FleetConfigError(path, f"must be <= {high:g}, got {value!r}")
    return number


def _integer(value: Any, path: str, *, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise FleetConfigError(path, f"expected an integer, got {value!r}")
    if not low <= value <= high:
        raise FleetConfigError(path, f"must be in [{low}, {high}], got {value!r}")
    return value


def _pair(value: Any, path: str) -> tuple[float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise FleetConfigError(path, f"expected a list of two numbers, got {value!r}")
    return _number(value[0], f"{path}[0]"), _number(value[1], f"{path}[1]")


def _merge(defaults: Mapping[str, Any], own: Mapping[str, Any]) -> dict[str, Any]:
    """Vehicle keys over defaults; nested mappings (battery, faults, params) merged one level."""
    merged: dict[str, Any] = dict(defaults)
    for key, value in own.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
    return merged


# --------------------------------------------------------------------------- sections


def parse_origin(value: Any, path: str = "origin") -> Origin:
    """Validate the `origin` section."""
    section = _mapping(value, path)
    _no_unknown(section, {"lat_deg", "lon_deg", "alt_m"}, path)
    for key in ("lat_deg", "lon_deg"):
        if key not in section:
            raise FleetConfigError(f"{path}.{key}", "required")
    return Origin(
        lat_deg=_number(section["lat_deg"], f"{path}.lat_deg", low=-90.0, high=90.0),
        lon_deg=_number(section["lon_deg"], f"{path}.lon_deg", low=-180.0, high=180.0),
        alt_m=_number(section.get("alt_m", 0.0), f"{path}.alt_m"),
    )


def parse_battery(value: Any, path: str) -> BatterySpec:
    """Validate a `battery` section."""
    section = _mapping(value, path)
    _no_unknown(section, {"capacity_scale", "voltage_bias_v", "cell_noise_v"}, path)
    noise = section.get("cell_noise_v")
    return BatterySpec(
        capacity_scale=_number(section.get("capacity_scale", 1.0), f"{path}.capacity_scale",
                               low=0.0, high=2.0, low_open=True),
        voltage_bias_v=_number(section.get("voltage_bias_v", 0.0), f"{path}.voltage_bias_v",
                               low=-2.0, high=2.0),
        cell_noise_v=None if noise is None else _number(noise, f"{path}.cell_noise_v", low=0.0, high=1.0),
    )


_FAULT_KEYS = {
    "loss_prob", "delay_s", "jitter_s", "duplicate_prob", "reorder_prob", "reorder_window_s",
    "blackout_windows_s", "silent_after_s", "directions",
}


def parse_faults(value: Any, path: str) -> Faults:
    """Validate a `faults` section."""
    section = _mapping(value, path)
    _no_unknown(section, _FAULT_KEYS, path)
    kwargs: dict[str, Any] = {}
    for key in ("loss_prob", "duplicate_prob", "reorder_prob"):
        if key in section:
            kwargs[key] = _number(section[key], f"{path}.{key}", low=0.0, high=1.0)
    for key in ("delay_s", "jitter_s", "reorder_window_s"):
        if key in section:
            kwargs[key] = _number(section[key], f"{path}.{key}", low=0.0)
    windows = section.get("blackout_windows_s", [])
    if not isinstance(windows, list):
        raise FleetConfigError(f"{path}.blackout_windows_s", f"expected a list of [start_s, end_s], got {windows!r}")
    parsed_windows = []
    for index, window in enumerate(windows):
        where = f"{path}.blackout_windows_s[{index}]"
        start_s, end_s = _pair(window, where)
        if end_s <= start_s:
            raise FleetConfigError(where, f"end_s must be > start_s, got {window!r}")
        parsed_windows.append((start_s, end_s))
    kwargs["blackout_windows_s"] = tuple(parsed_windows)
    silent = section.get("silent_after_s")
    if silent is not None:
        kwargs["silent_after_s"] = _number(silent, f"{path}.silent_after_s", low=0.0)
    if "directions" in section:
        raw = section["directions"]
        if not isinstance(raw, list) or not raw:
            raise FleetConfigError(f"{path}.directions", f"expected a non-empty list of uplink/downlink, got {raw!r}")
        directions = set()
        for index, item in enumerate(raw):
            try:
                directions.add(Direction(item))
            except ValueError:
                raise FleetConfigError(f"{path}.directions[{index}]",
                                       f"expected 'uplink' or 'downlink', got {item!r}") from None
        kwargs["directions"] = frozenset(directions)
    return Faults(**kwargs)


_VEHICLE_KEYS = {"system_id", "personality", "home", "port", "battery", "faults", "params", "signing"}


def parse_signing(value: Any, path: str, base_dir: Path) -> SigningParams | None:
    """Validate a `signing` section (null: no signing) and load its key file."""
    if value is None:
        return None
    section = _mapping(value, path)
    if "key" in section:
        raise FleetConfigError(f"{path}.key", "a key is never given inline; put it in a file "
                                              "(chmod 600) and name it with key_file")
    _no_unknown(section, {"key_file", "require", "link_id"}, path)
    key_file = section.get("key_file")
    if not isinstance(key_file, str) or not key_file:
        raise FleetConfigError(f"{path}.key_file", f"required: the path of the key file, got {key_file!r}")
    require = section.get("require", True)
    if not isinstance(require, bool):
        raise FleetConfigError(f"{path}.require", f"expected true or false, got {require!r}")
    link_id = _integer(section.get("link_id", 0), f"{path}.link_id", low=0, high=255)
    file = Path(key_file) if Path(key_file).is_absolute() else base_dir / key_file
    try:
        key = load_key_file(file)
    except ValueError as exc:
        raise FleetConfigError(f"{path}.key_file", str(exc)) from None
    return SigningParams(key=key, require=require, link_id=link_id)


def parse_home(value: Any, path: str, origin: Origin) -> tuple[float, float, float, tuple[float, float]]:
    """Validate a `home` section -> (lat_deg, lon_deg, alt_m, (north_m, east_m))."""
    section = _mapping(value, path)
    _no_unknown(section, {"ned_m", "lat_deg", "lon_deg", "alt_m"}, path)
    alt_m = _number(section.get("alt_m", origin.alt_m), f"{path}.alt_m")
    has_ned = "ned_m" in section
    has_geo = "lat_deg" in section or "lon_deg" in section
    if has_ned == has_geo:
        raise FleetConfigError(path, "give exactly one of ned_m: [north, east] or lat_deg + lon_deg")
    if has_ned:
        ned = _pair(section["ned_m"], f"{path}.ned_m")
        lat_deg, lon_deg = ned_to_latlon(ned[0], ned[1], origin)
        return lat_deg, lon_deg, alt_m, ned
    for key in ("lat_deg", "lon_deg"):
        if key not in section:
            raise FleetConfigError(f"{path}.{key}", "required with a geodetic home")
    lat_deg = _number(section["lat_deg"], f"{path}.lat_deg", low=-90.0, high=90.0)
    lon_deg = _number(section["lon_deg"], f"{path}.lon_deg", low=-180.0, high=180.0)
    return lat_deg, lon_deg, alt_m, latlon_to_ned(lat_deg, lon_deg, origin)


def parse_vehicle(value: Any, path: str, origin: Origin, base_dir: Path = Path(".")) -> VehicleSpec:
    """Validate one entry of `vehicles` (defaults already merged in)."""
    section = _mapping(value, path)
    _no_unknown(section, _VEHICLE_KEYS, path)
    if "system_id" not in section:
        raise FleetConfigError(f"{path}.system_id", "required")
    system_id = _integer(section["system_id"], f"{path}.system_id", low=1, high=254)
    personality = section.get("personality", "arducopter")
    if personality not in PERSONALITIES:
        raise FleetConfigError(f"{path}.personality", f"expected one of {', '.join(PERSONALITIES)}, got {personality!r}")
    if "home" not in section:
        raise FleetConfigError(f"{path}.home", "required")
    lat_deg, lon_deg, alt_m, ned = parse_home(section["home"], f"{path}.home", origin)
    port = section.get("port")
    if port is not None:
        port = _integer(port, f"{path}.port", low=1, high=65535)
    battery = parse_battery(section.get("battery", {}), f"{path}.battery")
    vehicle_params = build_vehicle_params(
        system_id, personality, (lat_deg, lon_deg, alt_m), battery,
        _mapping(section.get("params", {}), f"{path}.params"), f"{path}.params")
    if section.get("signing") is not None:
        vehicle_params = replace(vehicle_params, signing=parse_signing(section["signing"], f"{path}.signing", base_dir))
    return VehicleSpec(
        system_id=system_id,
        personality=personality,
        home_lat_deg=lat_deg,
        home_lon_deg=lon_deg,
        home_alt_m=alt_m,
        home_ned_m=ned,
        battery=battery,
        faults=parse_faults(section.get("faults", {}), f"{path}.faults"),
        port=port,
        vehicle_params=vehicle_params,
    )


_OWN_FIELDS = {"system_id", "personality", "home_lat_deg", "home_lon_deg", "home_alt_m", "signing"}


def _dataclass_fields(cls: type) -> set[str]:
    return set(cls.__dataclass_fields__)  # type: ignore[attr-defined]


def build_vehicle_params(system_id: int, personality: str, home: tuple[float, float, float],
                         battery: BatterySpec, extra: Mapping[str, Any], path: str) -> VehicleParams:
    """`VehicleParams` from the validated fleet fields plus the `params` pass-through mapping."""
    allowed = _dataclass_fields(VehicleParams) - _OWN_FIELDS
    _no_unknown(extra, allowed, path)
    kwargs = dict(extra)
    try:
        dynamics = kwargs.pop("dynamics", None)
        if dynamics is not None:
            dyn = _mapping(dynamics, f"{path}.dynamics")
            _no_unknown(dyn, _dataclass_fields(DynamicsParams), f"{path}.dynamics")
            if "wind_ned_m_s" in dyn:
                dyn = {**dyn, "wind_ned_m_s": tuple(dyn["wind_ned_m_s"])}
            kwargs["dynamics"] = DynamicsParams(**dyn)
        battery_extra = dict(_mapping(kwargs.pop("battery", {}), f"{path}.battery"))
        _no_unknown(battery_extra, _dataclass_fields(BatteryParams), f"{path}.battery")
        battery_kwargs: dict[str, Any] = {"capacity_scale": battery.capacity_scale,
                                          "voltage_bias_v": battery.voltage_bias_v}
        if battery.cell_noise_v is not None:
            battery_kwargs["cell_noise_v"] = battery.cell_noise_v
        battery_kwargs.update(battery_extra)
        kwargs["battery"] = BatteryParams(**battery_kwargs)
        if kwargs.get("firmware_params") is not None:
            kwargs["firmware_params"] = _firmware_params(personality, kwargs["firmware_params"], f"{path}.firmware_params")
        if "stream_rates_hz" in kwargs and kwargs["stream_rates_hz"] is not None:
            kwargs["stream_rates_hz"] = {int(k): float(v) for k, v in
                                         _mapping_any(kwargs["stream_rates_hz"], f"{path}.stream_rates_hz").items()}
        return VehicleParams(system_id=system_id, personality=personality, home_lat_deg=home[0],
                             home_lon_deg=home[1], home_alt_m=home[2], **kwargs)
    except FleetConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise FleetConfigError(path, str(exc)) from exc


def _firmware_params(personality: str, value: Any, path: str) -> dict[str, float]:
    """Firmware parameters by name: each one the personality has, with a finite number."""
    spec_of = personality_for(personality).spec
    out: dict[str, float] = {}
    for name, raw in _mapping_any(value, path).items():
        if not isinstance(name, str) or spec_of(name) is None:
            raise FleetConfigError(f"{path}.{name}", f"not a {personality} parameter")
        if isinstance(raw, bool) or not isinstance(raw, (int, float)) or not math.isfinite(raw):
            raise FleetConfigError(f"{path}.{name}", f"expected a finite number, got {raw!r}")
        out[name] = float(raw)
    return out


def _mapping_any(value: Any, path: str) -> Mapping[Any, Any]:
    if not isinstance(value, Mapping):
        raise FleetConfigError(path, f"expected a mapping, got {type(value).__name__}")
    return value


def parse_fleet_config(document: Any, source: str = "<memory>") -> FleetConfig:
    """Validate a parsed fleet document (the YAML's top-level mapping)."""
    top = _mapping(document, "<top level>")
    _no_unknown(top, {"origin", "seed", "defaults", "vehicles", "signing"}, "")
    if "origin" not in top:
        raise FleetConfigError("origin", "required")
    origin = parse_origin(top["origin"])
    seed = _integer(top.get("seed", 1), "seed", low=0, high=2**63 - 1)
    defaults = _mapping(top.get("defaults", {}), "defaults")
    base_dir = Path(source).parent if source != "<memory>" else Path(".")
    if top.get("signing") is not None:
        parse_signing(top["signing"], "signing", base_dir)  # errors name the top-level field
        defaults = {**defaults, "signing": top["signing"]}
    _no_unknown(defaults, _VEHICLE_KEYS - {"system_id", "port", "home"}, "defaults")
    raw_vehicles = top.get("vehicles")
    if not isinstance(raw_vehicles, list) or not raw_vehicles:
        raise FleetConfigError("vehicles", "expected a non-empty list of vehicles")
    vehicles = []
    seen_ids: dict[int, int] = {}
    seen_ports: dict[int, int] = {}
    for index, raw in enumerate(raw_vehicles):
        path = f"vehicles[{index}]"
        vehicle = parse_vehicle(_merge(defaults, _mapping(raw, path)), path, origin, base_dir)
        if vehicle.system_id in seen_ids:
            raise FleetConfigError(f"{path}.system_id",
                                   f"{vehicle.system_id} already used by vehicles[{seen_ids[vehicle.system_id]}]")
        seen_ids[vehicle.system_id] = index
        if vehicle.port is not None:
            if vehicle.port in seen_ports:
                raise FleetConfigError(f"{path}.port", f"{vehicle.port} already used by vehicles[{seen_ports[vehicle.port]}]")
            seen_ports[vehicle.port] = index
        vehicles.append(vehicle)
    return FleetConfig(origin=origin, vehicles=tuple(vehicles), seed=seed, source=source)


def load_fleet_config(path: str | Path) -> FleetConfig:
    """Read and validate a fleet YAML file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise FleetConfigError("<file>", f"cannot read {path}: {exc}") from exc
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise FleetConfigError("<file>", f"{path} is not valid YAML: {exc}") from exc
    return parse_fleet_config(document, source=str(path))
