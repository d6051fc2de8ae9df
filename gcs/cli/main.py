"""The ``gcs`` command (also ``python -m gcs``): ``battery fit | run | sim | demo | experiment | sitl up``.

Each subcommand lives in its own module and registers itself with ``add_parser(subparsers)``;
this module only assembles them and turns a ``GcsError`` into one line on stderr (``gcs: error:
...``) and an exit code: 2 for bad input (a config, a file, an argument, a battery log: every
error that is also a ``ValueError``, as argparse's usage errors), 1 for a failure in the field
(a link that cannot open, a command refused).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from gcs.cli import battery, demo, mission, sitl
from gcs.common.errors import GcsError

_COMMAND_MODULES = (battery, mission, demo, sitl)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gcs",
        description="Persistent energy-aware coverage with docking over MAVLink.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in _COMMAND_MODULES:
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
        print(f"gcs: error: {' '.join(str(exc).split())}", file=sys.stderr)  # one line, whatever the message
        return 2 if isinstance(exc, ValueError) else 1
    except KeyboardInterrupt:
        return 130

