"""YAML model files: round trip, the shipped default, and validation naming the field."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from gcs.battery.files import (
    ModelSource,
    load_voltage_model,
    save_voltage_model,
    voltage_model_from_dict,
    voltage_model_from_yaml,
    voltage_model_to_dict,
    voltage_model_to_yaml,
)
from gcs.battery.model import VoltageModel, fit_voltage_model
from gcs.common.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "config" / "battery" / "lipo3s-hover.yaml"
CSV = ROOT / "gcs" / "data" / "lipo3s-hover-discharge.csv"


def _model() -> tuple[VoltageModel, object]:
    t = np.linspace(0.0, 600.0, 300)
    v = 12.4 - 0.002 * t - 0.3 * (t / 600.0) ** 4
    return fit_voltage_model(t, v, degree=5)


def test_yaml_round_trip_equals_the_model(tmp_path: Path) -> None:
    model, report = _model()
    path = save_voltage_model(model, report, tmp_path / "sub" / "m.yaml",  # type: ignore[arg-type]
                              ModelSource("log.csv", "ab" * 32, "a note"))
    loaded = load_voltage_model(path)
    assert loaded == model
    assert loaded.coefficients == model.coefficients  # bit-exact
    doc = yaml.safe_load(path.read_text())
    assert doc["kind"] == "polynomial" and doc["degree"] == 5
    assert doc["fit"]["monotone"] is True
    assert doc["source"] == {"file": "log.csv", "sha256": "ab" * 32, "note": "a note"}
    assert voltage_model_from_yaml(voltage_model_to_yaml(model)) == model


def test_shipped_model_loads_and_matches_a_fresh_fit() -> None:
    shipped = load_voltage_model(SHIPPED)
    doc = yaml.safe_load(SHIPPED.read_text())
    t0, t1 = shipped.window_s
    assert t0 == 0.0 and t1 >= 1050.0
    data = np.loadtxt(CSV, delimiter=",", skiprows=1)
    keep = (data[:, 0] >= t0) & (data[:, 0] <= t1)
    fresh, report = fit_voltage_model(data[keep, 0], data[keep, 1], degree=doc["degree"])
    assert report.rmse_v <= 2e-3 and report.monotone
    grid = np.linspace(t0, t1, 1001)
    np.testing.assert_allclose(shipped.voltage_v(grid), fresh.voltage_v(grid), atol=1e-9)
    assert doc["fit"]["rmse_v"] == pytest.approx(report.rmse_v, rel=1e-9)
    for v, t in doc["reference_times_s"].items():
        assert shipped.time_at_voltage_s(v) == pytest.approx(t, abs=1e-3)
    assert doc["source"]["file"] == CSV.name
    assert "gcs battery fit" in doc["source"]["note"]


def _valid_doc() -> dict[str, object]:
    return voltage_model_to_dict(_model()[0])  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"kind": "spline"}, "kind"),
        ({"kind": None}, "kind"),
        ({"degree": 4}, "coefficients"),
        ({"degree": True}, "degree"),
        ({"window_s": [10.0, 0.0]}, "window_s"),
        ({"window_s": [0.0]}, "window_s"),
        ({"window_s": [0.0, "end"]}, "window_s[1]"),
        ({"coefficients": [11.0, "x", 0.0, 0.0, 0.0, 0.0]}, "coefficients[1]"),
        ({"coefficients": [11.0, 1.0, 0.0, 0.0, 0.0, 0.0]}, "coefficients"),  # rising
        ({"coefficients": 3.0}, "coefficients"),
    ],
)
def test_invalid_documents_name_the_field(change: dict[str, object], field: str) -> None:
    doc = {**_valid_doc(), **change}
    with pytest.raises(ConfigError) as info:
        voltage_model_from_dict(doc, field_prefix="battery_model")
    assert info.value.field == f"battery_model.{field}"


def test_missing_key_and_bad_files(tmp_path: Path) -> None:
    doc = _valid_doc()
    del doc["coefficients"]
    with pytest.raises(ConfigError, match="coefficients: missing"):
        voltage_model_from_dict(doc)
    with pytest.raises(ConfigError, match="must be a mapping"):
        voltage_model_from_dict([1, 2])
    bad = tmp_path / "bad.yaml"
    bad.write_text("kind: polynomial\ndegree: 1\nwindow_s: [0, 1]\ncoefficients: [11, 1]\n")
    with pytest.raises(ConfigError, match=r"not strictly decreasing.*bad\.yaml") as info:
        load_voltage_model(bad)
    assert info.value.field == "coefficients"
    bad.write_text("kind: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_voltage_model(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        load_voltage_model(tmp_path / "missing.yaml")
