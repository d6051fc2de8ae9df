"""The import layers hold: each package imports only the floors below it, the pure packages import
no I/O, no yaml and no asyncio, ``vehicle_sim`` knows nothing of ``gcs``, and nothing sits directly
under ``gcs/`` but ``__init__``/``__main__``.

Read from the source (ast), so a lazy import inside a function counts as much as one at the top.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# package -> the gcs packages it may import (itself always allowed); bottom floor first
ALLOWED: dict[str, set[str]] = {
    "common": set(),
    "control": {"common"},
    "battery": {"common"},
    "mavlink": {"common"},
    "config": {"common", "control", "battery", "mavlink"},
    "mission": {"common", "battery", "config"},
    "station": {"common", "control", "battery", "config", "mavlink", "mission"},
    "edge": {"common", "control", "battery", "config", "mavlink", "mission", "station"},
    "lab": {"common", "control", "battery", "config", "mavlink", "mission", "station", "edge"},
    "cli": {"common", "control", "battery", "config", "mavlink", "mission", "station", "edge", "lab"},
}
OUTSIDE = {"lab": {"vehicle_sim"}, "cli": {"vehicle_sim"}}
"""Project packages other than gcs a gcs package may import."""
PURE = ("common", "control", "battery", "mavlink", "mission", "station")
IO_MODULES = {"socket", "asyncio", "selectors", "select", "subprocess", "threading", "time", "signal",
              "yaml", "os", "io", "shutil", "tempfile", "pathlib", "json", "rich", "matplotlib"}
"""What a pure package may not import: sockets, processes, clocks, files and what reads or draws them."""
FILE_READERS = {
    "gcs/battery/files.py": {"yaml", "os", "pathlib", "io"},
    "gcs/config/loader.py": {"yaml", "pathlib"},
}
"""The modules of lower packages whose one job is a file format, and what each may use for it."""
ENVIRONMENT_READERS = {"gcs/common/fastpaths.py": {"os"}}
"""The one module of the pure packages that reads the environment: the fast-path switch
(``ECG_FAST_PATHS``, once at import); it reads ``os.environ`` and nothing else of ``os``."""
PENDING = {"gcs/control/density.py": {"pathlib"}, "gcs/mavlink/signing.py": {"os", "pathlib"},
           "gcs/station/ground_station.py": {"pathlib"}}
"""Leaks the config resolution (issue 10) removes; each entry must still be a real leak."""


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every import in a file; ``from gcs import x`` counts as ``gcs.x``."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            if node.module in ("gcs", "vehicle_sim"):
                out += [(node.lineno, f"{node.module}.{a.name}") for a in node.names]
            else:
                out.append((node.lineno, node.module))
    return out


def _package_files(package: str) -> list[Path]:
    files = sorted((ROOT / "gcs" / package).rglob("*.py"))
    assert files, f"gcs/{package} is missing"
    return files


def test_nothing_directly_under_gcs_but_the_entry_points() -> None:
    loose = sorted(p.name for p in (ROOT / "gcs").glob("*.py"))
    assert loose == ["__init__.py", "__main__.py"]
    packages = {p.name for p in (ROOT / "gcs").iterdir() if (p / "__init__.py").is_file()}
    assert packages == set(ALLOWED), "every package has its floor in ALLOWED"


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_package_imports_only_lower_floors(package: str) -> None:
    allowed = ALLOWED[package] | {package}
    for path in _package_files(package):
        for line, module in _imports(path):
            top = module.split(".")[0]
            where = f"{path.relative_to(ROOT)}:{line} imports {module}"
            if top == "gcs":
                parts = module.split(".")
                assert len(parts) > 1 and parts[1] in allowed, where
            else:
                assert top not in ("vehicle_sim", "mavwire") or top in OUTSIDE.get(package, set()) \
                    or top == "mavwire", where


@pytest.mark.parametrize("package", PURE)
def test_pure_packages_import_no_io(package: str) -> None:
    for path in _package_files(package):
        rel = str(path.relative_to(ROOT))
        for line, module in _imports(path):
            top = module.split(".")[0]
            if top in FILE_READERS.get(rel, set()) | PENDING.get(rel, set()) | ENVIRONMENT_READERS.get(rel, set()):
                continue
            assert top not in IO_MODULES, f"{rel}:{line} imports {module}"


def test_the_environment_reader_uses_only_os_environ() -> None:
    for rel in ENVIRONMENT_READERS:
        tree = ast.parse((ROOT / rel).read_text())
        used = {node.attr for node in ast.walk(tree)
                if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "os"}
        assert used == {"environ"}, f"{rel} uses os.{sorted(used)}"


def test_pending_leaks_are_still_leaks() -> None:
    for rel, modules in PENDING.items():
        found = {m.split(".")[0] for _, m in _imports(ROOT / rel)}
        assert modules <= found, f"{rel} no longer imports {modules - found}: drop it from PENDING"


def test_package_docstrings_say_what_they_may_import() -> None:
    for package in ALLOWED:
        doc = ast.get_docstring(ast.parse((ROOT / "gcs" / package / "__init__.py").read_text()))
        assert doc and "import" in doc.lower(), f"gcs/{package}/__init__.py needs its one-paragraph docstring"


def test_vehicle_sim_knows_nothing_of_gcs() -> None:
    for path in sorted((ROOT / "vehicle_sim").rglob("*.py")):
        for line, module in _imports(path):
            assert module.split(".")[0] != "gcs", f"{path.relative_to(ROOT)}:{line} imports {module}"


def test_importing_the_pure_core_loads_no_io_modules() -> None:
    banned = ("asyncio", "rich", "matplotlib") + (() if PENDING else ("yaml",))
    code = ("import sys\n"
            "import gcs.control.laws, gcs.battery.budget, gcs.battery.health, gcs.mission.planner, "
            "gcs.station.ground_station\n"
            f"print(','.join(m for m in {banned!r} if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == ""
