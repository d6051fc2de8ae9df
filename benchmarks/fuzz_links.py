"""MAVLink fuzzing of both UDP ports, longer than the test (tests/faults/test_fuzz_udp.py).

1. The service: ``run_service`` on 127.0.0.1 (config/demo-3.yaml, no vehicles) gets ``--datagrams``
   seeded bad datagrams (``gcs.mavlink.fuzz``: random bytes, MAVLink 1/2 frames with bad CRC, cut
   short, wrong length, unknown ids, flipped bits, concatenated floods, benign strangers); then a
   valid HEARTBEAT from vehicle 1 must be handled within 5 s.
2. The simulator: one SimVehicle on its UDP port gets the same; then a valid COMMAND_LONG
   (REQUEST_MESSAGE) must be acknowledged. The vehicle must stay disarmed in its mode.

Prints per port: datagrams sent / received, wall time and rate, the drop counters, whether the
reader still answered and whether any state changed. The last line is JSON:
{"datagrams": int, "service_ok": bool, "sim_ok": bool, "service_rate_per_s": float,
 "sim_rate_per_s": float, "service_dropped": int, "sim_garbage_bytes": int}.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import socket
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from gcs.cli_mission import sim_config  # noqa: E402
from gcs.clock import ScaledClock  # noqa: E402
from gcs.config import load_config  # noqa: E402
from gcs.core import GroundStation  # noqa: E402
from gcs.mavlink.codec import MavlinkCodec  # noqa: E402
from gcs.mavlink.fuzz import MavlinkFuzzer  # noqa: E402
from gcs.mavlink.messages import CommandAck  # noqa: E402
from gcs.service import run_service  # noqa: E402
from gcs.simharness import sim_setups  # noqa: E402
from gcs.status import summary_line  # noqa: E402
from vehicle_sim.runner import SimFleet  # noqa: E402

CONFIG = Path(__file__).resolve().parents[1] / "config" / "demo-3.yaml"


def _udp() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    return sock


async def _flood(sock: socket.socket, address: tuple[str, int], fuzzer: MavlinkFuzzer, n: int) -> int:
    sent = 0
    for i, datagram in enumerate(fuzzer.datagrams(n)):
        try:
            sock.sendto(datagram, address)
            sent += 1
        except BlockingIOError:
            await asyncio.sleep(0.002)
        if i % 1000 >= 50:  # one read per loop iteration; a burst of 50 every 1000: a flood
            await asyncio.sleep(0)
    return sent


async def _until(predicate: Any, timeout_s: float) -> bool:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not predicate():
        if loop.time() > deadline:
            return False
        await asyncio.sleep(0.01)
    return True


async def fuzz_service(n: int, seed: int) -> dict[str, Any]:
    station = GroundStation(sim_config(load_config(CONFIG), 0))
    stop = asyncio.Event()
    ports: list[tuple[str, int]] = []
    task = asyncio.create_task(run_service(station, ScaledClock(1.0), stop=stop, install_signal_handlers=False,
                                           on_endpoints=lambda eps: ports.append(eps[0].local_address)))
    await _until(lambda: bool(ports), 10.0)
    fuzz, vehicle = _udp(), _udp()
    t0 = time.perf_counter()
    sent = await _flood(fuzz, ports[0], MavlinkFuzzer(seed), n)
    wall_s = time.perf_counter() - t0
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    vehicle.sendto(mav.heartbeat_encode(2, 3, 0, 4, 3, 3).pack(mav), ports[0])
    heard = await _until(lambda: station.fleet.records[1].heartbeat is not None, 5.0)
    stop.set()
    await asyncio.wait_for(task, 30.0)
    fuzz.close()
    vehicle.close()
    unchanged = ({vm.phase.value for vm in station.planner.vehicles} == {"standby"}
                 and all(station.fleet.records[s].heartbeat is None for s in (2, 3)))
    return {"sent": sent, "received": station.counters["datagrams_in"], "wall_s": wall_s, "answered": heard,
            "unchanged": unchanged, "counters": dict(station.codec.counters), "status": summary_line(station, 0.0)}


async def fuzz_sim(n: int, seed: int) -> dict[str, Any]:
    cfg = load_config(CONFIG)
    loop = asyncio.get_running_loop()
    gcs = _udp()
    fleet = SimFleet(sim_setups(cfg)[:1], gcs=gcs.getsockname(), speedup=1.0, seed=1)
    await fleet.start()
    try:
        sim = fleet.vehicles[1]
        mode = sim.mode_name
        fuzz = _udp()
        t0 = time.perf_counter()
        sent = await _flood(fuzz, fleet.addresses[1], MavlinkFuzzer(seed, (1,), cfg.link.gcs_system_id), n)
        wall_s = time.perf_counter() - t0
        mav = mavlink2.MAVLink(None, srcSystem=cfg.link.gcs_system_id, srcComponent=190)
        request = mav.command_long_encode(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0).pack(mav)
        codec, acked, deadline = MavlinkCodec(src_system=cfg.link.gcs_system_id), False, loop.time() + 5.0
        while not acked and loop.time() < deadline:
            gcs.sendto(request, fleet.addresses[1])
            await asyncio.sleep(0.2)
            while True:
                try:
                    data = gcs.recv(65535)
                except BlockingIOError:
                    break
                acked = acked or any(isinstance(f.message, CommandAck) and f.message.command == 512
                                     for f in codec.decode_frames(data))
        fuzz.close()
        return {"sent": sent, "received": sim.counters.received_messages, "wall_s": wall_s, "answered": acked,
                "unchanged": not sim.armed and sim.mode_name == mode, "garbage_bytes": sim.counters.garbage_bytes,
                "receive_errors": fleet.stepper.links[1].receive_errors}
    finally:
        await fleet.stop()
        gcs.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--datagrams", type=int, default=1_000_000)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    service = asyncio.run(fuzz_service(args.datagrams, args.seed))
    print(f"service: {service['sent']} sent, {service['received']} read in {service['wall_s']:.1f} s "
          f"({service['sent'] / service['wall_s']:.0f}/s); answered={service['answered']} "
          f"unchanged={service['unchanged']}")
    print(f"  {service['status']}")
    print(f"  codec counters: {service['counters']}")
    sim = asyncio.run(fuzz_sim(args.datagrams, args.seed + 1))
    print(f"simulator: {sim['sent']} sent in {sim['wall_s']:.1f} s ({sim['sent'] / sim['wall_s']:.0f}/s); "
          f"answered={sim['answered']} unchanged={sim['unchanged']} garbage={sim['garbage_bytes']} B "
          f"receive_errors={sim['receive_errors']}")
    dropped = sum(v for k, v in service["counters"].items() if k not in ("frames", "encoded", "mavlink1", "skipped_bytes"))
    print(json.dumps({"datagrams": args.datagrams,
                      "service_ok": bool(service["answered"] and service["unchanged"]),
                      "sim_ok": bool(sim["answered"] and sim["unchanged"] and sim["receive_errors"] == 0),
                      "service_rate_per_s": round(service["sent"] / service["wall_s"]),
                      "sim_rate_per_s": round(sim["sent"] / sim["wall_s"]),
                      "service_dropped": dropped, "sim_garbage_bytes": sim["garbage_bytes"]}))


if __name__ == "__main__":
    main()
