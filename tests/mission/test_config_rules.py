"""One test per config rule: the error names the field and says what is wrong."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from mission_helpers import CONFIG_DIR, demo_mapping

from gcs.common.errors import ConfigError
from gcs.config.checks import check_connection, segments_cross
from gcs.config.loader import load_config, parse_config

Mut = Callable[[dict[str, Any]], None]


def _set(path: str, value: Any) -> Mut:
    """A mutation that sets a dotted path (``vehicles.0.access_ned_m``) to ``value``."""
    def mut(d: dict[str, Any]) -> None:
        *head, last = path.split(".")
        node: Any = d
        for key in head:
            node = node[int(key)] if key.isdigit() else node.setdefault(key, {})
        node[int(last) if last.isdigit() else last] = value
    return mut


def _del(path: str) -> Mut:
    def mut(d: dict[str, Any]) -> None:
        *head, last = path.split(".")
        node: Any = d
        for key in head:
            node = node[int(key)] if key.isdigit() else node[key]
        del node[int(last) if last.isdigit() else last]
    return mut


def _both(*muts: Mut) -> Mut:
    def mut(d: dict[str, Any]) -> None:
        for m in muts:
            m(d)
    return mut


RULES: list[tuple[str, Mut, str, str]] = [
    ("unknown top key", _set("missoin", {}), "missoin", r"unknown key 'missoin'; did you mean 'mission'"),
    ("unknown nested key", _set("control.gamma_alfa", 1.0), "control.gamma_alfa",
     r"did you mean 'gamma_alpha'"),
    ("unknown vehicle key", _set("vehicles.0.acces_ned_m", [0, 0]), "vehicles[0].acces_ned_m",
     r"did you mean 'access_ned_m'"),
    ("missing system id", _del("vehicles.0.system_id"), "vehicles[0].system_id",
     r"required key is missing"),
    ("missing vehicles", _del("vehicles"), "vehicles", r"required key is missing"),
    ("missing altitude", _del("vehicles.2.altitude_m"), "vehicles[2].altitude_m",
     r"required key is missing"),
    ("bool is not a number", _set("control.gamma", True), "control.gamma",
     r"expected a number, got a boolean"),
    ("string is not a number", _set("control.kappa", "1.0"), "control.kappa",
     r"expected a number, got a string"),
    ("float is not a system id", _set("vehicles.1.system_id", 2.5), "vehicles[1].system_id",
     r"expected an integer, got a number"),
    ("point shape", _set("vehicles.2.access_ned_m", [1.0]), "vehicles[2].access_ned_m",
     r"expected a point \[a, b\]"),
    ("gamma positive", _set("control.gamma", 0.0), "control.gamma", r"must be > 0, got 0"),
    ("kappa positive", _set("control.kappa", -1.0), "control.kappa", r"must be > 0"),
    ("gamma_alpha positive", _set("control.gamma_alpha", 0), "control.gamma_alpha", r"must be > 0"),
    ("eps positive", _set("control.eps", 0.0), "control.eps", r"must be > 0"),
    ("control rate positive", _set("mission.control_rate_hz", 0), "mission.control_rate_hz",
     r"must be > 0"),
    ("telemetry rate positive", _set("link.telemetry_rate_hz", -5), "link.telemetry_rate_hz",
     r"must be > 0"),
    ("speed limit positive", _set("vehicles.0.speed_limit_m_s", 0), "vehicles[0].speed_limit_m_s",
     r"must be > 0"),
    ("v_empty below v_s", _set("control.v_empty_v", 11.0), "control.v_empty_v",
     r"must be < control.v_s_v \(11 V\)"),
    ("law name", _set("control.law", "lloyds"), "control.law",
     r"'lloyds' is not one of paper, shared-gain, lloyd; did you mean 'lloyd'"),
    ("region not convex", _set("region.vertices_ned_m", [[0, 0], [0, 4], [1, 2], [3, 4], [3, 0]]),
     "region.vertices_ned_m", r"not a usable convex polygon"),
    ("region degenerate", _set("region.vertices_ned_m", [[0, 0], [1, 1], [2, 2]]),
     "region.vertices_ned_m", r"not a usable convex polygon"),
    ("region too few vertices", _set("region.vertices_ned_m", [[0, 0], [1, 1]]),
     "region.vertices_ned_m", r"at least 3 vertices"),
    ("region both forms", _set("region.vertices_latlon_deg", [[47.0, 8.0]] * 3), "region",
     r"exactly one of vertices_ned_m or vertices_latlon_deg"),
    ("latlon region needs origin", _both(_del("region.vertices_ned_m"), _del("origin"),
                                         _set("region.vertices_latlon_deg", [[47.0, 8.0]] * 3)),
     "origin", r"required when region.vertices_latlon_deg"),
    ("origin latitude", _set("origin.lat_deg", 91.0), "origin.lat_deg", r"must be <= 90"),
    ("access not on boundary", _set("vehicles.1.access_ned_m", [1.6, 4.5]),
     "vehicles[1].access_ned_m", r"not on the boundary of the region \(it is 0.354 m from it"),
    ("base inside region", _set("vehicles.0.base_ned_m", [0.5, 1.618]), "vehicles[0].base_ned_m",
     r"inside the region or on its boundary"),
    ("base not orthogonal", _set("vehicles.0.base_ned_m", [-1.0, 2.0]), "vehicles[0].base_ned_m",
     r"must be orthogonal to boundary edge \d .* deg off"),
    ("v_crit at access >= v_s", _set("control.margin_s", 900.0), "vehicles[0].battery_model",
     r"v_crit at the access point is \d+\.\d+ V >= control.v_s_v"),
    ("duplicate system id", _set("vehicles.1.system_id", 1), "vehicles[1].system_id",
     r"duplicate system id 1 \(also vehicles\[0\].system_id\)"),
    ("system id of the gcs", _set("vehicles.2.system_id", 255), "vehicles[2].system_id",
     r"ground station's"),
    ("coinciding access points", _both(_set("vehicles.1.access_ned_m", [0.0, 1.65]),
                                       _set("vehicles.1.base_ned_m", [-1.0, 1.65])),
     "vehicles[1].access_ned_m", r"within 0.2 m of vehicles\[0\].access_ned_m"),
    ("bad connection string", _set("vehicles.0.connection", "udp://127.0.0.1:14550"),
     "vehicles[0].connection", r"expected a pymavlink connection string"),
    ("port out of range", _set("link.connection", "udpin:0.0.0.0:70000"), "link.connection",
     r"port 70000 is out of range"),
    ("port bound twice", _set("vehicles.1.connection", "udpin:0.0.0.0:14550"),
     "vehicles[1].connection", r"binds udp port 14550, already bound by 'udpin:127.0.0.1:14550'"),
    ("serial device two bauds", _both(_set("vehicles.0.connection", "/dev/ttyUSB0,57600"),
                                      _set("vehicles.1.connection", "/dev/ttyUSB0,115200")),
     "vehicles[1].connection", r"serial device /dev/ttyUSB0 is opened as"),
    ("no connection at all", _set("link.connection", None), "vehicles[0].connection",
     r"no connection: set it here or set link.connection"),
    ("density kind", _set("density.kind", "gauss"), "density.kind",
     r"'gauss' is not one of uniform, gaussian, grid; did you mean 'gaussian'"),
    ("density key of another kind", _set("density.file", "x.csv"), "density.file",
     r"not used by density kind 'uniform'"),
    ("gaussian needs components", _set("density", {"kind": "gaussian"}), "density.components",
     r"required key is missing"),
    ("gaussian sigma positive", _set("density", {"kind": "gaussian", "components": [
        {"centre_ned_m": [1.0, 1.0], "sigma_m": 0.0}]}), "density.components[0].sigma_m",
     r"must be > 0"),
    ("grid file exists", _set("density", {"kind": "grid", "file": "nope.csv"}), "density.file",
     r"file 'nope.csv' does not exist"),
    ("battery model exists", _set("battery_model", "battery/missing.yaml"), "battery_model",
     r"file 'battery/missing.yaml' does not exist"),
    ("vehicle battery model exists", _set("vehicles.2.battery_model", "nope.yaml"),
     "vehicles[2].battery_model", r"does not exist"),
    ("no battery model at all", _del("battery_model"), "vehicles[0].battery_model",
     r"no battery model"),
    ("an end is required", _set("mission.duration_s", None), "mission",
     r"set mission.cycles or mission.duration_s"),
    ("cycles at least one", _set("mission.cycles", 0), "mission.cycles", r"must be >= 1"),
    ("duration positive", _set("mission.duration_s", 0), "mission.duration_s", r"must be > 0"),
    ("field count <= vehicles", _set("mission.field_count", 4), "mission.field_count",
     r"must be <= the number of vehicles \(3\), got 4"),
    ("launch interval >= 0", _set("mission.launch_interval_s", -1), "mission.launch_interval_s",
     r"must be >= 0"),
    ("charged voltage above v_s", _set("mission.charged_voltage_v", 10.0),
     "mission.charged_voltage_v", r"must be > control.v_s_v"),
    ("shutdown mode", _set("mission.shutdown", "abandon"), "mission.shutdown",
     r"'abandon' is not one of return, land"),
    ("autopilot", _set("vehicles.2.autopilot", "inav"), "vehicles[2].autopilot",
     r"'inav' is not one of arducopter, px4"),
    ("sim vehicle unknown", _set("sim.vehicles.9", {"capacity_scale": 1.0}), "sim.vehicles.9",
     r"no vehicle has system id 9"),
    ("sim vehicle key", _set("sim.vehicles.1", {"capacity": 1.0}), "sim.vehicles.1.capacity",
     r"did you mean 'capacity_scale'"),
]


@pytest.mark.parametrize("name, mutate, field, match", RULES, ids=[r[0] for r in RULES])
def test_config_rule(name: str, mutate: Mut, field: str, match: str) -> None:
    data = demo_mapping()
    mutate(data)
    with pytest.raises(ConfigError, match=match) as info:
        parse_config(data, CONFIG_DIR)
    assert info.value.field == field, f"{name}: {info.value}"


def test_root_must_be_mapping() -> None:
    with pytest.raises(ConfigError, match=r"expected a mapping, got a list"):
        parse_config([1, 2], CONFIG_DIR)


def test_load_config_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"cannot read config file"):
        load_config(tmp_path / "none.yaml")


def test_load_config_bad_yaml(tmp_path: Path) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text("mission: [unclosed\n")
    with pytest.raises(ConfigError, match=r"is not valid YAML"):
        load_config(p)


def test_battery_model_that_does_not_load(tmp_path: Path) -> None:
    (tmp_path / "model.yaml").write_text("kind: polynomial\ndegree: nine\n")
    data = demo_mapping()
    data["battery_model"] = str(tmp_path / "model.yaml")
    with pytest.raises(ConfigError, match=r"battery model .* does not load") as info:
        parse_config(data, CONFIG_DIR)
    assert info.value.field == "vehicles[0].battery_model"


def test_grid_density_file_loads_and_bad_grid_fails(tmp_path: Path) -> None:
    good = tmp_path / "phi.csv"
    good.write_text("# origin_ned_m: -0.5, -0.5\n# cell_m: 1.0\n" + "1,2,3,4,5,6,7\n" * 5)
    data = demo_mapping()
    data["density"] = {"kind": "grid", "file": "phi.csv"}
    data["battery_model"] = str(CONFIG_DIR / "battery" / "lipo3s-hover.yaml")
    cfg = parse_config(data, tmp_path)
    assert cfg.density.file == good
    phi = cfg.density.phi.evaluate([[1.0, 1.0]])
    assert phi.shape == (1,) and phi[0] > 0
    (tmp_path / "phi.csv").write_text("no grid here\n")
    with pytest.raises(ConfigError, match=r"cannot load density grid") as info:
        parse_config(data, tmp_path)
    assert info.value.field == "density.file"


def test_gaussian_density_builds() -> None:
    data = demo_mapping()
    data["density"] = {"kind": "gaussian", "floor": 0.1, "components": [
        {"centre_ned_m": [1.0, 2.0], "sigma_m": 0.5, "weight": 2.0}]}
    cfg = parse_config(data, CONFIG_DIR)
    phi = cfg.density.phi.evaluate([[1.0, 2.0], [3.0, 4.5]])
    assert phi[0] == pytest.approx(2.1) and 0.1 <= phi[1] < phi[0]


def test_latlon_region_is_projected_equirectangular() -> None:
    data = demo_mapping()
    lat0, lon0 = data["origin"]["lat_deg"], data["origin"]["lon_deg"]
    r = 6378137.0
    ned = data["region"].pop("vertices_ned_m")
    data["region"]["vertices_latlon_deg"] = [
        [lat0 + math.degrees(n / r), lon0 + math.degrees(e / (r * math.cos(math.radians(lat0))))]
        for n, e in ned]
    cfg = parse_config(data, CONFIG_DIR)
    for got, want in zip(cfg.region.vertices_ned_m, ned):
        assert got == pytest.approx(want, abs=1e-6)
    assert cfg.region.shape.area_m2 == pytest.approx(4.854 * 3.236, rel=1e-6)


@pytest.mark.parametrize("conn", ["udpin:0.0.0.0:14550", "udpout:127.0.0.1:14551",
                                  "udp:127.0.0.1:14550", "tcp:127.0.0.1:5760",
                                  "tcpin:0.0.0.0:5760", "/dev/ttyUSB0", "/dev/ttyACM0,115200"])
def test_connection_forms_accepted(conn: str) -> None:
    assert check_connection(conn, "link.connection") == conn


def test_shared_connection_string_is_fine() -> None:
    data = demo_mapping()
    for v in data["vehicles"]:
        v["connection"] = "udpin:127.0.0.1:14550"
    cfg = parse_config(data, CONFIG_DIR)
    assert {v.connection for v in cfg.vehicles} == {"udpin:127.0.0.1:14550"}


def test_segments_cross() -> None:
    assert segments_cross((0, 0), (2, 2), (0, 2), (2, 0))
    assert not segments_cross((0, 0), (1, 0), (0, 1), (1, 1))
    assert segments_cross((0, 0), (1, 0), (1, 0), (1, 1))  # touching counts


def test_crossing_paths_at_one_altitude_rejected() -> None:
    from types import SimpleNamespace

    from gcs.config.checks import check_fleet_geometry

    a = SimpleNamespace(base_ned_m=(-1.0, 0.0), access_ned_m=(1.0, 2.0), altitude_m=2.0)
    b = SimpleNamespace(base_ned_m=(-1.0, 2.0), access_ned_m=(1.0, 0.0), altitude_m=2.0)
    with pytest.raises(ConfigError, match=r"path base -> access crosses vehicles\[0\]'s") as info:
        check_fleet_geometry([a, b], 0.1)
    assert info.value.field == "vehicles[1].base_ned_m"
    b.altitude_m = 3.0  # separated in altitude: fine
    check_fleet_geometry([a, b], 0.1)


def test_removed_mission_action_retries_is_refused_naming_its_replacement() -> None:
    data = demo_mapping()
    data["mission"]["action_retries"] = 3
    with pytest.raises(ConfigError, match=r"mission\.action_retries: removed: .*link\.command_retries") as info:
        parse_config(data, CONFIG_DIR)
    assert info.value.field == "mission.action_retries"
    data["mission"].pop("action_retries")
    data["link"] = {**data.get("link", {}), "command_retries": 5}
    data["mission"]["action_backoff_s"] = 4.0  # still a key: the wait before a new land in the air
    cfg = parse_config(data, CONFIG_DIR)
    assert (cfg.link.command_retries, cfg.mission.action_backoff_s) == (5, 4.0)


def test_mission_waits_beyond_the_links_last_resend() -> None:
    data = demo_mapping()
    assert parse_config(data, CONFIG_DIR).mission.action_timeout_s > 16 * 1.0  # the defaults agree
    data["link"] = {**data.get("link", {}), "command_retries": 9, "command_timeout_s": 2.0}
    data["mission"]["action_timeout_s"] = 20.0
    with pytest.raises(ConfigError, match=r"mission\.action_timeout_s: must be > the link's 10 sends x "
                                          r"link\.command_timeout_s 2 s .* got 20 s"):
        parse_config(data, CONFIG_DIR)
    data["mission"]["action_timeout_s"] = 20.5
    assert parse_config(data, CONFIG_DIR).mission.action_timeout_s == 20.5


def test_autopilot_is_the_enum_from_the_config_on() -> None:
    from gcs.mavlink.autopilots import AutopilotKind

    data = demo_mapping()
    data["vehicles"][0]["autopilot"] = "px4"
    assert parse_config(data, CONFIG_DIR).vehicles[0].autopilot is AutopilotKind.PX4
    data["vehicles"][0]["autopilot"] = "ardupilot"
    with pytest.raises(ConfigError, match=r"vehicles\[0\]\.autopilot: 'ardupilot' is not one of arducopter, px4"):
        parse_config(data, CONFIG_DIR)
