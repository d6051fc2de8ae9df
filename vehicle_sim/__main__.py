"""`vehicle-sim`: simulated MAVLink quadrotors on UDP, from a fleet YAML.

    vehicle-sim --fleet config/fleet-3.yaml --gcs 127.0.0.1:14550 [--shared-port 14560]
                [--speedup 10] [--duration 600]

Without --shared-port every vehicle gets its own socket and sends to --gcs (like SITL's
`--out`/udpclient); with it, all vehicles share that port. Prints where each vehicle listens, then a
status line every --status-interval seconds; Ctrl-C stops cleanly.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import sys
import time
from collections.abc import Sequence
from typing import TextIO

from vehicle_sim import compiled
from vehicle_sim.fleet import setups_from_config
from vehicle_sim.fleet_config import FleetConfigError, load_fleet_config
from vehicle_sim.runner import SimFleet, parse_address
from vehicle_sim.vehicle import SimVehicle


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vehicle-sim", description=__doc__.split("\n\n")[0])
    parser.add_argument("--fleet", required=True, help="fleet YAML (e.g. config/fleet-3.yaml)")
    parser.add_argument("--gcs", action="append", type=parse_address, default=None, metavar="HOST:PORT",
                        help="ground station address to send to (repeatable; default 127.0.0.1:14550 "
                             "without --shared-port, none with it: replies go to whoever sends)")
    parser.add_argument("--shared-port", type=int, default=None, metavar="PORT",
                        help="put every vehicle on this one UDP port")
    parser.add_argument("--bind-host", default="127.0.0.1", help="local address to bind (0.0.0.0 for all)")
    parser.add_argument("--speedup", type=float, default=1.0, help="vehicle seconds per real second")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after this many vehicle seconds (default: run until Ctrl-C)")
    parser.add_argument("--tick", type=float, default=0.02, metavar="S", help="physics/telemetry tick, vehicle s")
    parser.add_argument("--seed", type=int, default=None, help="override the fleet YAML's seed")
    parser.add_argument("--status-interval", type=float, default=1.0, metavar="S",
                        help="real seconds between status lines (0: none)")
    return parser


def _vehicle_brief(vehicle: SimVehicle) -> str:
    """Mode, armed, altitude and true pack voltage of one vehicle."""
    altitude_m = -vehicle.state.pos_ned_m[2] + 0.0  # no "-0.0"
    armed = "armed" if vehicle.armed else "disarmed"
    return f"{vehicle.mode_name} {armed} alt {altitude_m:.1f}m {vehicle.voltage_v:.2f}V"


def status_line(fleet: SimFleet) -> str:
    """One line: vehicle time, pacing, and per vehicle its state, datagrams out/in, (signing) the
    frames it rejected and (if any) the steps in which it raised."""
    counters = fleet.counters()
    pieces = [f"t={fleet.now_s():8.1f}s", f"busy={100 * fleet.pacing.busy_fraction():4.1f}%"]
    for sid, vehicle in fleet.vehicles.items():
        down = counters[sid]["downlink"]
        up = counters[sid]["uplink"]
        signing = "" if vehicle.signer is None else f" sig-rejected {vehicle.counters.signing_rejected}"
        broken = counters[sid]["advance_errors"]
        failing = f" FAILING: {broken} steps raised (see the log)" if broken else ""
        pieces.append(f"[{sid} {_vehicle_brief(vehicle)} tx {down['delivered']} rx {up['delivered']}{signing}{failing}]")
    return " ".join(pieces)


async def serve(args: argparse.Namespace, out: TextIO | None = None) -> None:
    """Run the fleet the arguments describe until --duration or cancellation."""
    out = sys.stdout if out is None else out
    config = load_fleet_config(args.fleet)
    gcs = args.gcs if args.gcs is not None else ([] if args.shared_port is not None else [("127.0.0.1", 14550)])
    fleet = SimFleet(
        setups_from_config(config),
        gcs=gcs,
        shared_port=args.shared_port,
        bind_host=args.bind_host,
        speedup=args.speedup,
        tick_s=args.tick,
        seed=config.seed if args.seed is None else args.seed,
    )
    await fleet.start()
    try:
        targets = ", ".join(f"{h}:{p}" for h, p in gcs) or "whoever sends to them"
        for sid, (host, port) in fleet.addresses.items():
            spec = next(v for v in config.vehicles if v.system_id == sid)
            print(f"vehicle {sid} ({spec.personality}) listening on {host}:{port} -> {targets}", file=out)
        print(f"speedup {args.speedup:g}, tick {fleet.tick_s:g} s vehicle time, {compiled.STATUS}; Ctrl-C to stop",
              file=out, flush=True)
        end_s = None if args.duration is None else args.duration
        next_status = time.monotonic() + args.status_interval
        while fleet.running:
            if end_s is not None and fleet.now_s() >= end_s:
                break
            wait_real_s = 0.1
            if end_s is not None:
                wait_real_s = min(wait_real_s, max(0.0, (end_s - fleet.now_s()) / args.speedup))
            await asyncio.sleep(wait_real_s)
            if args.status_interval > 0 and time.monotonic() >= next_status:
                print(status_line(fleet), file=out, flush=True)
                next_status += args.status_interval
    finally:
        await fleet.stop()
        print(status_line(fleet), file=out)
        print("stopped", file=out, flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if not args.speedup > 0:
        print("vehicle-sim: --speedup must be > 0", file=sys.stderr)
        return 2
    try:
        with contextlib.suppress(KeyboardInterrupt):
            asyncio.run(serve(args))
    except FleetConfigError as exc:
        print(f"vehicle-sim: {args.fleet}: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"vehicle-sim: cannot open a socket: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
