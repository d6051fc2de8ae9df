"""The compiled simulator against its source: CPU per vehicle-second of stepping, side by side.

Which one runs is decided once per interpreter (`vehicle_sim.compiled`), so each sample is a fresh
process, compiled and `ECG_COMPILED=0` alternately, pinned to one CPU. Each steps a fleet of 120
ArduCopter and one of 120 PX4 vehicles (each personality's streams unasked, plus the station's 10 Hz
set, as `benchmarks/sim.py --streams firmware`) on the virtual clock, no sockets, and reports the
median of 7 one-second runs after a warm-up. Prints per personality the median over the samples of
each, and the ratio source / compiled. The last line is JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_SAMPLE = """
import json, os, statistics, sys, time
sys.path.insert(0, sys.argv[1]); sys.path.insert(0, sys.argv[1] + "/benchmarks")
if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
from vehicle_sim import compiled
from sim import _setups
from vehicle_sim.runner import VirtualFleet
setups = _setups(240, streams="firmware")
fleets = {name: VirtualFleet([s for s in setups if s.params.personality == name], seed=1, dt_s=0.1)
          for name in ("arducopter", "px4")}
out = {"status": compiled.STATUS}
for name, fleet in fleets.items():
    fleet.run(3.0)
    runs = []
    for _ in range(7):
        started = time.process_time()
        fleet.run(1.0)
        runs.append((time.process_time() - started) / len(fleet.vehicles) * 1e6)
    out[name] = statistics.median(runs)
print(json.dumps(out))
"""


def sample(compiled_on: bool) -> dict[str, float | str]:
    env = {**os.environ, "ECG_COMPILED": "1" if compiled_on else "0"}
    done = subprocess.run([sys.executable, "-c", _SAMPLE, str(ROOT)], env=env, capture_output=True, text=True,
                          check=True, timeout=600)
    result: dict[str, float | str] = json.loads(done.stdout.splitlines()[-1])
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pairs", type=int, default=4, help="alternated (compiled, source) samples")
    args = parser.parse_args()
    runs: dict[bool, list[dict[str, float | str]]] = {True: [], False: []}
    for i in range(args.pairs):
        for on in (True, False) if i % 2 == 0 else (False, True):
            runs[on].append(sample(on))
    status = str(runs[True][0]["status"])
    if not status.startswith("compiled"):
        raise SystemExit(f"the simulator is not compiled here ({status}): make compiled")
    result: dict[str, float] = {}
    for name in ("arducopter", "px4"):
        fast = statistics.median(float(r[name]) for r in runs[True])
        slow = statistics.median(float(r[name]) for r in runs[False])
        result[f"{name}_compiled_us"] = round(fast, 1)
        result[f"{name}_source_us"] = round(slow, 1)
        result[f"{name}_ratio"] = round(slow / fast, 2)
        print(f"{name:10s}: compiled {fast:6.0f} us CPU per vehicle-second, source {slow:6.0f} "
              f"(x{slow / fast:.2f}; medians of {args.pairs} processes each)")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
