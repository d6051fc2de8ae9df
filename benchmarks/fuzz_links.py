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
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gcs.config.loader import load_config  # noqa: E402
from gcs.edge.status import summary_line  # noqa: E402
from gcs.lab.fuzzrun import fuzz_service, fuzz_sim  # noqa: E402
from gcs.mavlink.fuzz import MavlinkFuzzer  # noqa: E402

CONFIG = Path(__file__).resolve().parents[1] / "config" / "demo-3.yaml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--datagrams", type=int, default=1_000_000)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    cfg = load_config(CONFIG)
    service = asyncio.run(fuzz_service(cfg, MavlinkFuzzer(args.seed), args.datagrams, answer_timeout_s=5.0))
    station = service["station"]
    service["answered"] = service["heard"]
    service["unchanged"] = ({vm.phase.value for vm in station.planner.vehicles} == {"standby"}
                            and all(station.fleet.records[s].heartbeat is None for s in (2, 3)))
    service["counters"] = dict(station.codec.counters)
    service["status"] = summary_line(station, 0.0)
    print(f"service: {service['sent']} sent, {service['received']} read in {service['wall_s']:.1f} s "
          f"({service['sent'] / service['wall_s']:.0f}/s); answered={service['answered']} "
          f"unchanged={service['unchanged']}")
    print(f"  {service['status']}")
    print(f"  codec counters: {service['counters']}")
    fuzzer = MavlinkFuzzer(args.seed + 1, (1,), cfg.link.gcs_system_id)
    sim = asyncio.run(fuzz_sim(cfg, fuzzer, args.datagrams, answer_timeout_s=5.0))
    sim.update(answered=sim["acked"], unchanged=not sim["armed"] and sim["mode"] == sim["mode_before"],
               garbage_bytes=sim["garbage"], receive_errors=sim["errors"])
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
