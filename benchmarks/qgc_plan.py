"""QGroundControl's connect sequence and a flown plan against 10 simulated vehicles on one shared
port (the client and plan of tests/sim/test_qgc_connect.py: pymavlink over real UDP, virtual time),
timed in wall seconds per vehicle two ways:

- together: all 10 clients at once (each vehicle's wall time is the whole run's);
- one by one: each vehicle's sequence alone while all 10 stream (the 5 s of issue 13 apply here).

The simulator's own share of the time is printed too (its stepping, from the fleet's pacing
statistics); the rest is the pymavlink client (parsing every datagram, waking its waiters).
The last line is JSON: {"together_wall_s": float, "one_by_one_median_s": float,
"one_by_one_max_s": float, "sim_busy_s": float}.
"""

from __future__ import annotations

import asyncio
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests" / "sim"), str(ROOT / "tests")]  # the sim tests' conftest first

from conftest import MavClient, fleet_setups  # noqa: E402
from test_qgc_connect import N_VEHICLES, _connect_and_fly  # noqa: E402
from virtual_time import loop_clocks, run_in_virtual_time  # noqa: E402

from vehicle_sim.runner import SimFleet  # noqa: E402


async def _run(one_by_one: bool) -> tuple[list[float], float, float]:
    personalities = ["arducopter", "px4"] * (N_VEHICLES // 2)
    async with MavClient.opened() as gcs, \
            SimFleet(fleet_setups(personalities), gcs=gcs.address, shared_port=0, clock=loop_clocks()[1]) as fleet:
        to = fleet.addresses[1]
        started = time.perf_counter()
        jobs = [(i + 1, p, fleet.vehicles[i + 1].params) for i, p in enumerate(personalities)]
        if one_by_one:
            walls = []
            for sysid, personality, home in jobs:
                connect_s, fly_s = await _connect_and_fly(gcs, to, sysid, personality, home)
                walls.append(connect_s + fly_s)
        else:
            results = await asyncio.gather(*(_connect_and_fly(gcs, to, s, p, h) for s, p, h in jobs))
            walls = [c + f for c, f in results]
        return walls, time.perf_counter() - started, fleet.pacing.busy_real_s


def main() -> None:
    together, together_total_s, busy_together = run_in_virtual_time(_run(False))
    print(f"together: 10 vehicles in {together_total_s:.2f} s wall (per vehicle {min(together):.2f}-"
          f"{max(together):.2f} s), simulator busy {busy_together:.2f} s", flush=True)
    alone, alone_total_s, busy_alone = run_in_virtual_time(_run(True))
    print("one by one, each:", [round(w, 2) for w in alone])
    print(f"one by one: per vehicle median {statistics.median(alone):.2f} s, max {max(alone):.2f} s "
          f"({alone_total_s:.2f} s in all), simulator busy {busy_alone:.2f} s", flush=True)
    print(json.dumps({"together_wall_s": round(together_total_s, 2),
                      "one_by_one_median_s": round(statistics.median(alone), 2),
                      "one_by_one_max_s": round(max(alone), 2), "sim_busy_s": round(busy_together, 2)}))


if __name__ == "__main__":
    main()
