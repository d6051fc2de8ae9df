"""Compile the simulator's hot modules (``vehicle_sim.compiled.MODULES``) with mypyc, in place.

    python tools/build_compiled.py [--require] [--force | --clean]

``make`` runs it after installing and whenever a simulator source changes; it does nothing while the
stamp matches the sources (``--force`` builds anyway). It needs mypyc
(part of mypy, in the ``test`` extra) and a C compiler with the Python headers; without them it says
what is missing and leaves the simulator on its sources (exit 0; with ``--require`` exit 1). It
removes the stamp and the old extension modules first (a process that has them loaded keeps its
copy), builds in ``build/mypyc`` on two jobs, and writes ``vehicle_sim/_compiled.stamp`` last, so a
half-finished build is never used. ``--clean`` only removes them. mypyc reads the project's mypy
settings from pyproject.toml; the sources must pass ``mypy --strict`` (they do: ``make lint``).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import shutil
import sys
import sysconfig
import time
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]
BUILD_DIR = ROOT / "build" / "mypyc"
GROUP = "vehicle_sim_native"
"""mypyc's group: its shared library (``compiled.GROUP_LIBRARY``) is built at the project root,
beside the package, where ``compiled.activate()`` loads it from."""


def _compiled_module() -> ModuleType:
    """vehicle_sim/compiled.py by path: importing the package would load the modules we replace."""
    spec = importlib.util.spec_from_file_location("_vehicle_sim_compiled", ROOT / "vehicle_sim" / "compiled.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def missing_prerequisites() -> list[str]:
    """What the build needs and this machine lacks (empty: it can build)."""
    missing = []
    if importlib.util.find_spec("mypyc") is None:
        missing.append("mypyc (pip install mypy)")
    cc = (sysconfig.get_config_var("CC") or "cc").split()[0]
    if shutil.which(os.environ.get("CC", cc).split()[0]) is None:
        missing.append(f"a C compiler ({cc})")
    if not (Path(sysconfig.get_paths()["include"]) / "Python.h").is_file():
        missing.append(f"the Python headers (Python.h in {sysconfig.get_paths()['include']})")
    return missing


def clean(compiled: ModuleType) -> int:
    """Remove the stamp, then the extension modules and the group library; how many files."""
    removed = 0
    stamp: Path = compiled.STAMP
    if stamp.exists():
        stamp.unlink()
        removed += 1
    for path in [*compiled.built_extensions(), *ROOT.glob(f"{GROUP}__mypyc*")]:
        path.unlink()  # unlinked, not overwritten: a running process keeps its mapped copy
        removed += 1
    return removed


def build(compiled: ModuleType) -> None:
    from mypyc.build import mypycify
    from setuptools import Distribution

    sources = [str(compiled.source_path(m).relative_to(ROOT)) for m in compiled.MODULES]
    extensions = mypycify(sources, opt_level="3", group_name=GROUP, target_dir=str(BUILD_DIR), multi_file=True)
    # A bare Distribution: setup() would read pyproject.toml, whose metadata is for pip, not for this.
    dist = Distribution({"name": GROUP, "ext_modules": extensions})
    dist.script_args = ["--quiet", "build_ext", "--inplace", "--parallel", "2", "--build-temp", str(BUILD_DIR / "temp"),
                        "--build-lib", str(BUILD_DIR / "lib")]
    dist.parse_command_line()
    dist.run_commands()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--require", action="store_true", help="fail (exit 1) if it cannot build")
    parser.add_argument("--force", action="store_true", help="build even if the build is current")
    parser.add_argument("--clean", action="store_true", help="only remove the compiled modules")
    args = parser.parse_args()
    compiled = _compiled_module()
    if args.clean:
        print(f"build_compiled: removed {clean(compiled)} files; the simulator runs from source")
        return 0
    current = compiled.STAMP.is_file() and compiled.STAMP.read_text().strip() == compiled.sources_digest()
    if current and len(compiled.built_extensions()) == len(compiled.MODULES) and not args.force:
        compiled.STAMP.touch()  # for make: checked against the sources now
        print("build_compiled: the compiled simulator is current")
        return 0
    missing = missing_prerequisites()
    if missing:
        clean(compiled)
        print(f"build_compiled: cannot compile the simulator here (missing {', '.join(missing)}); "
              "it runs from source, about 2x slower per vehicle", file=sys.stderr)
        return 1 if args.require else 0
    started = time.monotonic()
    clean(compiled)
    os.chdir(ROOT)  # mypyc names the modules from paths relative to here, and reads pyproject's [tool.mypy]
    build(compiled)
    missing_built = len(compiled.MODULES) - len(compiled.built_extensions())
    if missing_built or compiled.group_library() is None:
        print(f"build_compiled: {missing_built} modules were not built", file=sys.stderr)
        return 1
    compiled.STAMP.write_text(compiled.sources_digest() + "\n")
    print(f"build_compiled: {len(compiled.MODULES)} modules compiled in {time.monotonic() - started:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
