"""Config fuzz: thousands of mutated mission configs (wrong types, missing and extra keys, NaN,
huge numbers, empty lists, nested garbage, broken YAML) give a MissionConfig or a ConfigError
naming a field, never another exception."""

from __future__ import annotations

import copy
import math
import random
from pathlib import Path
from typing import Any

import pytest
import yaml

from gcs.common.errors import ConfigError
from gcs.config.loader import load_config, parse_config

CONFIG = Path(__file__).resolve().parents[2] / "config" / "demo-3.yaml"
GARBAGE: list[Any] = [None, "", "x", "udpin:999.1.1.1:99999", -1, 0, 1, 255, 256, -0.0, 1e308, -1e308, 2**70,
                      math.nan, math.inf, -math.inf, True, False, [], {}, [[]], [None], [1], [1, 2, 3],
                      [[0, 0], [1, 1]], [["a", "b"]], {"a": [1, {"b": None}]}, {1: 2}, "12.0", "nan", [math.nan, 0.0]]


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix]
    if isinstance(node, dict):
        for key, value in node.items():
            out += _paths(value, prefix + (key,))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            out += _paths(value, prefix + (i,))
    return out


def _mutate(doc: Any, rng: random.Random) -> Any:
    doc = copy.deepcopy(doc)
    for _ in range(rng.randint(1, 3)):
        paths = _paths(doc)[1:]
        path = rng.choice(paths)
        parent = doc
        for key in path[:-1]:
            parent = parent[key]
        key = path[-1]
        op = rng.random()
        if op < 0.2 and isinstance(parent, dict):
            del parent[key]
        elif op < 0.3 and isinstance(parent, dict):
            parent[rng.choice(["extra", "x_m", 7, None, "speed_limit"])] = rng.choice(GARBAGE)
        elif op < 0.4 and isinstance(parent[key], list):
            parent[key] = parent[key][: rng.randint(0, max(0, len(parent[key]) - 1))]
        elif op < 0.5 and isinstance(parent[key], (int, float)) and not isinstance(parent[key], bool):
            parent[key] = parent[key] * rng.choice([-1.0, 0.0, 1e12, 1e-12, math.nan, 10**30])
        else:
            parent[key] = copy.deepcopy(rng.choice(GARBAGE))
    return doc


def _refused(doc: Any) -> bool:
    """Parse a mutated config: True if refused with a ConfigError naming its field. Any other
    exception escapes and fails the test."""
    try:
        parse_config(doc, CONFIG.parent)
    except ConfigError as exc:
        assert exc.field and str(exc).startswith(exc.field)
        return True
    return False


def test_mutated_configs_give_only_config_errors() -> None:
    base = yaml.safe_load(CONFIG.read_text())
    rng = random.Random(20260613)
    refused = sum(_refused(_mutate(base, rng)) for _ in range(1000))
    # The mutations are mostly harmful: most configs must be refused (not silently accepted).
    assert refused > 500, refused


@pytest.mark.parametrize("doc", GARBAGE + [[{"mission": {}}], {"mission": None}, {"vehicles": {}}])
def test_garbage_documents_give_config_errors(doc: Any) -> None:
    with pytest.raises(ConfigError):
        parse_config(doc, CONFIG.parent)


def test_broken_yaml_text_gives_config_errors(tmp_path: Path) -> None:
    text = CONFIG.read_text()
    rng = random.Random(7)
    path = tmp_path / "fuzz.yaml"
    for _ in range(300):
        chars = list(text)
        for _ in range(rng.randint(1, 8)):
            i = rng.randrange(len(chars))
            chars[i] = rng.choice([":", "[", "]", "{", "-", " ", "\t", "'", '"', "&", "*", "!", "\x00", "9", "\n"])
        path.write_text("".join(chars), encoding="utf-8")
        try:
            load_config(path)
        except ConfigError:
            pass
    path.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ConfigError):
        load_config(path)
