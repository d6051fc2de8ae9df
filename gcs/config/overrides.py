"""A mission config with some keys changed by their dotted path, validated like a file.

``apply_overrides(mapping, {"control.gamma_alpha": 20, "vehicles[1].speed_limit_m_s": 0.5,
"sim.vehicles.2.capacity_scale": 0.75})`` returns a changed deep copy of a parsed config mapping
(as ``read_config_mapping`` returns it); ``config_with_overrides`` then validates it with
``parse_config``, so a misspelt key or a bad value is refused exactly as in a file, as a
``ConfigError`` naming the field (``control.gamma_alfa: unknown key ...``).

Path grammar: keys joined by ``.``, list items as ``[i]`` (``vehicles[0].altitude_m``); a key of
digits addresses an integer-keyed mapping (``sim.vehicles.2``). Missing mappings on the way are
created (a default section can be set); a list index must exist. Pure: no file is read here.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from gcs.common.errors import ConfigError
from gcs.config import checks as cc
from gcs.config.loader import parse_config
from gcs.config.schema import MissionConfig

_PATH = re.compile(r"[^.\[\]]+(?:\.[^.\[\]]+|\[-?\d+\])*")
_STEP = re.compile(r"([^.\[\]]+)|\[(-?\d+)\]")


def parse_path(path: str) -> tuple[str | int, ...]:
    """The steps of a dotted path: ``"vehicles[1].base_ned_m"`` -> ``("vehicles", 1, "base_ned_m")``
    (mapping keys as str, list indices as int)."""
    if not _PATH.fullmatch(path):
        raise ConfigError(path or "<override>", "not a dotted config path (like control.gamma_alpha "
                                                 "or vehicles[0].altitude_m)")
    return tuple(m.group(1) if m.group(1) is not None else int(m.group(2)) for m in _STEP.finditer(path))


def _key_in(node: Mapping[Any, Any], step: str) -> Any:
    """The key of ``node`` that ``step`` names: itself, or its integer for a digit string
    present as an integer key (YAML reads ``sim.vehicles: {2: ...}`` with int keys)."""
    if step in node or not step.isdigit():
        return step
    return int(step)


def apply_overrides(mapping: object, overrides: Mapping[str, object]) -> dict[str, Any]:
    """A deep copy of ``mapping`` with each dotted path set to its value (values deep-copied too).

    Raises ConfigError naming the path when the mapping is not a mapping, or a step goes through
    something that is neither a mapping nor a list, or a list index is out of range. Keys the
    schema does not know are not refused here but by ``parse_config`` (with its suggestions)."""
    if not isinstance(mapping, Mapping):
        raise ConfigError("<root>", f"expected a mapping, got {cc.type_name(mapping)}")
    root: dict[str, Any] = copy.deepcopy(dict(mapping))
    for path, value in overrides.items():
        steps = parse_path(path)
        node: Any = root
        where = ""
        for step, nxt in zip(steps, steps[1:] + (None,)):
            last = nxt is None
            if isinstance(node, list):
                if not isinstance(step, int):
                    raise ConfigError(cc.join(where, step), f"{where} is a list: name an item as {where}[i]")
                if not -len(node) <= step < len(node):
                    raise ConfigError(cc.join(where, step), f"no such item: {where} has {len(node)} items")
                key: Any = step
            elif isinstance(node, dict):
                if isinstance(step, int):
                    raise ConfigError(cc.join(where, step), f"{where or '<root>'} is a mapping, not a list")
                key = _key_in(node, step)
                if not last and node.get(key) is None:
                    node[key] = {}
            else:
                raise ConfigError(cc.join(where, step), f"{where} is {cc.type_name(node)}; nothing to set inside it")
            if last:
                node[key] = copy.deepcopy(value)
            else:
                node = node[key]
            where = cc.join(where, step)
    return root


def config_with_overrides(mapping: object, base_dir: str | Path, overrides: Mapping[str, object]) -> MissionConfig:
    """``parse_config`` of ``mapping`` with ``overrides`` applied (see :func:`apply_overrides`)."""
    return parse_config(apply_overrides(mapping, overrides), base_dir)
