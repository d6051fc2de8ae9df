"""Real autopilots (``-m sitl``, ``make test-sitl``): every test here is marked ``sitl`` and runs only
when asked for with ``-m sitl``; the firmware fixtures skip, saying why, when their binary is not
given (``ARDUPILOT_SITL_BIN``: README "Flying real SITL"). A plain ``pytest`` (``make test``) skips
the whole folder at collection, without starting anything.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest
from sitl_helpers import SITL_ENV

SITL_MARKER = "sitl"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    asked = re.search(rf"(?<!not )\b{SITL_MARKER}\b", config.option.markexpr or "") is not None
    for item in items:
        if item.get_closest_marker(SITL_MARKER) is not None and not asked:
            item.add_marker(pytest.mark.skip(reason="real SITL runs only with -m sitl (make test-sitl)"))


@pytest.fixture(scope="session")
def arducopter_bin() -> Path:
    """The ArduCopter SITL binary from ``ARDUPILOT_SITL_BIN`` (skip if unset, error if not a binary)."""
    value = os.environ.get(SITL_ENV)
    if not value:
        pytest.skip(f"{SITL_ENV} is not set: the path of an ArduCopter SITL binary "
                    "(tools/sitl/build_arducopter.sh --source ARDUPILOT_TREE; README 'Flying real SITL')")
    path = Path(value)
    assert path.is_file() and os.access(path, os.X_OK), f"{SITL_ENV}={value} is not an executable file"
    return path
