"""Command line: ``gcs battery fit | run | sim | demo | experiment``.

Each subcommand lives in its own module and registers itself with ``add_parser(subparsers)``;
this file only assembles them, so that ``gcs --help`` stays cheap to import.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from gcs.errors import GcsError

# (module, what it adds); a module missing here means the feature is not built yet.
_COMMAND_MODULES = (
    "gcs.battery_cli",
    "gcs.cli_mission",
    "gcs.cli_demo",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gcs",
        description="Persistent energy-aware coverage with docking over MAVLink.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue
        module.add_parser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except GcsError as exc:
        print(f"gcs: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
