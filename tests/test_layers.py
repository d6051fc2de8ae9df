"""The import layers hold: each package imports only the floors below it, the pure packages import
no I/O, no yaml and no asyncio, ``vehicle_sim`` knows nothing of ``gcs``, and nothing sits directly
under ``gcs/`` but ``__init__``/``__main__``. ``mavwire``, the wire layer under both, imports the
standard library only (and, optionally, fastcrc); both may import it, and only it computes a CRC.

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
    "web": {"common", "control", "battery", "config", "mavlink", "mission", "station", "edge"},
    "cli": {"common", "control", "battery", "config", "mavlink", "mission", "station", "edge", "lab", "web"},
}
OUTSIDE = {"lab": {"vehicle_sim"}, "cli": {"vehicle_sim"}}
"""Project packages other than gcs a gcs package may import (besides ``mavwire``, which all may)."""
WIRE = "mavwire"
WIRE_OPTIONAL = {"fastcrc"}
"""What ``mavwire`` may import beyond the standard library (each import guarded, the package works without)."""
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
                assert top != "vehicle_sim" or top in OUTSIDE.get(package, set()), where


@pytest.mark.parametrize("package", PURE)
def test_pure_packages_import_no_io(package: str) -> None:
    for path in _package_files(package):
        rel = str(path.relative_to(ROOT))
        for line, module in _imports(path):
            top = module.split(".")[0]
            if top in FILE_READERS.get(rel, set()) | ENVIRONMENT_READERS.get(rel, set()):
                continue
            assert top not in IO_MODULES, f"{rel}:{line} imports {module}"


def test_the_environment_reader_uses_only_os_environ() -> None:
    for rel in ENVIRONMENT_READERS:
        tree = ast.parse((ROOT / rel).read_text())
        used = {node.attr for node in ast.walk(tree)
                if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "os"}
        assert used == {"environ"}, f"{rel} uses os.{sorted(used)}"


def test_package_docstrings_say_what_they_may_import() -> None:
    for package in ALLOWED:
        doc = ast.get_docstring(ast.parse((ROOT / "gcs" / package / "__init__.py").read_text()))
        assert doc and "import" in doc.lower(), f"gcs/{package}/__init__.py needs its one-paragraph docstring"


def test_vehicle_sim_knows_nothing_of_gcs() -> None:
    for path in sorted((ROOT / "vehicle_sim").rglob("*.py")):
        for line, module in _imports(path):
            assert module.split(".")[0] != "gcs", f"{path.relative_to(ROOT)}:{line} imports {module}"


def test_mavwire_imports_the_standard_library_only() -> None:
    files = sorted((ROOT / WIRE).rglob("*.py"))
    assert files, "mavwire is missing"
    for path in files:
        for line, module in _imports(path):
            top = module.split(".")[0]
            where = f"{path.relative_to(ROOT)}:{line} imports {module}"
            assert top in sys.stdlib_module_names or top in WIRE_OPTIONAL or top == WIRE, where
            assert top not in IO_MODULES, where
    doc = ast.get_docstring(ast.parse((ROOT / WIRE / "__init__.py").read_text()))
    assert doc and "import" in doc.lower()


def _guarded_imports(tree: ast.Module) -> set[str]:
    """Top-level modules imported in the body of a ``try`` that catches ImportError."""
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Try) and any(isinstance(h.type, ast.Name) and h.type.id == "ImportError"
                                             for h in node.handlers):
            for stmt in node.body:
                if isinstance(stmt, ast.Import):
                    out |= {a.name.split(".")[0] for a in stmt.names}
                elif isinstance(stmt, ast.ImportFrom) and stmt.module:
                    out.add(stmt.module.split(".")[0])
    return out


def test_mavwire_imports_its_optional_modules_guarded() -> None:
    for path in sorted((ROOT / WIRE).rglob("*.py")):
        guarded = _guarded_imports(ast.parse(path.read_text()))
        for line, module in _imports(path):
            top = module.split(".")[0]
            assert top not in WIRE_OPTIONAL or top in guarded, f"{path.relative_to(ROOT)}:{line} imports {module}"


def test_importing_mavwire_loads_neither_gcs_vehicle_sim_nor_pymavlink() -> None:
    code = ("import sys\nimport mavwire\n"
            "print(','.join(sorted({m.split('.')[0] for m in sys.modules} & {'gcs', 'vehicle_sim', 'pymavlink'})))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == ""


def test_only_mavwire_computes_the_frame_checksum() -> None:
    """No copy of the CRC comes back: outside mavwire nothing imports fastcrc or calls pymavlink's x25crc."""
    for package in ("gcs", "vehicle_sim"):
        for path in sorted((ROOT / package).rglob("*.py")):
            tree = ast.parse(path.read_text())
            where = str(path.relative_to(ROOT))
            assert all(m.split(".")[0] != "fastcrc" for _, m in _imports(path)), where
            assert not any(isinstance(n, ast.Attribute) and n.attr == "x25crc" for n in ast.walk(tree)), where


def test_gcs_and_vehicle_sim_share_the_wire_layer() -> None:
    """The codec, fast decoders, signing, invariants and fuzzer of gcs and the simulator's frame
    encoder, fast decoder and signing build on mavwire."""
    users = ["gcs/mavlink/codec.py", "gcs/mavlink/fastwire.py", "gcs/mavlink/signing.py", "gcs/mavlink/fuzz.py",
             "gcs/station/invariants.py", "vehicle_sim/mavframe.py", "vehicle_sim/mavdecode.py",
             "vehicle_sim/signing.py", "vehicle_sim/protocol.py"]
    for rel in users:
        assert WIRE in {m.split(".")[0] for _, m in _imports(ROOT / rel)}, rel


def test_importing_the_pure_core_loads_no_io_modules() -> None:
    banned = ("asyncio", "rich", "matplotlib", "yaml")
    code = ("import sys\n"
            "import gcs.control.laws, gcs.battery.budget, gcs.battery.health, gcs.mission.planner, "
            "gcs.station.ground_station\n"
            f"print(','.join(m for m in {banned!r} if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == ""


# ---- vehicle_sim ---------------------------------------------------------------------------------
SIM = ROOT / "vehicle_sim"
SIM_PHYSICS_MAY_IMPORT = {"__future__", "math", "random", "dataclasses", "enum", "typing"}
"""All the simulator's physics imports besides ``vehicle_sim.params`` and itself: no MAVLink, no
pymavlink, no sockets, no asyncio, no clocks."""
SIM_IO = {"socket", "asyncio", "selectors", "select", "subprocess", "threading", "time", "signal"}
SIM_IO_OWNERS = {"runner.py": {"asyncio", "time"}, "clock.py": {"asyncio", "time"}, "__main__.py": {"asyncio", "time"}}
"""The simulator's I/O edge and what each part of it uses: sockets and pacing (runner), the real and
scaled clocks (clock), the CLI. Everything else in vehicle_sim is sans-I/O."""
SIM_FLOORS = ("physics", "autopilot", "telemetry", "vehicle", "fleet", "runner", "__main__")
"""The simulator's own floors, bottom first: a module imports none above its own."""


def _sim_floor(name: str) -> str | None:
    """Floor of a vehicle_sim file (relative path) or module (dotted), None if it has none."""
    parts = name.removesuffix(".py").replace("/", ".").split(".")
    if parts[0] == "vehicle_sim":
        parts = parts[1:]
    return parts[0] if parts and parts[0] in SIM_FLOORS else None


def test_sim_physics_imports_only_arithmetic_and_params() -> None:
    files = sorted((SIM / "physics").rglob("*.py"))
    assert {p.name for p in files} >= {"__init__.py", "dynamics.py", "battery.py"}
    for path in files:
        for line, module in _imports(path):
            where = f"{path.relative_to(ROOT)}:{line} imports {module}"
            if module.startswith("vehicle_sim."):
                assert module == "vehicle_sim.params" or module.startswith("vehicle_sim.physics"), where
            else:
                assert module.split(".")[0] in SIM_PHYSICS_MAY_IMPORT, where


def test_only_the_sim_runner_clock_and_cli_do_io() -> None:
    for path in sorted(SIM.rglob("*.py")):
        rel = str(path.relative_to(SIM))
        tops = {module.split(".")[0] for _, module in _imports(path)}
        if rel in SIM_IO_OWNERS:
            assert SIM_IO_OWNERS[rel] <= tops, f"vehicle_sim/{rel} no longer uses {SIM_IO_OWNERS[rel] - tops}"
            continue
        assert not tops & SIM_IO, f"vehicle_sim/{rel} imports {sorted(tops & SIM_IO)}"


def test_sim_modules_import_no_floor_above_their_own() -> None:
    seen = set()
    for path in sorted(SIM.rglob("*.py")):
        floor = _sim_floor(str(path.relative_to(ROOT)))
        if floor is None:
            continue
        seen.add(floor)
        for line, module in _imports(path):
            target = _sim_floor(module) if module.startswith("vehicle_sim.") else None
            assert target is None or SIM_FLOORS.index(target) <= SIM_FLOORS.index(floor), \
                f"{path.relative_to(ROOT)}:{line} ({floor}) imports {module} ({target})"
    assert seen == set(SIM_FLOORS)


def test_importing_the_sim_core_loads_no_io_modules() -> None:
    banned = ("asyncio", "socket", "selectors", "yaml")
    code = ("import sys\n"
            "import vehicle_sim.fleet, vehicle_sim.vehicle, vehicle_sim.telemetry, vehicle_sim.autopilot.commands\n"
            f"print(','.join(m for m in {banned!r} if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == ""
