"""Compile the simulator's hot modules (``vehicle_sim.compiled.MODULES``) with mypyc.

    python tools/build_compiled.py [--require] [--force | --clean]

``make`` runs it after installing and whenever a simulator source changes; it does nothing while the
build matches the sources (``--force`` builds anyway). It needs mypyc (part of mypy, in the ``test``
extra), setuptools, and a C compiler with the Python headers; without them it says what is missing
and the simulator runs from source (exit 0; with ``--require`` exit 1).

The build goes to ``vehicle_sim.compiled.build_dir()`` (``build/compiled/<interpreter>/``), never
beside the sources. It digests the sources first, compiles into a fresh directory, writes the digest
there as the stamp, refuses the result if a source changed meanwhile, and only then renames the
directory into place: a process importing meanwhile sees the old build or none, never half of one.
mypyc reads the project's mypy settings from pyproject.toml; the sources pass ``mypy --strict``.
"""

from __future__ import annotations

import argparse
import fcntl
import importlib.util
import os
import shutil
import sys
import time
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]
GROUP = "vehicle_sim_native"
"""mypyc's group: its shared library is ``compiled.GROUP_LIBRARY`` at the top of the build."""


def _compiled_module() -> ModuleType:
    """vehicle_sim/compiled.py by path: importing the package would load the modules being built."""
    spec = importlib.util.spec_from_file_location("_vehicle_sim_compiled", ROOT / "vehicle_sim" / "compiled.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def is_current(compiled: ModuleType) -> bool:
    directory: Path = compiled.build_dir()
    return not compiled.missing_extensions(directory) and compiled.stamp_of(directory) == compiled.sources_digest()


def build(compiled: ModuleType, out_dir: Path) -> None:
    """Compile into out_dir (the C sources and objects under build/mypyc)."""
    from mypyc.build import mypycify
    from setuptools import Distribution

    work = ROOT / "build" / "mypyc" / sys.implementation.cache_tag
    sources = [str(compiled.source_path(m).relative_to(ROOT)) for m in compiled.MODULES]
    extensions = mypycify(sources, opt_level="3", group_name=GROUP, target_dir=str(work), multi_file=True)
    # A bare Distribution: setup() would read pyproject.toml, whose metadata is for pip, not for this.
    dist = Distribution({"name": GROUP, "ext_modules": extensions})
    dist.script_args = ["--quiet", "build_ext", "--parallel", "2", "--build-temp", str(work / "temp"),
                        "--build-lib", str(out_dir)]
    dist.parse_command_line()
    dist.run_commands()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--require", action="store_true", help="fail (exit 1) if it cannot build")
    parser.add_argument("--force", action="store_true", help="build even if the build is current")
    parser.add_argument("--clean", action="store_true", help="only remove the compiled build")
    args = parser.parse_args()
    compiled = _compiled_module()
    final: Path = compiled.build_dir()
    for stray in compiled.stray_extensions():  # an in-place build's leftovers: a plain import prefers them
        stray.unlink()
        print(f"build_compiled: removed {stray} (left beside the sources by an older build)")
    if args.clean:
        shutil.rmtree(final, ignore_errors=True)
        print(f"build_compiled: removed {final}; the simulator runs from source")
        return 0
    (ROOT / "build").mkdir(exist_ok=True)
    final.parent.mkdir(parents=True, exist_ok=True)
    with open(ROOT / "build" / f".compiled-{sys.implementation.cache_tag}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # one build at a time: they share build/mypyc
        return _build_locked(args, compiled, final)


def _build_locked(args: argparse.Namespace, compiled: ModuleType, final: Path) -> int:
    if is_current(compiled) and not args.force:
        (final / compiled.STAMP_NAME).touch()  # for make: checked against the sources now
        print("build_compiled: the compiled simulator is current")
        return 0
    missing = compiled.missing_prerequisites()
    if missing:
        shutil.rmtree(final, ignore_errors=True)
        print(f"build_compiled: cannot compile the simulator here (missing {', '.join(missing)}); "
              "it runs from source, about 2x slower per vehicle", file=sys.stderr)
        return 1 if args.require else 0
    started = time.monotonic()
    os.chdir(ROOT)  # mypyc names the modules from paths relative to here, and reads pyproject's [tool.mypy]
    digest = compiled.sources_digest()
    fresh = final.with_name(f".{final.name}.building-{os.getpid()}")
    shutil.rmtree(fresh, ignore_errors=True)
    try:
        build(compiled, fresh)
        absent = compiled.missing_extensions(fresh)
        if absent:
            print(f"build_compiled: not built: {', '.join(absent)}", file=sys.stderr)
            return 1
        if compiled.sources_digest() != digest:
            print("build_compiled: a source changed during the build; run it again", file=sys.stderr)
            return 1
        (fresh / compiled.STAMP_NAME).write_text(digest + "\n")
        old = final.with_name(f".{final.name}.old-{os.getpid()}")
        if final.exists():
            final.rename(old)  # a running process keeps the files it has mapped
        fresh.rename(final)
        shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(fresh, ignore_errors=True)
    print(f"build_compiled: {len(compiled.MODULES)} modules compiled into {final} in {time.monotonic() - started:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
