"""The config is resolved: ``load_config`` reads every file a mission names exactly once and
returns built objects (region, density, voltage models, signing key); the station, the planner and
a whole virtual mission read nothing more, so a mission whose files are deleted after loading still
flies. Also the file reader itself (regular files only, a size limit) and the grid file formats."""

from __future__ import annotations

import builtins
import io
import os
import shutil
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mission_helpers import CONFIG_DIR

from gcs.battery.files import load_voltage_model
from gcs.battery.model import VoltageModel
from gcs.common.errors import ConfigError, GeometryError
from gcs.config.files import (
    FileRefused,
    SigningKeyError,
    read_density_grid,
    read_regular_file,
    read_signing_key,
    read_text_file,
)
from gcs.config.loader import load_config
from gcs.control import ConvexRegion, GridDensity
from gcs.lab.harness import VirtualMission
from gcs.mavlink.signing import SigningKey
from gcs.mission.types import Phase

PASSPHRASE = "a mission passphrase"
GRID_VALUES = np.array([[1.0, 1.5, 2.0, 2.5, 3.0], [1.2, 1.6, 2.1, 2.4, 2.9],
                        [1.1, 1.4, 1.9, 2.6, 3.1], [1.0, 1.3, 1.8, 2.2, 2.8]])


def write_mission(tmp_path: Path, **mission: Any) -> Path:
    """demo-3 in ``tmp_path`` with every kind of file: a grid density, a signing key and two
    battery model files (vehicle 3 names its own copy). Returns the config path."""
    data = yaml.safe_load((CONFIG_DIR / "demo-3.yaml").read_text())
    data["mission"].update(mission)
    (tmp_path / "battery").mkdir()
    shutil.copy(CONFIG_DIR / "battery" / "lipo3s-hover.yaml", tmp_path / "battery" / "hover.yaml")
    shutil.copy(CONFIG_DIR / "battery" / "lipo3s-hover.yaml", tmp_path / "battery" / "third.yaml")
    data["battery_model"] = "battery/hover.yaml"
    data["vehicles"][2]["battery_model"] = "battery/third.yaml"
    np.savez(tmp_path / "phi.npz", values=GRID_VALUES, origin_ned_m=[-0.5, -0.5], cell_m=1.25)
    data["density"] = {"kind": "grid", "file": "phi.npz"}
    (tmp_path / "mission.key").write_text(PASSPHRASE + "\n")
    os.chmod(tmp_path / "mission.key", 0o600)
    data["link"]["signing"] = {"key_file": "mission.key"}
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(data))
    return tmp_path / "m.yaml"


def mission_files(tmp_path: Path) -> set[Path]:
    return {p.resolve() for p in tmp_path.rglob("*") if p.is_file()}


def test_load_config_returns_built_objects(tmp_path: Path) -> None:
    cfg = load_config(write_mission(tmp_path))
    assert isinstance(cfg.region.shape, ConvexRegion)
    assert cfg.region.shape.area_m2 == pytest.approx(4.854 * 3.236, rel=1e-12)
    phi = cfg.density.phi
    assert isinstance(phi, GridDensity) and cfg.density.file == tmp_path / "phi.npz"
    np.testing.assert_array_equal(phi.values, GRID_VALUES)
    assert phi.cell_m == 1.25 and phi.origin_ned_m.tolist() == [-0.5, -0.5]
    truth = load_voltage_model(CONFIG_DIR / "battery" / "lipo3s-hover.yaml")  # read independently
    models = [v.voltage_model for v in cfg.vehicles]
    assert all(isinstance(m, VoltageModel) and m == truth for m in models)
    assert models[0] is models[1] and models[2] is not models[0]  # one object per file
    assert cfg.vehicles[2].battery_model == tmp_path / "battery" / "third.yaml"
    assert cfg.link.signing is not None and cfg.link.signing.key == SigningKey.from_passphrase(PASSPHRASE)
    assert "voltage_model" not in repr(cfg) and "shape=" not in repr(cfg)


class OpenCounter:
    """Counts every open of a path, by whatever route (``os.open``, ``open``, ``io.open``)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.opened: Counter[Path] = Counter()
        for module, name in ((os, "open"), (builtins, "open"), (io, "open")):
            monkeypatch.setattr(module, name, self._wrap(getattr(module, name)))

    def _wrap(self, real: Callable[..., Any]) -> Callable[..., Any]:
        def counted(file: Any, *args: Any, **kwargs: Any) -> Any:
            if isinstance(file, (str, os.PathLike)):
                self.opened[Path(os.fspath(file)).resolve()] += 1
            return real(file, *args, **kwargs)
        return counted


def test_every_file_is_read_once_and_never_again(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = write_mission(tmp_path, handover="predictive")
    files = mission_files(tmp_path)
    assert len(files) == 5
    counter = OpenCounter(monkeypatch)
    cfg = load_config(path)
    assert {p: counter.opened[p] for p in files} == {p: 1 for p in files}
    run = VirtualMission(cfg)  # the station, the planner, the simulated fleet
    run.run(20.0)
    assert {p: counter.opened[p] for p in files} == {p: 1 for p in files}


def test_a_mission_flies_after_its_files_are_deleted(tmp_path: Path) -> None:
    folder = tmp_path / "mission"
    folder.mkdir()
    cfg = load_config(write_mission(folder, handover="predictive"))
    shutil.rmtree(folder)
    assert not folder.exists()
    run = VirtualMission(cfg)  # built after the files are gone
    run.run(30.0)
    planner = run.station.planner
    assert planner.counters()["launches"] == 2
    assert [planner.vehicle(s).phase for s in (1, 2, 3)] == [Phase.COVER, Phase.COVER, Phase.STANDBY]
    assert run.station.signing is not None and run.station.signing.counters["verified"] > 0
    assert run.station.last_step is not None and run.stats.datagrams_up > 0


# --- the reader -----------------------------------------------------------------------------------

def test_reader_refuses_what_is_not_a_regular_file(tmp_path: Path) -> None:
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)  # opening it blocking would hang until a writer came
    (tmp_path / "zero").symlink_to("/dev/zero")  # reading it would never end
    (tmp_path / "dir").mkdir()
    for name in ("fifo", "zero", "dir"):
        with pytest.raises(FileRefused, match="is not a regular file"):
            read_regular_file(tmp_path / name, 100)
    with pytest.raises(FileRefused, match="does not exist"):
        read_regular_file(tmp_path / "none", 100)
    (tmp_path / "big").write_bytes(b"x" * 101)
    with pytest.raises(FileRefused, match="101 bytes, more than the 100"):
        read_regular_file(tmp_path / "big", 100)
    (tmp_path / "ok").write_bytes(b"x" * 100)
    data, mode = read_regular_file(tmp_path / "ok", 100)
    assert data == b"x" * 100 and mode & 0o777 == os.stat(tmp_path / "ok").st_mode & 0o777


@pytest.mark.parametrize("target", ["fifo", "/dev/zero", "dir"])
def test_config_that_is_not_a_regular_file_is_one_config_error(tmp_path: Path, target: str) -> None:
    path = tmp_path / "m.yaml"
    if target == "fifo":
        os.mkfifo(path)
    elif target == "dir":
        path.mkdir()
    else:
        path.symlink_to(target)
    with pytest.raises(ConfigError, match=r"cannot read config file .*: is not a regular file") as info:
        load_config(path)
    assert info.value.field == "<file>" and "\n" not in str(info.value)


def test_key_file_fifo_and_oversize_are_refused(tmp_path: Path) -> None:
    os.mkfifo(tmp_path / "fifo.key", 0o600)
    with pytest.raises(SigningKeyError, match="is not a regular file"):
        read_signing_key(tmp_path / "fifo.key")
    (tmp_path / "big.key").write_bytes(b"p" * 5000)
    os.chmod(tmp_path / "big.key", 0o600)
    with pytest.raises(SigningKeyError, match="5000 bytes"):
        read_signing_key(tmp_path / "big.key")


def test_config_text_reads_as_path_read_text(tmp_path: Path) -> None:
    """Universal newlines, as ``Path.read_text`` (the reader it replaces) gives them."""
    (tmp_path / "t.yaml").write_bytes("a: 1\r\nb: 'x\ry'\n\u00e9: 2\r".encode())
    assert read_text_file(tmp_path / "t.yaml") == (tmp_path / "t.yaml").read_text(encoding="utf-8")


# --- grid files -----------------------------------------------------------------------------------

def test_grid_files_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    values = rng.uniform(0.5, 2.0, (6, 8))
    origin = np.array([-2.0, 1.0])
    np.savez(tmp_path / "g.npz", values=values, origin_ned_m=origin, cell_m=0.75)
    np.save(tmp_path / "g.npy", values)
    lines = ["# origin_ned_m: -2.0, 1.0", "# cell_m: 0.75"]
    lines += [",".join(f"{v:.17g}" for v in row) for row in values]
    (tmp_path / "g.csv").write_text("\n".join(lines) + "\n")
    pts = rng.uniform([-2, 1], [2.5, 7], (50, 2))
    ref = GridDensity(origin, 0.75, values).evaluate(pts)
    for grid in (
        read_density_grid(tmp_path / "g.npz"),
        read_density_grid(tmp_path / "g.npy", origin_ned_m=origin, cell_m=0.75),
        read_density_grid(tmp_path / "g.csv"),
    ):
        np.testing.assert_array_equal(grid.values, values)
        np.testing.assert_allclose(grid.evaluate(pts), ref, rtol=1e-14)


def test_grid_file_errors(tmp_path: Path) -> None:
    np.save(tmp_path / "g.npy", np.ones((3, 3)))
    with pytest.raises(GeometryError, match="origin_ned_m and cell_m are required"):
        read_density_grid(tmp_path / "g.npy")
    (tmp_path / "bad.csv").write_text("1,2\n3\n")
    with pytest.raises(GeometryError, match="equal length"):
        read_density_grid(tmp_path / "bad.csv", origin_ned_m=[0, 0], cell_m=1.0)
    with pytest.raises(GeometryError, match="unknown grid file type"):
        read_density_grid(tmp_path / "g.txt", origin_ned_m=[0, 0], cell_m=1.0)
    with pytest.raises(GeometryError, match="cannot read density grid: does not exist"):
        read_density_grid(tmp_path / "missing.npz")
    np.save(tmp_path / "obj.npy", np.array([{"a": 1}], dtype=object))
    (tmp_path / "empty.npy").write_bytes(b"")
    (tmp_path / "torn.npz").write_bytes(b"PK\x03\x04 not a whole zip")
    for name in ("obj.npy", "empty.npy", "torn.npz"):  # no pickles; broken files are one error
        with pytest.raises(GeometryError, match="cannot read density grid"):
            read_density_grid(tmp_path / name, origin_ned_m=[0, 0], cell_m=1.0)


# --- hostile config text (issue 12): one ConfigError, fast ---------------------------------------

def _demo_text() -> str:
    model = (CONFIG_DIR / "battery" / "lipo3s-hover.yaml").resolve()
    return (CONFIG_DIR / "demo-3.yaml").read_text().replace("battery/lipo3s-hover.yaml", str(model))


@pytest.mark.parametrize(("name", "text", "field", "match"), [
    ("401 digits", _demo_text().replace("duration_s: 420", "duration_s: " + "9" * 401),
     "mission.duration_s", r"integer too large for a float"),
    ("5001 digits", _demo_text().replace("duration_s: 420", "duration_s: " + "9" * 5001),
     "<file>", r"holds a value that cannot be read"),
    ("5000 [", "[" * 5000, "<file>", r"nests brackets deeper than 64 levels"),
    ("5000 {a:", "{a: " * 5000, "<file>", r"nests brackets deeper than 64 levels"),
    ("5000 block levels", "- " * 5000 + "x\n", "<file>", r"nests too deeply"),
])
def test_hostile_config_text_is_one_config_error(tmp_path: Path, name: str, text: str, field: str,
                                                 match: str) -> None:
    (tmp_path / "m.yaml").write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        load_config(tmp_path / "m.yaml")
    assert info.value.field == field


def test_flow_depth_counts_brackets_and_allows_64_levels(tmp_path: Path) -> None:
    from gcs.config.loader import MAX_FLOW_DEPTH, _flow_depth

    assert _flow_depth("a: [[1, 2], {b: [3]}]\nc: [4]\n") == 3
    assert _flow_depth("]]] [") == 1 and _flow_depth("no brackets") == 0
    assert _flow_depth(_demo_text()) == 2
    (tmp_path / "m.yaml").write_text("control: " + "[" * MAX_FLOW_DEPTH + "]" * MAX_FLOW_DEPTH + "\n")
    with pytest.raises(ConfigError, match=r"expected a mapping, got a list") as info:  # parsed
        load_config(tmp_path / "m.yaml")
    assert info.value.field == "control"


def test_battery_model_that_is_a_fifo_is_refused(tmp_path: Path) -> None:
    os.mkfifo(tmp_path / "model.yaml")
    text = _demo_text().replace(str((CONFIG_DIR / "battery" / "lipo3s-hover.yaml").resolve()),
                                str(tmp_path / "model.yaml"))
    (tmp_path / "m.yaml").write_text(text)
    with pytest.raises(ConfigError, match=r"does not load: is not a regular file") as info:
        load_config(tmp_path / "m.yaml")
    assert info.value.field == "vehicles[0].battery_model"
