"""Signing in the mission config (``link.signing``) and the fleet YAML (``signing``): a key file
only, permissions checked, every error naming its field; the simulated fleet gets the mission key."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest
import yaml

from gcs.common.errors import ConfigError
from gcs.config.loader import load_config, parse_config
from gcs.lab.harness import sim_setups
from gcs.mavlink.signing import SigningKey
from vehicle_sim.fleet_config import (
    FleetConfigError,
    load_fleet_config,
    parse_fleet_config,
)

CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"


def demo_mapping() -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load((CONFIG_DIR / "demo-3.yaml").read_text())
    data["battery_model"] = str(CONFIG_DIR / data["battery_model"])
    return data


def key_file(tmp_path: Path, mode: int = 0o600, name: str = "mission.key") -> Path:
    path = tmp_path / name
    path.write_text("a mission passphrase\n")
    os.chmod(path, mode)
    return path


def with_signing(signing: Any) -> dict[str, Any]:
    data = demo_mapping()
    data["link"]["signing"] = signing
    return data


def test_mission_signing_section_loads_the_key(tmp_path: Path) -> None:
    key_file(tmp_path)
    cfg = parse_config(with_signing({"key_file": "mission.key", "require": False, "link_id": 2}), tmp_path)
    sig = cfg.link.signing
    assert sig is not None and sig.require is False and sig.link_id == 2
    assert sig.key == SigningKey.from_passphrase("a mission passphrase")
    assert sig.key.secret.hex() not in repr(cfg)
    setups = sim_setups(cfg)
    assert all(s.params.signing is not None and s.params.signing.key == sig.key.secret
               and s.params.signing.require is False for s in setups)
    assert parse_config(demo_mapping(), tmp_path).link.signing is None
    assert all(s.params.signing is None for s in sim_setups(parse_config(demo_mapping(), tmp_path)))


@pytest.mark.parametrize(("signing", "field", "match"), [
    ({"key": "00" * 32}, "link.signing.key", "never given inline"),
    ({"key_file": "mission.key", "key": "x"}, "link.signing.key", "never given inline"),
    ({"key_file": "missing.key"}, "link.signing.key_file", "does not exist"),
    ({"require": True}, "link.signing.key_file", "required"),
    ({"key_file": "mission.key", "require": "yes"}, "link.signing.require", "true or false"),
    ({"key_file": "mission.key", "link_id": 256}, "link.signing.link_id", "<= 255"),
    ({"key_file": "mission.key", "secret": 1}, "link.signing.secret", "unknown key"),
    ("mission.key", "link.signing", "mapping"),
])
def test_mission_signing_errors_name_the_field(tmp_path: Path, signing: Any, field: str, match: str) -> None:
    key_file(tmp_path)
    with pytest.raises(ConfigError, match=match) as info:
        parse_config(with_signing(signing), tmp_path)
    assert info.value.field == field


def test_mission_key_file_readable_by_others_is_refused(tmp_path: Path) -> None:
    path = key_file(tmp_path, 0o644)
    with pytest.raises(ConfigError, match="chmod 600") as info:
        parse_config(with_signing({"key_file": "mission.key"}), tmp_path)
    assert info.value.field == "link.signing.key_file" and str(path) in str(info.value)
    os.chmod(path, 0o600)
    assert parse_config(with_signing({"key_file": "mission.key"}), tmp_path).link.signing is not None


def test_mission_yaml_file_with_signing(tmp_path: Path) -> None:
    key_file(tmp_path)
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(with_signing({"key_file": "mission.key"})))
    sig = load_config(tmp_path / "m.yaml").link.signing
    assert sig is not None and sig.require is True and sig.key_file == tmp_path / "mission.key"


FLEET: dict[str, Any] = {"origin": {"lat_deg": 47.3977, "lon_deg": 8.5456},
         "vehicles": [{"system_id": 1, "home": {"ned_m": [-1.0, 0.8]}},
                      {"system_id": 2, "home": {"ned_m": [-1.0, 2.4]}, "signing": {"require": False}}]}


def test_fleet_yaml_signing_applies_to_every_vehicle(tmp_path: Path) -> None:
    key_file(tmp_path, name="fleet.key")
    (tmp_path / "fleet.yaml").write_text(yaml.safe_dump({**FLEET, "signing": {"key_file": "fleet.key", "require": True}}))
    fleet = load_fleet_config(tmp_path / "fleet.yaml")
    first, second = (v.vehicle_params.signing for v in fleet.vehicles)
    assert first is not None and second is not None
    assert first.key == SigningKey.from_passphrase("a mission passphrase").secret
    assert first.require is True and second.require is False  # a vehicle's section overrides
    assert first.key.hex() not in repr(fleet)
    unsigned = {**FLEET, "vehicles": FLEET["vehicles"][:1]}
    assert parse_fleet_config(unsigned).vehicles[0].vehicle_params.signing is None
    with pytest.raises(FleetConfigError, match="required") as info:  # a vehicle section alone needs a key file
        parse_fleet_config(FLEET)
    assert info.value.field == "vehicles[1].signing.key_file"


@pytest.mark.parametrize(("signing", "field", "match"), [
    ({"key": "00" * 32}, "signing.key", "never given inline"),
    ({"key_file": "missing.key"}, "signing.key_file", "cannot open"),
    ({"key_file": "fleet.key", "require": 1}, "signing.require", "true or false"),
    ({"key_file": "fleet.key", "link": 1}, "signing.link", "unknown key"),
])
def test_fleet_signing_errors_name_the_field(tmp_path: Path, signing: Any, field: str, match: str) -> None:
    key_file(tmp_path, name="fleet.key")
    (tmp_path / "fleet.yaml").write_text(yaml.safe_dump({**FLEET, "signing": signing}))
    with pytest.raises(FleetConfigError, match=match) as info:
        load_fleet_config(tmp_path / "fleet.yaml")
    assert info.value.field == field


def test_fleet_key_file_readable_by_others_is_refused(tmp_path: Path) -> None:
    key_file(tmp_path, 0o644, name="fleet.key")
    (tmp_path / "fleet.yaml").write_text(yaml.safe_dump({**FLEET, "signing": {"key_file": "fleet.key"}}))
    with pytest.raises(FleetConfigError, match="chmod 600") as info:
        load_fleet_config(tmp_path / "fleet.yaml")
    assert info.value.field == "signing.key_file"


def test_fleet_params_cannot_smuggle_a_key() -> None:
    fleet = {**FLEET, "vehicles": [{"system_id": 1, "home": {"ned_m": [0.0, 0.0]}, "params": {"signing": "x"}}]}
    with pytest.raises(FleetConfigError) as info:
        parse_fleet_config(fleet)
    assert info.value.field.startswith("vehicles[0].params")
