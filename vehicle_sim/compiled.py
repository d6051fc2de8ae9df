"""The simulator's compiled hot path: which modules mypyc compiles, and whether they are used.

``tools/build_compiled.py`` (``make`` runs it) compiles `MODULES` with mypyc into extension
modules beside their sources, then writes `STAMP`: the digest of the sources it compiled against. At import
(``vehicle_sim/__init__``) `activate()` decides once:

- compiled: the extension modules exist, the stamp matches the sources as they are now (the
  package's and the wire layer's) and
  ``ECG_COMPILED`` is not ``0``;
- from source otherwise, and then every module of `MODULES` loads from its ``.py`` file (a finder
  ahead of the extension modules), so that an edited source never runs stale compiled code.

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
import sys
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

__all__ = ["ACTIVE", "ENV_VAR", "GROUP_LIBRARY", "MODULES", "STAMP", "STATUS", "activate", "decide",
           "digested_sources", "group_library", "sources_digest"]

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
whatever object a vehicle factory returns (tests wrap and replace vehicles), the I/O (``runner``,
``clock``) and what runs per received message only."""
ENV_VAR = "ECG_COMPILED"
"""``0``: run every module from its source even when compiled; ``1`` or unset: compiled if built."""
PACKAGE_DIR = Path(__file__).resolve().parent
GROUP_LIBRARY = "vehicle_sim_native__mypyc"
"""The compiled modules' shared library (mypyc's group), beside the package, where mypyc puts it and
derives the modules' ``__file__`` from; `activate()` loads it from there by path (an editable
install does not put the project root on sys.path) and the modules import it by this name."""
STAMP = PACKAGE_DIR / "_compiled.stamp"
"""Written by the build: the `sources_digest()` of what it compiled."""


def source_path(module: str) -> Path:
    """The .py file of a module of `MODULES`."""
    return PACKAGE_DIR.joinpath(*module.split(".")[1:]).with_suffix(".py")


def digested_sources() -> list[Path]:
    """What the stamp covers: every source of the package and of the wire layer it imports, not only
    `MODULES` (mypyc compiles a module against the types of what it imports)."""
    return sorted([*PACKAGE_DIR.rglob("*.py"), *(PACKAGE_DIR.parent / "mavwire").rglob("*.py")])


def sources_digest(paths: Sequence[Path] | None = None, root: Path | None = None) -> str:
    """sha256 (hex) over the interpreter's version and the files' paths (relative to `root`, default
    the project's) and bytes (default files: `digested_sources()`)."""
    h = hashlib.sha256(sys.version.encode())
    root = PACKAGE_DIR.parent if root is None else root
    for path in digested_sources() if paths is None else paths:
        h.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def built_extensions(modules: Sequence[str] = MODULES) -> list[Path]:
    """The extension-module files of `modules` that exist (for this interpreter's suffixes)."""
    found = []
    for module in modules:
        base = source_path(module).with_suffix("")
        found += [Path(f"{base}{suffix}") for suffix in importlib.machinery.EXTENSION_SUFFIXES
                  if Path(f"{base}{suffix}").is_file()]
    return found


def group_library() -> Path | None:
    """The group library's file for this interpreter, if built."""
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        if (PACKAGE_DIR.parent / f"{GROUP_LIBRARY}{suffix}").is_file():
            return PACKAGE_DIR.parent / f"{GROUP_LIBRARY}{suffix}"
    return None


def _load_group_library(path: Path) -> None:
    """Import the group library from beside the package under its top-level name."""
    spec = importlib.util.spec_from_file_location(GROUP_LIBRARY, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[GROUP_LIBRARY] = module
    spec.loader.exec_module(module)


def decide(env_value: str | None, stamp_text: str | None, digest: str, built: int, wanted: int) -> tuple[bool, str]:
    """(use the compiled modules, why): `built` of the `wanted` extension modules exist, the stamp
    (None: missing) against the sources' digest now; ValueError for an env value other than 0/1."""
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
    return True, f"compiled ({built} modules, mypyc)"


class _SourceFirst(importlib.abc.MetaPathFinder):
    """Loads the modules of `MODULES` from their .py files, ahead of the extension modules."""

    def find_spec(self, fullname: str, path: Sequence[str] | None, target: ModuleType | None = None
                  ) -> importlib.machinery.ModuleSpec | None:
        if fullname not in MODULES:
            return None
        return importlib.util.spec_from_file_location(fullname, source_path(fullname))


ACTIVE = False
STATUS = "source (not decided yet)"


def activate() -> None:
    """Decide (once, before any module of `MODULES` is imported) and, running from source with
    extension modules on disk, put the source-first finder in front."""
    global ACTIVE, STATUS
    built = len(built_extensions())
    library = group_library()
    stamp = STAMP.read_text() if STAMP.is_file() and library is not None else None
    digest = sources_digest() if built else ""
    ACTIVE, STATUS = decide(os.environ.get(ENV_VAR), stamp, digest, built, len(MODULES))
    if ACTIVE and library is not None and GROUP_LIBRARY not in sys.modules:
        _load_group_library(library)
    if not ACTIVE and built and not any(isinstance(f, _SourceFirst) for f in sys.meta_path):
        sys.meta_path.insert(0, _SourceFirst())
