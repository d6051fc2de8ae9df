"""The control core is pure: no sockets, clocks, threads, processes, asyncio or MAVLink."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import gcs.control

FORBIDDEN = {"socket", "asyncio", "pymavlink", "time", "threading", "subprocess", "select", "selectors"}
PACKAGE = Path(gcs.control.__file__).parent


def test_control_modules_import_nothing_impure() -> None:
    modules = sorted(PACKAGE.glob("*.py"))
    assert len(modules) >= 8
    for path in modules:
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                assert name.split(".")[0] not in FORBIDDEN, f"{path.name} imports {name}"
                if name.startswith("gcs."):
                    assert name.startswith(("gcs.control", "gcs.common.errors")), f"{path.name} imports {name}"


def test_importing_the_core_loads_no_asyncio_or_mavlink() -> None:
    code = (
        "import sys, gcs.control, gcs.control.laws, gcs.control.quality\n"
        "bad = [m for m in ('asyncio', 'pymavlink') if m in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
