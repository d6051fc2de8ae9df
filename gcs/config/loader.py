"""Mission config: frozen dataclasses and ``load_config(path)``, which validates everything before
anything flies (schema in docs/DESIGN.md; mission frame NED, points are ``(north_m, east_m)``).

Each failure is a :class:`gcs.errors.ConfigError` naming the dotted field (``vehicles[2].access_ned_m``).
Paths in the file (battery models, density grids, key files) are relative to the config file's
directory. Every file is read here, once (``gcs.config.files``), and what it holds is returned
built (``cfg.region.shape``, ``cfg.density.phi``, ``cfg.vehicles[i].voltage_model``,
``cfg.link.signing.key``): nothing above the config layer opens a file of the mission.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path

import yaml

from gcs.battery.files import voltage_model_from_file_text
from gcs.battery.model import VoltageModel
from gcs.common.errors import ConfigError, GcsError, GeometryError
from gcs.common.geo import GeoOrigin, latlon_to_ned_m
from gcs.config import checks as cc
from gcs.config.connection import parse_address, parse_connection
from gcs.config.failsafes import parse_failsafes
from gcs.config.files import (
    FileRefused,
    SigningKeyError,
    read_density_grid,
    read_signing_key,
    read_text_file,
)
from gcs.config.schema import (
    AUTOPILOTS,
    DENSITY_KINDS,
    HANDOVER_MODES,
    OUTPUT_ERROR_MODES,
    OVERRIDE_MODES,
    SHUTDOWN_MODES,
    ControlConfig,
    DensityConfig,
    GaussianComponent,
    LinkConfig,
    MissionConfig,
    MissionSettings,
    OriginConfig,
    OutputsConfig,
    Point,
    RegionConfig,
    SigningConfig,
    SimConfig,
    SimVehicleConfig,
    VehicleConfig,
)
from gcs.control.density import Density, GaussianMixtureDensity, UniformDensity
from gcs.control.laws import LAWS
from gcs.control.region import ConvexRegion
from gcs.mavlink.autopilots import AutopilotKind

TOP_KEYS = ("mission", "region", "origin", "density", "control", "link", "battery_model",
            "vehicles", "sim", "autopilot_failsafes", "outputs")
REMOVED_KEYS = {
    "mission.action_retries": "the mission no longer retries a failed command: the link resends "
                              "each command up to link.command_retries times (set that instead)",
}
"""Keys that were valid once, with why they are gone: refused, naming the replacement."""


def load_config(path: str | Path) -> MissionConfig:
    """Read and validate a mission YAML file and read, once, every file it names."""
    mapping, base_dir = read_config_mapping(path)
    return parse_config(mapping, base_dir)


def read_config_mapping(path: str | Path) -> tuple[object, Path]:
    """A mission YAML file as parsed, not yet validated, and the directory its paths resolve
    against: for ``parse_config`` after changes (``gcs.config.overrides``)."""
    p = Path(path)
    try:
        text = read_text_file(p)
    except FileRefused as exc:
        raise ConfigError("<file>", f"cannot read config file {p}: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError("<file>", f"{p} is not UTF-8 text: {exc}") from exc
    return _parse_yaml(text, p), p.resolve().parent


MAX_FLOW_DEPTH = 64
"""Deepest nesting of flow brackets (``[``, ``{``) a config file may have (the shipped ones: 2).
PyYAML's scanner is quadratic in it (5 000 ``[`` take 10 s before a RecursionError)."""


def _flow_depth(text: str) -> int:
    """Deepest nesting of ``[``/``{`` in the raw text (brackets in strings count too)."""
    depth = deepest = 0
    for m in re.finditer(r"[\[\]{}]", text):
        depth = depth + 1 if m.group() in "[{" else max(depth - 1, 0)
        deepest = max(deepest, depth)
    return deepest


def _parse_yaml(text: str, p: Path) -> object:
    """The YAML document in ``text``; every parser failure is one ConfigError on ``<file>``."""
    if _flow_depth(text) > MAX_FLOW_DEPTH:
        raise ConfigError("<file>", f"{p} nests brackets deeper than {MAX_FLOW_DEPTH} levels; "
                                    "a mission config is a few levels deep")
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:  # its text spans lines: the problem and where, on one
        mark, problem = getattr(exc, "problem_mark", None), getattr(exc, "problem", None) or str(exc)
        where = "" if mark is None else f" at line {mark.line + 1}, column {mark.column + 1}"
        raise ConfigError("<file>", f"{p} is not valid YAML: {' '.join(str(problem).split())}{where}") from None
    except RecursionError:
        raise ConfigError("<file>", f"{p} nests too deeply to be a mission config") from None
    except ValueError as exc:  # an integer beyond Python's digit limit (4300), and the like
        raise ConfigError("<file>", f"{p} holds a value that cannot be read: {exc}") from None


def parse_config(mapping: object, base_dir: str | Path) -> MissionConfig:
    """Validate a parsed YAML mapping; relative paths resolve against ``base_dir``; the files it
    names are read here, once each."""
    base = Path(base_dir)
    root = cc.Section(mapping, "", TOP_KEYS)
    control = _parse_control(cc.Section(root.raw("control", {}), "control", cc.field_names(ControlConfig)))
    link = _parse_link(cc.Section(root.raw("link", {}), "link", cc.field_names(LinkConfig)), base)
    origin = None
    if root.has("origin"):
        sec = cc.Section(root.raw("origin"), "origin", cc.field_names(OriginConfig))
        origin = OriginConfig(lat_deg=cc.present(sec.number("lat_deg", ge=-90.0, le=90.0)),
                              lon_deg=cc.present(sec.number("lon_deg", ge=-180.0, le=180.0)),
                              alt_m=cc.present(sec.number("alt_m", 0.0)))
    region = _parse_region(cc.Section(root.raw("region"), "region",
                                      ("vertices_ned_m", "vertices_latlon_deg")), origin)
    density = _parse_density(cc.Section(root.raw("density", {}), "density",
                                        ("kind", "floor", "components", "file")), base)
    default_model = _path(root, "battery_model", base, optional=True)
    vehicles = _parse_vehicles(root, base, region.shape, control, link, default_model, origin)
    mission = _parse_mission(_section(root.raw("mission"), "mission", cc.field_names(MissionSettings)),
                             len(vehicles), control, link)
    sim = _parse_sim(root, {v.system_id for v in vehicles})
    failsafes = parse_failsafes(root.raw("autopilot_failsafes", {}), origin is not None,
                                 max(v.altitude_m for v in vehicles))
    out_sec = cc.Section(root.raw("outputs", {}), "outputs", cc.field_names(OutputsConfig))
    outputs = OutputsConfig(on_error=str(out_sec.string("on_error", "continue", choices=OUTPUT_ERROR_MODES)))
    return MissionConfig(mission=mission, region=region, density=density, control=control,
                         link=link, vehicles=vehicles, sim=sim, origin=origin,
                         battery_model=default_model, base_dir=base, autopilot_failsafes=failsafes,
                         outputs=outputs)


# --- sections ----------------------------------------------------------------------------------

def _i(value: int | None) -> int:
    assert value is not None
    return value


def _path(sec: cc.Section, key: str, base: Path, optional: bool = False) -> Path | None:
    value = sec.string(key, None if optional else cc.MISSING, optional=optional)
    if value is None:
        return None
    p = Path(value)
    p = p if p.is_absolute() else base / p
    if not p.exists():  # what is there but not a regular file is refused by the reader
        raise ConfigError(sec.field(key), f"file '{value}' does not exist (looked for {p}; "
                                          "paths are relative to the config file's directory)")
    return p


def _parse_control(sec: cc.Section) -> ControlConfig:
    d = ControlConfig()
    v_s = cc.present(sec.number("v_s_v", d.v_s_v, gt=0.0))
    v_empty = cc.present(sec.number("v_empty_v", d.v_empty_v, gt=0.0))
    if not v_empty < v_s:
        raise ConfigError("control.v_empty_v", f"must be < control.v_s_v ({v_s:g} V), "
                                               f"got {v_empty:g} V")
    return ControlConfig(
        law=str(sec.string("law", d.law, choices=LAWS)),
        gamma=cc.present(sec.number("gamma", d.gamma, gt=0.0)),
        kappa=cc.present(sec.number("kappa", d.kappa, gt=0.0)),
        gamma_alpha=cc.present(sec.number("gamma_alpha", d.gamma_alpha, gt=0.0)),
        eps=cc.present(sec.number("eps", d.eps, gt=0.0)),
        v_s_v=v_s, v_empty_v=v_empty,
        margin_s=cc.present(sec.number("margin_s", d.margin_s, ge=0.0)),
        sensor_radius_m=cc.present(sec.number("sensor_radius_m", d.sensor_radius_m, gt=0.0)),
        arrive_radius_m=cc.present(sec.number("arrive_radius_m", d.arrive_radius_m, gt=0.0)))


def _parse_signing(raw: object, base: Path) -> SigningConfig | None:
    if raw is None:
        return None
    if isinstance(raw, dict) and "key" in raw:
        raise ConfigError("link.signing.key", "a signing key is never given inline in the config: put "
                                              "it in a file readable only by you (chmod 600) and set "
                                              "link.signing.key_file")
    sec = cc.Section(raw, "link.signing", ("key_file", "require", "link_id"))
    key_file = _path(sec, "key_file", base)
    assert key_file is not None
    try:
        key = read_signing_key(key_file)
    except SigningKeyError as exc:
        raise ConfigError("link.signing.key_file", str(exc)) from None
    require = sec.raw("require", True)
    if not isinstance(require, bool):
        raise ConfigError("link.signing.require", f"expected true or false, got {cc.type_name(require)}")
    return SigningConfig(key_file=key_file, key=key, require=require,
                         link_id=_i(sec.integer("link_id", 0, ge=0, le=255)))


def _section(data: object, path: str, allowed: tuple[str, ...]) -> cc.Section:
    """``cc.Section``, refusing the keys of :data:`REMOVED_KEYS` with their reason first."""
    if isinstance(data, Mapping):
        for key in data:
            why = REMOVED_KEYS.get(f"{path}.{key}")
            if why is not None:
                raise ConfigError(f"{path}.{key}", f"removed: {why}")
    return cc.Section(data, path, allowed)


def _parse_link(sec: cc.Section, base: Path) -> LinkConfig:
    d = LinkConfig()
    conn = sec.raw("connection", None)
    return LinkConfig(
        signing=_parse_signing(sec.raw("signing", None), base),
        connection=None if conn is None else cc.check_connection(conn, "link.connection"),
        gcs_system_id=_i(sec.integer("gcs_system_id", d.gcs_system_id, ge=1, le=255)),
        heartbeat_timeout_s=cc.present(sec.number("heartbeat_timeout_s", d.heartbeat_timeout_s, gt=0.0)),
        telemetry_rate_hz=cc.present(sec.number("telemetry_rate_hz", d.telemetry_rate_hz, gt=0.0)),
        command_timeout_s=cc.present(sec.number("command_timeout_s", d.command_timeout_s, gt=0.0)),
        command_retries=_i(sec.integer("command_retries", d.command_retries, ge=0)),
        allow_roaming=sec.flag("allow_roaming", d.allow_roaming),
        position_stale_s=_opt_f(sec.number("position_stale_s", None, ge=0.3, optional=True)),
        voltage_stale_s=cc.present(sec.number("voltage_stale_s", d.voltage_stale_s, gt=0.0)))


def _opt_f(value: float | None) -> float | None:
    return None if value is None else cc.present(value)


def _parse_region(sec: cc.Section, origin: OriginConfig | None) -> RegionConfig:
    has_ned, has_ll = sec.has("vertices_ned_m"), sec.has("vertices_latlon_deg")
    if has_ned == has_ll:
        raise ConfigError("region", "give exactly one of vertices_ned_m or vertices_latlon_deg")
    if has_ned:
        ned = sec.points("vertices_ned_m")
        return RegionConfig(vertices_ned_m=ned, shape=_make_region(ned, "region.vertices_ned_m"))
    latlon = sec.points("vertices_latlon_deg")
    if origin is None:
        raise ConfigError("origin", "required when region.vertices_latlon_deg is given "
                                    "(the tangent point of the mission frame)")
    for i, (lat, lon) in enumerate(latlon):
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            raise ConfigError(f"region.vertices_latlon_deg[{i}]",
                              f"expected [lat_deg, lon_deg] in range, got {[lat, lon]}")
    ned = tuple(_project(lat, lon, origin) for lat, lon in latlon)
    return RegionConfig(vertices_ned_m=ned, vertices_latlon_deg=latlon,
                        shape=_make_region(ned, "region.vertices_latlon_deg"))


def _project(lat_deg: float, lon_deg: float, origin: OriginConfig) -> Point:
    """(north_m, east_m) of a geodetic point in the mission frame (``gcs.common.geo``)."""
    ned = latlon_to_ned_m(lat_deg, lon_deg, GeoOrigin(lat_deg=origin.lat_deg, lon_deg=origin.lon_deg))
    return (float(ned[0]), float(ned[1]))


def _make_region(vertices_ned_m: tuple[Point, ...], field: str) -> ConvexRegion:
    if len(vertices_ned_m) < 3:
        raise ConfigError(field, f"a region needs at least 3 vertices, got {len(vertices_ned_m)}")
    try:
        return ConvexRegion(vertices_ned_m)
    except GeometryError as exc:
        raise ConfigError(field, f"region is not a usable convex polygon: {exc}") from exc


def _parse_density(sec: cc.Section, base: Path) -> DensityConfig:
    kind = str(sec.string("kind", "uniform", choices=DENSITY_KINDS))
    allowed = {"uniform": {"kind"}, "gaussian": {"kind", "floor", "components"},
               "grid": {"kind", "file"}}[kind]
    for key in sec.data:
        if key not in allowed:
            raise ConfigError(sec.field(key), f"not used by density kind '{kind}' "
                                              f"(allowed: {', '.join(sorted(allowed))})")
    if kind == "uniform":
        return DensityConfig(phi=UniformDensity())
    if kind == "grid":
        path = _path(sec, "file", base)
        assert path is not None
        try:
            grid: Density = read_density_grid(path)
        except GcsError as exc:
            raise ConfigError("density.file", f"cannot load density grid {path}: {exc}") from exc
        return DensityConfig(kind="grid", file=path, phi=grid)
    comps_raw = sec.raw("components")
    if not isinstance(comps_raw, list) or not comps_raw:
        raise ConfigError("density.components",
                          f"expected a non-empty list of components, got {comps_raw!r}")
    comps = []
    for i, item in enumerate(comps_raw):
        c = cc.Section(item, f"density.components[{i}]", ("centre_ned_m", "sigma_m", "weight"))
        comps.append(GaussianComponent(centre_ned_m=_pt(c.point("centre_ned_m")),
                                       sigma_m=cc.present(c.number("sigma_m", gt=0.0)),
                                       weight=cc.present(c.number("weight", 1.0, gt=0.0))))
    floor = cc.present(sec.number("floor", 0.0, ge=0.0))
    try:
        phi = GaussianMixtureDensity([c.centre_ned_m for c in comps], [c.sigma_m for c in comps],
                                     [c.weight for c in comps], floor=floor)
    except GeometryError as exc:
        raise ConfigError("density.components", f"density rejected: {exc}") from exc
    return DensityConfig(kind="gaussian", floor=floor, components=tuple(comps), phi=phi)


def _pt(p: Point | None) -> Point:
    assert p is not None
    return p


VEHICLE_KEYS = ("system_id", "base_ned_m", "access_ned_m", "base_latlon_deg",
                "access_latlon_deg", "altitude_m", "speed_limit_m_s", "connection",
                "battery_model", "autopilot", "address")


def _vehicle_point(sec: cc.Section, what: str, origin: OriginConfig | None) -> Point:
    ned, ll = f"{what}_ned_m", f"{what}_latlon_deg"
    if sec.has(ned) == sec.has(ll):
        raise ConfigError(sec.field(ned), f"give exactly one of {ned} or {ll}")
    if sec.has(ned):
        return _pt(sec.point(ned))
    if origin is None:
        raise ConfigError(sec.field(ll), "needs the top-level origin to convert lat/lon")
    lat, lon = _pt(sec.point(ll))
    return _project(lat, lon, origin)


def _parse_vehicles(root: cc.Section, base: Path, region: ConvexRegion, control: ControlConfig,
                    link: LinkConfig, default_model: Path | None,
                    origin: OriginConfig | None) -> tuple[VehicleConfig, ...]:
    raw = root.raw("vehicles")
    if not isinstance(raw, list) or not raw:
        raise ConfigError("vehicles", f"expected a non-empty list of vehicles, got {raw!r}")
    models: dict[Path, VoltageModel] = {}
    out: list[VehicleConfig] = []
    seen_ids: dict[int, str] = {}
    for i, item in enumerate(raw):
        path = f"vehicles[{i}]"
        sec = cc.Section(item, path, VEHICLE_KEYS)
        sysid = _i(sec.integer("system_id", ge=1, le=255))
        if sysid in seen_ids:
            raise ConfigError(sec.field("system_id"),
                              f"duplicate system id {sysid} (also {seen_ids[sysid]}); "
                              "each vehicle needs its own")
        if sysid == link.gcs_system_id:
            raise ConfigError(sec.field("system_id"), f"system id {sysid} is the ground "
                                                      "station's (link.gcs_system_id)")
        seen_ids[sysid] = sec.field("system_id")
        access = _vehicle_point(sec, "access", origin)
        base_pt = _vehicle_point(sec, "base", origin)
        edge = cc.check_access_and_base(region, access, base_pt, path)
        conn_raw = sec.raw("connection", None)
        if conn_raw is None and link.connection is None:
            raise ConfigError(sec.field("connection"),
                              "no connection: set it here or set link.connection for all vehicles")
        conn = link.connection if conn_raw is None else cc.check_connection(
            conn_raw, sec.field("connection"))
        address = _vehicle_address(sec, str(conn))
        model_path = _path(sec, "battery_model", base, optional=True) or default_model
        if model_path is None:
            raise ConfigError(sec.field("battery_model"), "no battery model: set it here or set "
                                                          "the top-level battery_model")
        speed = cc.present(sec.number("speed_limit_m_s", 1.0, gt=0.0))
        if model_path not in models:
            models[model_path] = _load_model(model_path, sec.field("battery_model"))
        vehicle = VehicleConfig(
            system_id=sysid, base_ned_m=base_pt, access_ned_m=access,
            altitude_m=cc.present(sec.number("altitude_m", gt=0.0)), speed_limit_m_s=speed,
            connection=str(conn), battery_model=model_path,
            autopilot=AutopilotKind(sec.string("autopilot", AutopilotKind.ARDUCOPTER.value, choices=AUTOPILOTS)),
            access_edge=edge, address=address, voltage_model=models[model_path])
        cc.check_v_crit(vehicle, models[model_path], control, path)
        out.append(vehicle)
    cc.check_fleet_geometry(out, control.arrive_radius_m)
    cc.check_connections_consistent(
        ([("link.connection", link.connection)] if link.connection else [])
        + [(f"vehicles[{i}].connection", v.connection) for i, v in enumerate(out)])
    return tuple(out)


def _vehicle_address(sec: cc.Section, connection: str) -> tuple[str, int] | None:
    """The vehicle's pinned source address (None: not pinned); only on a udpin connection."""
    raw = sec.raw("address", None)
    address = None if raw is None else parse_address(raw, sec.field("address"))
    if address is not None and parse_connection(connection).kind != "udpin":
        raise ConfigError(sec.field("address"), f"pins a source on a udpin connection; this vehicle's "
                                                f"connection is '{connection}' (a udpout peer is pinned already)")
    return address


def _load_model(path: Path, field: str) -> VoltageModel:
    try:
        return voltage_model_from_file_text(read_text_file(path), path)
    except (GcsError, ValueError, KeyError, TypeError, RecursionError) as exc:
        raise ConfigError(field, f"battery model {path} does not load: {exc}") from exc


def _parse_mission(sec: cc.Section, n_vehicles: int, control: ControlConfig, link: LinkConfig) -> MissionSettings:
    d = MissionSettings(duration_s=None, cycles=None, field_count=n_vehicles)
    duration = sec.number("duration_s", None, gt=0.0, optional=True)
    cycles = sec.integer("cycles", None, ge=1, optional=True)
    if duration is None and cycles is None:
        raise ConfigError("mission", "set mission.cycles or mission.duration_s (or both); "
                                     "a mission needs an end")
    field_count = _i(sec.integer("field_count", n_vehicles, ge=1))
    if field_count > n_vehicles:
        raise ConfigError("mission.field_count", f"must be <= the number of vehicles "
                                                 f"({n_vehicles}), got {field_count}")
    charged = cc.present(sec.number("charged_voltage_v", d.charged_voltage_v, gt=0.0))
    if not charged > control.v_s_v:
        raise ConfigError("mission.charged_voltage_v", f"must be > control.v_s_v "
                                                       f"({control.v_s_v:g} V), got {charged:g} V")
    return MissionSettings(
        duration_s=duration, cycles=cycles, field_count=field_count,
        control_rate_hz=cc.present(sec.number("control_rate_hz", d.control_rate_hz, gt=0.0)),
        launch_interval_s=cc.present(sec.number("launch_interval_s", d.launch_interval_s, ge=0.0)),
        swap_s=cc.present(sec.number("swap_s", d.swap_s, ge=0.0)),
        charged_voltage_v=charged,
        altitude_tolerance_m=cc.present(sec.number("altitude_tolerance_m", d.altitude_tolerance_m,
                                           gt=0.0)),
        action_backoff_s=cc.present(sec.number("action_backoff_s", d.action_backoff_s, ge=0.0)),
        action_timeout_s=_action_timeout_s(sec, d.action_timeout_s, link),
        shutdown=str(sec.string("shutdown", d.shutdown, choices=SHUTDOWN_MODES)),
        handover=str(sec.string("handover", d.handover, choices=HANDOVER_MODES)),
        on_override=str(sec.string("on_override", d.on_override, choices=OVERRIDE_MODES)),
        swap_radius_m=sec.number("swap_radius_m", None, gt=0.0, le=50.0, optional=True))


def _action_timeout_s(sec: cc.Section, default: float, link: LinkConfig) -> float:
    """The mission's bound on an action without a result: beyond the link's last resend of it."""
    timeout_s = cc.present(sec.number("action_timeout_s", default, gt=0.0))
    sends = 1 + link.command_retries
    if not timeout_s > sends * link.command_timeout_s:
        raise ConfigError(sec.field("action_timeout_s"), f"must be > the link's {sends} sends x "
                          f"link.command_timeout_s {link.command_timeout_s:g} s (the mission waits for "
                          f"the link's verdict), got {timeout_s:g} s")
    return timeout_s


def _parse_sim(root: cc.Section, system_ids: set[int]) -> SimConfig:
    sec = cc.Section(root.raw("sim", {}), "sim", ("speedup", "seed", "vehicles"))
    per: dict[int, SimVehicleConfig] = {}
    raw = sec.raw("vehicles", {}) or {}
    if not isinstance(raw, Mapping):
        raise ConfigError("sim.vehicles", f"expected a mapping system_id -> settings, got "
                                          f"{cc.type_name(raw)}")
    for key, item in raw.items():
        path = f"sim.vehicles.{key}"
        sysid = cc.check_integer(key, path)
        if sysid not in system_ids:
            raise ConfigError(path, f"no vehicle has system id {sysid} "
                                    f"(known: {sorted(system_ids)})")
        v = cc.Section(item, path, ("capacity_scale", "voltage_bias_v"))
        per[sysid] = SimVehicleConfig(capacity_scale=cc.present(v.number("capacity_scale", 1.0, gt=0.0)),
                                      voltage_bias_v=cc.present(v.number("voltage_bias_v", 0.0)))
    return SimConfig(speedup=cc.present(sec.number("speedup", 1.0, gt=0.0)),
                     seed=_i(sec.integer("seed", 0)), vehicles=per)
