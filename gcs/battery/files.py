"""YAML files for battery voltage models (the I/O half of ``gcs.battery``).

Format (``kind: polynomial``)::

    kind: polynomial
    degree: 9
    variable: s = (2 t - t0 - t1) / (t1 - t0)
    window_s: [t0, t1]            # fit window, seconds of runtime
    coefficients: [c0, ..., c9]   # F(t) = sum_k c_k s^k, volts
    fit: {rmse_v, max_abs_error_v, monotone, n_samples}     # informational
    reference_times_s: {12.0: 67.5, ...}                     # informational: F^-1(v)
    source: {file, sha256, note}                              # informational

Only ``kind``, ``degree``, ``window_s`` and ``coefficients`` define the model; floats are written
with full precision, so a save/load round trip reproduces the model exactly. Invalid files raise
``gcs.errors.ConfigError`` naming the field.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from gcs.battery.model import FitReport, VoltageModel
from gcs.common.errors import BatteryModelError, ConfigError

KIND_POLYNOMIAL = "polynomial"
VARIABLE_TEXT = "s = (2 t - t0 - t1) / (t1 - t0)"
#: Voltages whose model times are listed in a saved file (those inside the model's range).
REFERENCE_VOLTAGES_V = (12.0, 11.5, 11.0, 10.5, 10.0, 9.9)


@dataclass(frozen=True)
class ModelSource:
    """Where a model came from: the sample file's name, its SHA-256 and a free-text note."""

    file: str = ""
    sha256: str = ""
    note: str = ""


def reference_times_s(model: VoltageModel) -> dict[float, float]:
    """F^-1(v) for the ``REFERENCE_VOLTAGES_V`` that lie in the model's range."""
    return {
        v: float(model.time_at_voltage_s(v))
        for v in REFERENCE_VOLTAGES_V
        if model.v_end_v <= v <= model.v_full_v
    }


def voltage_model_to_dict(
    model: VoltageModel, report: FitReport | None = None, source: ModelSource | None = None
) -> dict[str, Any]:
    """The YAML document of a model as plain Python data."""
    doc: dict[str, Any] = {
        "kind": KIND_POLYNOMIAL,
        "degree": model.degree,
        "variable": VARIABLE_TEXT,
        "window_s": [model.window_s[0], model.window_s[1]],
        "coefficients": list(model.coefficients),
    }
    if report is not None:
        doc["fit"] = {
            "rmse_v": report.rmse_v,
            "max_abs_error_v": report.max_abs_error_v,
            "monotone": report.monotone,
            "n_samples": report.n_samples,
        }
    doc["reference_times_s"] = {v: round(t, 3) for v, t in reference_times_s(model).items()}
    if source is not None:
        doc["source"] = {"file": source.file, "sha256": source.sha256, "note": source.note}
    return doc


def _number(value: object, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(field, f"must be a number, got {value!r}")
    out = float(value)
    if not math.isfinite(out):
        raise ConfigError(field, f"must be finite, got {value!r}")
    return out


def voltage_model_from_dict(data: object, field_prefix: str = "") -> VoltageModel:
    """Validate a parsed document and build the model; ``field_prefix`` prefixes error fields.

    Checks the kind, the degree against the coefficient count, the window, and that the model is
    strictly decreasing on its window (a model that is not cannot be inverted).
    """
    pre = f"{field_prefix}." if field_prefix else ""
    if not isinstance(data, Mapping):
        raise ConfigError(field_prefix or "<document>", "must be a mapping")
    for key in ("kind", "degree", "window_s", "coefficients"):
        if key not in data:
            raise ConfigError(pre + key, "missing")
    if data["kind"] != KIND_POLYNOMIAL:
        raise ConfigError(pre + "kind", f"must be {KIND_POLYNOMIAL!r}, got {data['kind']!r}")
    degree = data["degree"]
    if isinstance(degree, bool) or not isinstance(degree, int) or degree < 1:
        raise ConfigError(pre + "degree", f"must be an integer >= 1, got {degree!r}")
    window = data["window_s"]
    if not isinstance(window, list) or len(window) != 2:
        raise ConfigError(pre + "window_s", f"must be a list [t0, t1], got {window!r}")
    t0 = _number(window[0], pre + "window_s[0]")
    t1 = _number(window[1], pre + "window_s[1]")
    if not t1 > t0:
        raise ConfigError(pre + "window_s", f"need t0 < t1, got [{t0}, {t1}]")
    coeffs = data["coefficients"]
    if not isinstance(coeffs, list):
        raise ConfigError(pre + "coefficients", "must be a list of numbers")
    if len(coeffs) != degree + 1:
        raise ConfigError(
            pre + "coefficients", f"degree {degree} needs {degree + 1} values, got {len(coeffs)}"
        )
    values = tuple(_number(c, f"{pre}coefficients[{i}]") for i, c in enumerate(coeffs))
    try:
        model = VoltageModel(coefficients=values, window_s=(t0, t1))
    except BatteryModelError as exc:
        raise ConfigError(pre + "coefficients", str(exc)) from exc
    if not model.is_monotone():
        raise ConfigError(
            pre + "coefficients", f"F(t) is not strictly decreasing on window_s [{t0}, {t1}]"
        )
    return model


def voltage_model_to_yaml(
    model: VoltageModel, report: FitReport | None = None, source: ModelSource | None = None
) -> str:
    """The model as YAML text (with a header comment)."""
    header = (
        "# Battery voltage model F(t): pack voltage (V) against runtime (s), for gcs.\n"
        "# F(t) = sum_k coefficients[k] * s**k, s = (2 t - t0 - t1) / (t1 - t0), on window_s.\n"
    )
    body = yaml.safe_dump(
        voltage_model_to_dict(model, report, source), sort_keys=False, default_flow_style=False
    )
    return header + body


def voltage_model_from_yaml(text: str, origin: str = "<string>") -> VoltageModel:
    """Parse and validate YAML text; ``origin`` names the source in errors."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(origin, f"not valid YAML: {exc}") from exc
    return voltage_model_from_dict(data)


def save_voltage_model(
    model: VoltageModel,
    report: FitReport | None,
    path: str | Path,
    source: ModelSource | None = None,
) -> Path:
    """Write the model as YAML to ``path`` (parent directories created); returns the path."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(voltage_model_to_yaml(model, report, source), encoding="utf-8")
    return out


def load_voltage_model(path: str | Path) -> VoltageModel:
    """Read and validate a model file; raises ``ConfigError`` (field named, file in the message)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(str(p), f"cannot read battery model: {exc.strerror or exc}") from exc
    return voltage_model_from_file_text(text, p)


def voltage_model_from_file_text(text: str, path: str | Path) -> VoltageModel:
    """Validate the text of the model file at ``path`` (already read: ``gcs.config`` reads its
    files itself); errors are ``load_voltage_model``'s, the file named in the message."""
    p = Path(path)
    try:
        return voltage_model_from_yaml(text, origin=str(p))
    except ConfigError as exc:
        if exc.field == str(p):
            raise
        message = str(exc)[len(exc.field) + 2 :]
        raise ConfigError(exc.field, f"{message} (in {p})") from exc
