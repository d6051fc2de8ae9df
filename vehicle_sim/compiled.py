"""The simulator's compiled hot path: which modules mypyc compiles, and whether they are used.

``tools/build_compiled.py`` (``make`` runs it) compiles `MODULES` with mypyc into a directory of
their own, `build_dir()` (``build/compiled/<interpreter>/`` of the project, or ``ECG_COMPILED_DIR``),
never beside the sources: a checkout of another commit imports its own ``.py`` files. The build
writes the directory's `STAMP_NAME`, the digest of the sources it compiled against, and puts the
directory in place in one rename. At import (``vehicle_sim/__init__``) `activate()` decides once:

- compiled: the directory holds every module and the group library, its stamp matches the sources
  as they are now (the package's and the wire layer's) and ``ECG_COMPILED`` is not ``0``; a finder
  ahead of the others then loads `MODULES` from there;
- from source otherwise: nothing is changed, the ``.py`` files are imported as ever.

The compiled modules are the same source: same seed, same bytes (``tests/sim/test_compiled.py``
pins a compiled run to a source run). They are what makes one core carry a thousand vehicles;
`STATUS` says which is in use (``vehicle-sim`` prints it at start).
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import os
import shutil
import sys
import sysconfig
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

__all__ = ["ACTIVE", "DIR_ENV_VAR", "ENV_VAR", "GROUP_LIBRARY", "MODULES", "STAMP_NAME", "STATUS", "activate",
           "build_dir", "decide", "digested_sources", "extension_path", "import_all", "missing_extensions",
           "missing_prerequisites", "sources_digest", "stamp_of", "stray_extensions"]

MODULES: tuple[str, ...] = (
    "vehicle_sim.geo",
    "vehicle_sim.mavframe",
    "vehicle_sim.faults",
    "vehicle_sim.physics.battery",
    "vehicle_sim.physics.dynamics",
    "vehicle_sim.autopilot.fence",
    "vehicle_sim.autopilot.mission_flight",
    "vehicle_sim.autopilot.px4_commander",
    "vehicle_sim.autopilot.machine",
    "vehicle_sim.autopilot.failsafe",
    "vehicle_sim.status_streams",
    "vehicle_sim.sensor_streams",
    "vehicle_sim.telemetry",
    "vehicle_sim.vehicle",
)
"""What runs per physics step, per frame and per vehicle tick. Not here: ``fleet``, which drives
whatever object a vehicle factory returns (tests wrap and replace vehicles), the fault settings
(``fault_spec``: built from YAML and by hand), the I/O (``runner``, ``clock``) and what runs per
received message only."""
ENV_VAR = "ECG_COMPILED"
"""``0``: run every module from its source even when compiled; ``1`` or unset: compiled if built."""
DIR_ENV_VAR = "ECG_COMPILED_DIR"
"""Where the compiled build is (default `build_dir()`'s; a relative path is taken from the working
directory)."""
GROUP_LIBRARY = "vehicle_sim_native__mypyc"
"""The compiled modules' shared library (mypyc's group), at the top of the build directory, where
mypyc derives the modules' ``__file__`` from; the modules import it by this name."""
STAMP_NAME = "sources.sha256"
PACKAGE_DIR = Path(__file__).resolve().parent
ROOT = PACKAGE_DIR.parent
_SUFFIX = importlib.machinery.EXTENSION_SUFFIXES[0]  # the interpreter's own tag (mypyc builds with it)


def build_dir() -> Path:
    """The compiled build's directory for this interpreter."""
    given = os.environ.get(DIR_ENV_VAR)
    return Path(given).resolve() if given else ROOT / "build" / "compiled" / sys.implementation.cache_tag


def source_path(module: str) -> Path:
    """The .py file of a module of the package."""
    return PACKAGE_DIR.joinpath(*module.split(".")[1:]).with_suffix(".py")


def extension_path(directory: Path, module: str) -> Path:
    """Where the build puts a module's (or, for `GROUP_LIBRARY`, the group's) extension module."""
    return directory.joinpath(*module.split(".")).with_name(module.split(".")[-1] + _SUFFIX)


def missing_extensions(directory: Path) -> list[str]:
    """The modules of `MODULES`, and the group library, that `directory` lacks."""
    return [m for m in (*MODULES, GROUP_LIBRARY) if not extension_path(directory, m).is_file()]


def stamp_of(directory: Path) -> str | None:
    """The digest a build in `directory` was compiled against (None: no stamp)."""
    stamp = directory / STAMP_NAME
    return stamp.read_text().strip() if stamp.is_file() else None


def missing_prerequisites() -> list[str]:
    """What the build (``tools/build_compiled.py``) needs and this machine lacks (empty: it can build)."""
    missing = []
    if importlib.util.find_spec("mypyc") is None:
        missing.append("mypyc (pip install mypy)")
    if importlib.util.find_spec("setuptools") is None:
        missing.append("setuptools (pip install setuptools)")
    cc = os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc"
    if shutil.which(cc.split()[0]) is None:
        missing.append(f"a C compiler ({cc.split()[0]})")
    include = sysconfig.get_paths()["include"]
    if not (Path(include) / "Python.h").is_file():
        missing.append(f"the Python headers (Python.h in {include})")
    return missing


def digested_sources() -> list[Path]:
    """What the stamp covers: every source of the package and of the wire layer it imports, not only
    `MODULES` (mypyc compiles a module against the types of what it imports)."""
    return sorted([*PACKAGE_DIR.rglob("*.py"), *(ROOT / "mavwire").rglob("*.py")])


def sources_digest(paths: Sequence[Path] | None = None, root: Path | None = None) -> str:
    """sha256 (hex) over the interpreter's version and the files' paths (relative to `root`, default
    the project's) and bytes (default files: `digested_sources()`)."""
    h = hashlib.sha256(sys.version.encode())
    root = ROOT if root is None else root
    for path in digested_sources() if paths is None else paths:
        h.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def decide(env_value: str | None, stamp_text: str | None, digest: str, built: int, wanted: int) -> tuple[bool, str]:
    """(use the compiled modules, why): `built` of the `wanted` extension modules (the group library
    counted) exist, the stamp (None: missing) against the sources' digest now; ValueError for an env
    value other than 0/1."""
    if env_value is not None and env_value.strip() not in ("", "0", "1"):
        raise ValueError(f"{ENV_VAR}={env_value!r}: must be 0 (run from source) or 1 (compiled if built)")
    if env_value is not None and env_value.strip() == "0":
        return False, f"source ({ENV_VAR}=0)"
    if built == 0:
        return False, "source (not compiled: make compiled)"
    if built < wanted or stamp_text is None:
        return False, "source (the compiled build is incomplete: make compiled)"
    if stamp_text.strip() != digest:
        return False, "source (the sources changed since the compiled build: make compiled)"
    return True, f"compiled ({len(MODULES)} modules, mypyc)"


class _CompiledFirst(importlib.abc.MetaPathFinder):
    """Loads the modules of `MODULES` from the build directory."""

    def __init__(self, directory: Path) -> None:
        self.directory = directory

    def find_spec(self, fullname: str, path: Sequence[str] | None, target: ModuleType | None = None
                  ) -> importlib.machinery.ModuleSpec | None:
        if fullname not in MODULES:
            return None
        return importlib.util.spec_from_file_location(fullname, extension_path(self.directory, fullname))


def import_all() -> None:
    """Import every module of `MODULES` now, while the build just checked is there."""
    for module in MODULES:
        importlib.import_module(module)


def stray_extensions() -> list[Path]:
    """Extension modules of `MODULES` beside their sources, or a group library at the project root:
    what an in-place build (before the build directory) left, which a plain import would prefer."""
    found = [*ROOT.glob(f"{GROUP_LIBRARY}*")]
    for module in MODULES:
        base = source_path(module).with_suffix("")
        found += [Path(f"{base}{suffix}") for suffix in importlib.machinery.EXTENSION_SUFFIXES
                  if Path(f"{base}{suffix}").is_file()]
    return found


def _load_group_library(path: Path) -> None:
    spec = importlib.util.spec_from_file_location(GROUP_LIBRARY, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[GROUP_LIBRARY] = module
    spec.loader.exec_module(module)


ACTIVE = False
STATUS = "source (not decided yet)"
_DECIDED = False


def activate() -> None:
    """Decide (once, before any module of `MODULES` is imported) and, compiled, put the finder of
    the build directory in front and load its group library."""
    global ACTIVE, STATUS, _DECIDED
    if _DECIDED:
        return
    _DECIDED = True
    directory = build_dir()
    wanted = len(MODULES) + 1  # the group library too
    built = wanted - len(missing_extensions(directory))
    stamp = stamp_of(directory)
    ACTIVE, STATUS = decide(os.environ.get(ENV_VAR), stamp, sources_digest() if stamp else "", built, wanted)
    if ACTIVE:
        if GROUP_LIBRARY not in sys.modules:
            _load_group_library(extension_path(directory, GROUP_LIBRARY))
        sys.meta_path.insert(0, _CompiledFirst(directory))
