"""``gcs sitl up``: the mission's fleet as real SITL autopilots, in the foreground until Ctrl-C.

One instance per configured vehicle (``gcs.lab.sitl.fleet``): homes at the bases, the config's
system ids, MAVLink to each vehicle's ``udpin`` port, the firmware's bench parameters. Fly it
from another terminal with ``gcs run --config SAME.yaml --speedup SAME``. Ctrl-C or SIGTERM stops
every instance (by process group) and waits for each; an instance that exits by itself ends the
command with status 1.
"""

from __future__ import annotations

import argparse
import signal
import time
from pathlib import Path
from types import FrameType
from typing import Any

from gcs.common.errors import ConfigError
from gcs.config.loader import load_config
from gcs.lab.sitl.firmware import Firmware, firmware_named
from gcs.lab.sitl.fleet import SitlFleet, plan_instances

POLL_S = 0.2


def add_parser(subparsers: Any) -> None:
    sitl = subparsers.add_parser("sitl", help="real SITL autopilots for a mission (gcs sitl up)")
    sub = sitl.add_subparsers(dest="sitl_command", metavar="SUBCOMMAND")
    up = sub.add_parser("up", help="start one SITL instance per configured vehicle; Ctrl-C stops them all")
    up.add_argument("--config", required=True, type=Path, help="mission YAML (needs an origin: and udpin connections)")
    up.add_argument("--firmware", default="arducopter", help="the firmware backend (default arducopter)")
    up.add_argument("--binary", type=Path, default=None,
                    help="the SITL binary (ArduCopter: TREE/build/sitl/bin/arducopter; "
                         "PX4: TREE/build/px4_sitl_default/bin/px4)")
    up.add_argument("--source", type=Path, default=None,
                    help="PX4: the source tree tools/sitl/build_px4.sh built (instead of --binary)")
    up.add_argument("--drain-s", type=float, default=None,
                    help="PX4: SIM_BAT_DRAIN, armed seconds from charged to empty (default 300)")
    up.add_argument("--speedup", type=float, default=1.0, help="vehicle time / wall time (default 1)")
    up.add_argument("--workdir", type=Path, default=None,
                    help="one folder per instance under it (default runs/sitl-<time>)")
    up.add_argument("--defaults", type=Path, default=None,
                    help="ArduCopter: the copter.parm to boot with (default: the binary's tree's)")
    up.add_argument("--first-instance", type=int, default=0,
                    help="instance number of the first vehicle (ports offset by it: two fleets side by side)")
    up.set_defaults(func=cmd_up)

    def usage(args: argparse.Namespace) -> int:
        sitl.print_help()
        return 2

    sitl.set_defaults(func=usage)


def make_firmware(args: argparse.Namespace) -> Firmware:
    firmware = firmware_named(args.firmware)
    if args.defaults is not None:
        if args.firmware != "arducopter":
            raise ConfigError("--defaults", f"only for --firmware arducopter (got {args.firmware})")
        from gcs.lab.sitl.arducopter import ArduCopter
        firmware = ArduCopter(defaults=args.defaults)
    if args.drain_s is not None:
        if args.firmware != "px4":
            raise ConfigError("--drain-s", f"only for --firmware px4 (got {args.firmware})")
        from gcs.lab.sitl.px4 import PX4
        firmware = PX4(drain_s=args.drain_s)
    return firmware


def binary_of(args: argparse.Namespace) -> Path:
    """``--binary``, or PX4's in the ``--source`` tree (one of the two)."""
    if args.source is not None:
        if args.firmware != "px4":
            raise ConfigError("--source", f"only for --firmware px4 (got {args.firmware}): give --binary")
        if args.binary is not None:
            raise ConfigError("--source", "give --source or --binary, not both")
        from gcs.lab.sitl.px4 import binary_of_tree
        return binary_of_tree(args.source)
    if args.binary is None:
        raise ConfigError("--binary", "required (the SITL binary; PX4: or --source TREE)")
    return Path(args.binary)


def cmd_up(args: argparse.Namespace) -> int:
    if not 0 <= args.first_instance <= 200:
        raise ConfigError("--first-instance", f"must be 0 .. 200, got {args.first_instance}")
    cfg = load_config(args.config)
    firmware = make_firmware(args)
    binary = binary_of(args)
    workdir = args.workdir or Path("runs") / f"sitl-{time.strftime('%Y%m%d-%H%M%S')}"
    plan = plan_instances(cfg, firmware, workdir, speedup=args.speedup, first_index=args.first_instance)
    stop: list[int] = []

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.append(signum)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with SitlFleet(firmware, binary, plan, firmware.bench_params(cfg), workdir) as fleet:
            for r in fleet.running:
                i = r.instance
                print(f"gcs sitl: instance {i.index} sysid {i.system_id} pgid {r.pgid} home "
                      f"{i.home.lat_deg:.7f},{i.home.lon_deg:.7f} -> udp {i.gcs_host}:{i.gcs_port}; "
                      f"bench {firmware.bench_connection(i)}; log {i.workdir / 'firmware.log'}", flush=True)
            print(f"gcs sitl: {len(plan)} {firmware.name} instances at speedup {args.speedup:g}; Ctrl-C stops them",
                  flush=True)
            while not stop:
                gone = fleet.exited()
                if gone:
                    for inst, code in gone:
                        print(f"gcs sitl: instance {inst.index} (sysid {inst.system_id}) exited with status {code}; "
                              f"see {inst.workdir / 'firmware.log'}", flush=True)
                    return 1
                time.sleep(POLL_S)  # watching child processes; the signal handler ends the loop
        print(f"gcs sitl: stopped {len(plan)} instances", flush=True)
        return 0
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)

