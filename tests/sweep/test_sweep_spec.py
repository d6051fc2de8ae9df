"""Sweep specs and config overrides: every point goes through the config loader's validation, so
a misspelt key or a bad value anywhere in the grid is refused, naming the field, before anything
runs; grid order, ranges, fault profiles, fleet size and config hashes."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from gcs.common.errors import ConfigError
from gcs.config.loader import load_config, read_config_mapping
from gcs.config.overrides import apply_overrides, config_with_overrides, parse_path
from gcs.lab.sweep_spec import FAULT_PROFILES, load_spec, resolve_points
from tests.sweep.sweep_helpers import CONFIG_DIR, write_spec

DEMO = CONFIG_DIR / "demo-3.yaml"


@pytest.mark.parametrize(("path", "steps"), [
    ("control.gamma_alpha", ("control", "gamma_alpha")),
    ("vehicles[1].base_ned_m", ("vehicles", 1, "base_ned_m")),
    ("sim.vehicles.2.capacity_scale", ("sim", "vehicles", "2", "capacity_scale")),
    ("region.vertices_ned_m[0][1]", ("region", "vertices_ned_m", 0, 1)),
])
def test_dotted_paths_parse(path: str, steps: tuple[str | int, ...]) -> None:
    assert parse_path(path) == steps


@pytest.mark.parametrize("path", ["", "a..b", ".a", "a.", "[0].a", "a[x]", "a[0]b"])
def test_malformed_paths_are_refused(path: str) -> None:
    with pytest.raises(ConfigError, match="not a dotted config path"):
        parse_path(path)


def test_no_overrides_give_the_loaded_config_and_the_mapping_is_not_changed() -> None:
    mapping, base = read_config_mapping(DEMO)
    before = repr(mapping)
    assert repr(config_with_overrides(mapping, base, {})) == repr(load_config(DEMO))
    cfg = config_with_overrides(mapping, base, {"control.gamma_alpha": 20, "vehicles[1].speed_limit_m_s": 0.5,
                                                "sim.vehicles.2.capacity_scale": 0.75})
    assert repr(mapping) == before
    assert cfg.control.gamma_alpha == 20.0
    assert cfg.vehicles[1].speed_limit_m_s == 0.5 and cfg.vehicles[0].speed_limit_m_s == 1.0
    assert cfg.sim.vehicles[2].capacity_scale == 0.75


def test_a_missing_section_is_created() -> None:
    mapping, _ = read_config_mapping(DEMO)
    del mapping["control"]  # type: ignore[attr-defined]
    assert apply_overrides(mapping, {"control.law": "paper"})["control"] == {"law": "paper"}


@pytest.mark.parametrize(("overrides", "field", "what"), [
    ({"control.gamma_alfa": 20}, "control.gamma_alfa", "did you mean 'gamma_alpha'"),
    ({"control.gamma_alpha": -1}, "control.gamma_alpha", "must be > 0"),
    ({"control.law": "fastest"}, "control.law", "not one of"),
    ({"mission.handover": 3}, "mission.handover", "string"),
    ({"vehicles[5].altitude_m": 1.0}, "vehicles[5]", "has 3 items"),
    ({"control.law.x": 1}, "control.law.x", "nothing to set inside"),
    ({"vehicles.altitude_m": 1.0}, "vehicles.altitude_m", "is a list"),
    ({"missions.duration_s": 10}, "missions", "unknown key"),
    ({"sim.vehicles.9.capacity_scale": 0.5}, "sim.vehicles.9", "no vehicle has system id 9"),
])
def test_bad_overrides_are_refused_naming_the_field(overrides: dict[str, object], field: str, what: str) -> None:
    mapping, base = read_config_mapping(DEMO)
    with pytest.raises(ConfigError, match=what) as info:
        config_with_overrides(mapping, base, overrides)
    assert info.value.field == field


def test_the_grid_is_the_product_of_the_axes_in_order(tmp_path: Path) -> None:
    spec = load_spec(write_spec(tmp_path, {"control.law": ["paper", "lloyd"], "control.gamma_alpha": [5, 20],
                                           "sim.seed": {"range": [3, 6]}}))
    points = resolve_points(spec)
    assert len(points) == 12 and [p.index for p in points] == list(range(12))
    assert points[0].key == "control.law=paper, control.gamma_alpha=5, sim.seed=3"
    assert points[-1].key == "control.law=lloyd, control.gamma_alpha=20, sim.seed=5"
    assert [(p.cfg.control.law, p.cfg.control.gamma_alpha, p.cfg.sim.seed) for p in points[:4]] == [
        ("paper", 5.0, 3), ("paper", 5.0, 4), ("paper", 5.0, 5), ("paper", 20.0, 3)]
    assert all(p.cfg.mission.duration_s == 15.0 for p in points)
    assert spec.replicates == ("sim.seed",) and spec.cell_axes == ("control.law", "control.gamma_alpha")
    hashes = [p.config_hash for p in points]
    assert len(set(hashes)) == 12
    assert [p.config_hash for p in resolve_points(load_spec(spec.source))] == hashes


@pytest.mark.parametrize(("raw", "values"), [({"range": 3}, [0, 1, 2]), ({"range": [2, 4]}, [2, 3]),
                                              ({"range": [10, 0, -5]}, [10, 5])])
def test_ranges(tmp_path: Path, raw: object, values: list[int]) -> None:
    spec = load_spec(write_spec(tmp_path, {"sim.seed": raw}))
    assert list(spec.axes[0].values) == values


@pytest.mark.parametrize(("axes", "field", "what"), [
    ({"control.gamma_alfa": [5, 10]}, "control.gamma_alfa", "did you mean 'gamma_alpha'"),
    ({"control.gamma_alpha": [5, -1]}, "control.gamma_alpha", r"must be > 0, got -1 \(sweep point control.gamma_alpha=-1\)"),
    ({"fault": ["none", "meteor"]}, "sweep.axes.fault[1]", "unknown fault profile"),
    ({"fleet.size": [2, 4]}, "fleet.size", "from 1 to the base config's 3 vehicles"),
    ({"fleet.size": [1, 2]}, "mission.field_count", r"must be <= the number of vehicles \(1\)"),
    ({"sim.seed": {"range": 0}}, "sweep.axes.sim.seed", "at least one value"),
    ({"sim.seed": {"range": "ten"}}, "sweep.axes.sim.seed", "range takes"),
    ({"sim.seed": [1, 1]}, "sweep.axes.sim.seed", "repeated"),
    ({"control.law": [["paper"]]}, "sweep.axes.control.law[0]", "number, a string or a boolean"),
    ({"mission.duration_s": [10, 20]}, "sweep.axes.mission.duration_s", "also in sweep.set"),
    ({"control..law": ["paper"]}, "control..law", "not a dotted config path"),
])
def test_a_bad_axis_is_refused_before_anything_runs(tmp_path: Path, axes: dict[str, object], field: str,
                                                    what: str) -> None:
    with pytest.raises(ConfigError, match=what) as info:
        resolve_points(load_spec(write_spec(tmp_path, axes)))
    assert info.value.field == field


@pytest.mark.parametrize(("extra", "field"), [({"replicates": ["sim.seed"]}, "sweep.replicates"),
                                              ({"axis": {}}, "sweep.axis")])
def test_bad_spec_keys_are_refused(tmp_path: Path, extra: dict[str, object], field: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_spec(write_spec(tmp_path, {"control.law": ["paper"]}, **extra))
    assert info.value.field == field


def test_fleet_size_keeps_the_first_vehicles_and_their_sim_knobs(tmp_path: Path) -> None:
    points = resolve_points(load_spec(write_spec(tmp_path, {"fleet.size": [2, 3]})))
    assert [len(p.cfg.vehicles) for p in points] == [2, 3]
    assert sorted(points[0].cfg.sim.vehicles) == [1, 2] and sorted(points[1].cfg.sim.vehicles) == [1, 2, 3]


def test_fault_profiles_give_each_vehicle_its_link(tmp_path: Path) -> None:
    points = resolve_points(load_spec(write_spec(tmp_path, {"fault": list(FAULT_PROFILES)})))
    by = {p.values["fault"]: p for p in points}
    assert by["none"].faults == {}
    assert {sid: f.loss_prob for sid, f in by["loss30"].faults.items()} == {1: 0.3, 2: 0.3, 3: 0.3}
    windows = [f.blackout_windows_s[0] for f in by["blackout"].faults.values()]
    assert all(0.0 < a < b <= 15.0 + 10.0 and b - a == pytest.approx(10.0) for a, b in windows)
    assert by["silent"].faults[3].silent_after_s == pytest.approx(7.5)
    assert len({p.config_hash for p in points}) == len(points)  # the link is part of the key


def test_the_cli_refuses_a_bad_spec_before_it_starts_a_cluster(tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    from gcs.cli.main import main

    spec = write_spec(tmp_path, {"control.law": ["paper", "lloyd"], "control.gamma_alpha": [10, 0]})
    assert main(["experiment", "sweep", str(spec), "--out", str(tmp_path / "out")]) == 2  # bad input, as every other command
    err = capsys.readouterr().err
    assert "control.gamma_alpha: must be > 0, got 0 (sweep point control.law=paper, control.gamma_alpha=0)" in err
    assert not (tmp_path / "out").exists()


def test_a_grid_density_file_is_part_of_the_hash(tmp_path: Path) -> None:
    data = yaml.safe_load(DEMO.read_text())
    data["density"] = {"kind": "grid", "file": "phi.npz"}
    shutil.copytree(CONFIG_DIR / "battery", tmp_path / "battery")
    base = tmp_path / "grid.yaml"
    base.write_text(yaml.safe_dump(data))
    values = np.ones((4, 5))

    def hashes() -> list[str]:
        np.savez(tmp_path / "phi.npz", values=values, origin_ned_m=[0.0, 0.0], cell_m=1.0)
        return [p.config_hash for p in resolve_points(load_spec(write_spec(tmp_path, {"control.gamma": [1.0, 2.0]},
                                                                           base=base)))]

    first = hashes()
    again = hashes()
    values[2, 3] = 4.0  # same path, same config text, other cells: other runs
    changed = hashes()
    assert again == first  # same file contents, same keys: a resumed sweep skips these runs
    assert len(set(first + changed)) == 4
