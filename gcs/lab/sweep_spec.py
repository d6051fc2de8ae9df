"""A sweep spec: a base mission config, fixed changes and axes, resolved into validated points.

A spec is a YAML file::

    base: ../config/demo-3.yaml        # the mission config (relative to the spec file)
    set: {mission.duration_s: 600}     # changes every point gets (optional)
    axes:                              # the grid: the product of every axis, in this order
      control.law: [paper, lloyd]      # any config key by its dotted path (gcs.config.overrides)
      control.gamma_alpha: [5, 10, 20]
      fault: [none, loss10]            # a link fault profile (FAULT_PROFILES, the soak's set)
      fleet.size: [2, 3]               # the first N vehicles of the base config
      sim.seed: {range: 10}            # {range: N} | {range: [start, stop]} | {range: [start, stop, step]}
    replicates: [sim.seed]             # axes averaged over in the cells (default: sim.seed if an axis)

``resolve_points(spec)`` builds every point's ``MissionConfig`` through the config loader's own
validation before anything runs: a misspelt key or a bad value anywhere in the grid is a
``ConfigError`` naming the field (and the point). Each point carries ``config_hash``: the
sha256 of its resolved config (every field, absolute file paths, the battery models'
coefficients, a grid density's cells) and of its link faults, the key a resumed sweep finds its finished runs by.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from gcs.common.errors import ConfigError
from gcs.config import checks as cc
from gcs.config.loader import read_config_mapping
from gcs.config.overrides import config_with_overrides, parse_path
from gcs.config.schema import MissionConfig
from gcs.control.density import GridDensity
from gcs.lab.experiments import mission_time_limit_s
from vehicle_sim.faults import Faults

FAULT_AXIS = "fault"
FLEET_AXIS = "fleet.size"
SEED_AXIS = "sim.seed"
SPEC_KEYS = ("base", "set", "axes", "replicates")
Scalar = str | int | float | bool
BLACKOUT_S = 10.0


def _same(faults: Faults) -> Callable[[Sequence[int], float], dict[int, Faults]]:
    return lambda ids, end_s: dict.fromkeys(ids, faults)


def _blackouts(ids: Sequence[int], end_s: float) -> dict[int, Faults]:
    """Vehicle k of n loses its downlink for 10 s at (k + 1) / (n + 1) of the mission."""
    n = len(ids)
    return {sid: Faults(blackout_windows_s=((end_s * (k + 1) / (n + 1), end_s * (k + 1) / (n + 1) + BLACKOUT_S),))
            for k, sid in enumerate(ids)}


def _silent_last(ids: Sequence[int], end_s: float) -> dict[int, Faults]:
    """The last vehicle goes silent for good (a crash, a dead radio) at half the mission."""
    return {ids[-1]: Faults(silent_after_s=0.5 * end_s)}


FAULT_PROFILES: dict[str, Callable[[Sequence[int], float], dict[int, Faults]]] = {
    "none": lambda ids, end_s: {},
    "loss10": _same(Faults(loss_prob=0.10)),
    "loss30": _same(Faults(loss_prob=0.30)),
    "delay200": _same(Faults(delay_s=0.2, jitter_s=0.1)),
    "dup_reorder": _same(Faults(duplicate_prob=0.2, reorder_prob=0.2, reorder_window_s=0.3)),
    "blackout": _blackouts,
    "silent": _silent_last,
}
"""Link fault profiles, from the soak's fault set (benchmarks/soak.py): each vehicle's link with
10 % or 30 % datagram loss, 200 ms delay with 100 ms jitter, 20 % duplication and reordering;
10 s telemetry blackouts; one vehicle silent for good. Mission ``end_s``: ``mission.duration_s``,
else the run's time limit. Random knobs are drawn from ``sim.seed``."""


@dataclass(frozen=True)
class Axis:
    """One axis of the grid: a dotted config path (or ``fault``, ``fleet.size``) and its values."""

    path: str
    values: tuple[Scalar, ...]


@dataclass(frozen=True)
class SweepSpec:
    """A parsed spec (see the module docstring); ``base_mapping`` is the base config as parsed."""

    source: Path
    base_path: Path
    base_mapping: Mapping[str, Any]
    base_dir: Path
    fixed: Mapping[str, Any]
    axes: tuple[Axis, ...]
    replicates: tuple[str, ...]

    @property
    def cell_axes(self) -> tuple[str, ...]:
        """The axes that name a cell of the aggregates (every axis but the replicates)."""
        return tuple(a.path for a in self.axes if a.path not in self.replicates)


@dataclass(frozen=True)
class SweepPoint:
    """One run of the grid: ``index`` in grid order, the axis values, the validated config and
    its link faults, ``key`` (``law=paper, sim.seed=3``) and ``config_hash``."""

    index: int
    values: Mapping[str, Scalar]
    cfg: MissionConfig
    faults: Mapping[int, Faults]
    key: str
    config_hash: str


def _format(value: Scalar) -> str:
    return value if isinstance(value, str) else json.dumps(value)


def point_key(values: Mapping[str, Scalar]) -> str:
    """``path=value`` of every axis, in axis order: the name of a point in tables and logs."""
    return ", ".join(f"{k}={_format(v)}" for k, v in values.items())


def _density_digest(phi: object) -> str:
    """sha256 of a grid density's cells (a grid file's contents are not in the config's repr);
    '' for the analytic densities, which the config's fields describe in full."""
    if not isinstance(phi, GridDensity):
        return ""
    h = hashlib.sha256(np.ascontiguousarray(phi.values, dtype=np.float64).tobytes())
    h.update(repr((tuple(float(x) for x in phi.origin_ned_m), phi.cell_m, phi.values.shape)).encode())
    return h.hexdigest()


def config_hash(cfg: MissionConfig, faults: Mapping[int, Faults]) -> str:
    """sha256 (hex) of a resolved config and its link faults (see the module docstring)."""
    models = sorted({repr(v.voltage_model) for v in cfg.vehicles})
    text = json.dumps({"config": repr(cfg), "models": models, "density": _density_digest(cfg.density.phi),
                       "faults": [[sid, repr(f)] for sid, f in sorted(faults.items())]}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


# ----------------------------------------------------------------------------- parsing
def _axis_values(path: str, raw: object) -> tuple[Scalar, ...]:
    field = f"sweep.axes.{path}"
    if isinstance(raw, Mapping):
        if set(raw) != {"range"}:
            raise ConfigError(field, f"expected a list of values or {{range: ...}}, got keys {sorted(map(str, raw))}")
        spec = raw["range"]
        args = spec if isinstance(spec, list) else [spec]
        if not 1 <= len(args) <= 3 or any(isinstance(a, bool) or not isinstance(a, int) for a in args):
            raise ConfigError(field, f"range takes N, [start, stop] or [start, stop, step] integers, got {spec!r}")
        if len(args) == 3 and args[2] == 0:
            raise ConfigError(field, "range step must not be 0")
        values: list[object] = list(range(*args))
    elif isinstance(raw, list):
        values = raw
    else:
        raise ConfigError(field, f"expected a list of values or {{range: ...}}, got {cc.type_name(raw)}")
    if not values:
        raise ConfigError(field, "an axis needs at least one value")
    for i, v in enumerate(values):
        if not isinstance(v, (str, int, float, bool)):
            raise ConfigError(f"{field}[{i}]", f"an axis value is a number, a string or a boolean, got {cc.type_name(v)}")
    if len({json.dumps(v) for v in values}) != len(values):
        raise ConfigError(field, f"repeated values in {values!r}")
    if path == FAULT_AXIS:
        for i, v in enumerate(values):
            if v not in FAULT_PROFILES:
                raise ConfigError(f"{field}[{i}]", f"unknown fault profile {v!r} (known: {', '.join(FAULT_PROFILES)})")
    return tuple(values)  # type: ignore[arg-type]


def parse_spec(raw: object, source: Path) -> SweepSpec:
    """Validate a parsed spec mapping; ``base`` resolves against ``source``'s directory."""
    sec = cc.Section(raw, "sweep", SPEC_KEYS)
    base_rel = sec.string("base")
    assert base_rel is not None
    base_path = Path(base_rel) if Path(base_rel).is_absolute() else source.resolve().parent / base_rel
    if not base_path.is_file():
        raise ConfigError("sweep.base", f"no mission config at {base_path} (relative to the spec's directory)")
    mapping, base_dir = read_config_mapping(base_path)
    if not isinstance(mapping, Mapping):
        raise ConfigError("sweep.base", f"{base_path} does not hold a mapping")
    fixed = sec.raw("set", {}) or {}
    if not isinstance(fixed, Mapping):
        raise ConfigError("sweep.set", f"expected a mapping path -> value, got {cc.type_name(fixed)}")
    axes_raw = sec.raw("axes")
    if not isinstance(axes_raw, Mapping) or not axes_raw:
        raise ConfigError("sweep.axes", "expected a non-empty mapping path -> values")
    axes = []
    for path, values in axes_raw.items():
        path = str(path)
        if path not in (FAULT_AXIS, FLEET_AXIS):
            parse_path(path)
        if path in fixed:
            raise ConfigError(f"sweep.axes.{path}", "also in sweep.set: a key is either fixed or an axis")
        axes.append(Axis(path, _axis_values(path, values)))
    names = [a.path for a in axes]
    default_reps = [SEED_AXIS] if SEED_AXIS in names else []
    reps = sec.raw("replicates", default_reps) or []
    if not isinstance(reps, list) or any(r not in names for r in reps):
        raise ConfigError("sweep.replicates", f"expected a list of axis names (axes: {', '.join(names)}), got {reps!r}")
    return SweepSpec(source=source, base_path=base_path, base_mapping=mapping, base_dir=base_dir,
                     fixed={str(k): v for k, v in fixed.items()}, axes=tuple(axes), replicates=tuple(reps))


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a sweep spec YAML file (not yet the points: :func:`resolve_points`)."""
    p = Path(path)
    try:
        raw = yaml.safe_load(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError("<file>", f"cannot read sweep spec {p}: {exc}") from None
    except yaml.YAMLError as exc:
        raise ConfigError("<file>", f"{p} is not valid YAML: {exc}") from None
    return parse_spec(raw, p)


# ----------------------------------------------------------------------------- points
def _with_fleet_size(mapping: Mapping[str, Any], size: Scalar) -> dict[str, Any]:
    """The first ``size`` vehicles of the config (and their ``sim.vehicles`` knobs)."""
    vehicles = mapping.get("vehicles")
    n = len(vehicles) if isinstance(vehicles, list) else 0
    if isinstance(size, bool) or not isinstance(size, int) or not 1 <= size <= n:
        raise ConfigError(FLEET_AXIS, f"expected an integer from 1 to the base config's {n} vehicles, got {size!r}")
    assert isinstance(vehicles, list)
    out = dict(mapping)
    out["vehicles"] = vehicles[:size]
    kept = {str(v.get("system_id")) for v in out["vehicles"] if isinstance(v, Mapping)}
    sim = mapping.get("sim")
    if isinstance(sim, Mapping) and isinstance(sim.get("vehicles"), Mapping):
        out["sim"] = dict(sim, vehicles={k: v for k, v in sim["vehicles"].items() if str(k) in kept})
    return out


def _resolve(spec: SweepSpec, index: int, values: Mapping[str, Scalar]) -> SweepPoint:
    mapping: Mapping[str, Any] = spec.base_mapping
    if FLEET_AXIS in values:
        mapping = _with_fleet_size(mapping, values[FLEET_AXIS])
    changes = dict(spec.fixed) | {k: v for k, v in values.items() if k not in (FAULT_AXIS, FLEET_AXIS)}
    key = point_key(values)
    try:
        cfg = config_with_overrides(mapping, spec.base_dir, changes)
    except ConfigError as exc:
        raise ConfigError(exc.field, f"{str(exc).split(': ', 1)[-1]} (sweep point {key})") from None
    profile = str(values.get(FAULT_AXIS, "none"))
    end_s = cfg.mission.duration_s if cfg.mission.duration_s is not None else mission_time_limit_s(cfg)
    faults = FAULT_PROFILES[profile]([v.system_id for v in cfg.vehicles], end_s)
    return SweepPoint(index=index, values=dict(values), cfg=cfg, faults=faults, key=key,
                      config_hash=config_hash(cfg, faults))


def resolve_points(spec: SweepSpec) -> list[SweepPoint]:
    """Every point of the grid, in grid order (the product of the axes, last axis fastest), each
    validated; raises the first ConfigError found."""
    names = [a.path for a in spec.axes]
    combos = itertools.product(*(a.values for a in spec.axes))
    return [_resolve(spec, i, dict(zip(names, combo))) for i, combo in enumerate(combos)]


def describe(spec: SweepSpec, points: Sequence[SweepPoint]) -> str:
    """One line: how many points over which axes."""
    axes = " x ".join(f"{a.path}({len(a.values)})" for a in spec.axes)
    return f"{len(points)} runs: {axes}; base {spec.base_path.name}"

