"""Simulator benchmark: vehicles one process keeps in real time, and the virtual clock's speed.

1. Real time, one core: N vehicles stream 10 Hz telemetry (SYS_STATUS, LOCAL_POSITION_NED,
   GLOBAL_POSITION_INT, BATTERY_STATUS, EXTENDED_SYS_STATE; HEARTBEAT 1 Hz: what the station asks
   for; with `--streams firmware` on top of what each personality streams unasked, PX4's
   MAVLINK_MODE_NORMAL set and its messages beside each HEARTBEAT) over UDP to a sink
   socket on 127.0.0.1, paced by SimFleet at a 0.1 s tick (= the telemetry period). N keeps up when
   the pacing loop is busy <= 90% of the wall time, its mean lag is < 10% of a tick and vehicle
   time is less than a tick behind the clock at the end (an overloaded SimFleet runs slower than
   real time rather than bursting). The process's CPU share is printed too: on a machine shared with
   other work, "busy" (wall time in the loop) exceeds "cpu" (time actually on the core). N is grown by
   doubling, then bisected; each trial runs 6 s (60 ticks). Fleets of up to 250 vehicles share
   the event loop (system ids are 1..254 per fleet). The process is pinned to one CPU.
   The sink stands for the ground station. By default (`--sink process`) a child process empties
   it every 5 ms from a 4 MB buffer, on the other CPUs when there are any, so that it takes every
   datagram and the simulator's core does only the simulator's work (its sends and the kernel's
   loopback delivery they cause). `--sink inline` is the method before 2026-12-24: the
   simulator's own loop empties it every 50 ms from the default buffer, which at a few hundred
   vehicles overflows between drains, so most datagrams are dropped by the kernel (cheaply) and
   the figure flatters the simulator.
2. Virtual clock: 7 vehicles, same telemetry, lockstep at 0.1 s, no ground station in the loop.
   By default the full 4 simulated hours are run; a shorter --virtual-span-s is extrapolated
   linearly (and the output says so).

The first line says whether the simulator runs compiled (`vehicle_sim.compiled`; `ECG_COMPILED=0`
runs it from source, for a side-by-side). The last line is JSON: {"simulator": str, "streams": str,
"sink": str, "realtime_vehicles_one_core": int, "virtual_4h_7_vehicles_wall_s": float}.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vehicle_sim import compiled  # noqa: E402
from vehicle_sim.autopilot.personality import personality_for  # noqa: E402
from vehicle_sim.fleet import VehicleSetup  # noqa: E402
from vehicle_sim.params import VehicleParams  # noqa: E402
from vehicle_sim.runner import SimFleet, VirtualFleet  # noqa: E402

TELEMETRY_HZ = 10.0
TELEMETRY_IDS = (1, 32, 33, 147, 245)
FLEET_MAX = 250
FOUR_HOURS_S = 4 * 3600.0


STREAMS = ("station", "firmware")


def _setups(count: int, first_id: int = 1, streams: str = "station") -> list[VehicleSetup]:
    """ArduCopter and PX4 vehicles in turn, streaming the station's set (`streams` "station") or the
    personality's defaults with the station's set on top ("firmware")."""
    station = {msg_id: TELEMETRY_HZ for msg_id in TELEMETRY_IDS}
    setups = []
    for i in range(count):
        personality = "arducopter" if i % 2 == 0 else "px4"
        defaults = personality_for(personality).default_streams_hz if streams == "firmware" else {}
        setups.append(VehicleSetup(VehicleParams(system_id=first_id + i, personality=personality,
                                                 home_lat_deg=47.3977 + 1e-5 * i,
                                                 stream_rates_hz={**defaults, **station})))
    return setups


SINKS = ("process", "inline")
SINK_RCVBUF_BYTES = 4 << 20
"""The sink's receive buffer (the kernel caps it at net.core.rmem_max): 50 ms of 1000 vehicles'
datagrams, so that a sink drained between ticks drops nothing."""
SINK_POLL_S = 0.005
_DRAIN = """
import select, socket, sys
sink = socket.socket(fileno=int(sys.argv[1]))
sink.setblocking(False)
poll_s = float(sys.argv[2])
buf = bytearray(65536)
count = 0
while True:
    if select.select([sys.stdin], [], [], poll_s)[0]:
        if not sys.stdin.readline():
            break  # the parent closed stdin: report
        count = 0  # a line: the measured window starts
    try:
        while True:
            sink.recv_into(buf)
            count += 1
    except BlockingIOError:
        pass
print(count, flush=True)
"""


class _SinkProcess:
    """A child process that empties the sink socket every `SINK_POLL_S` (counting datagrams) until
    `stop()`, on the CPUs other than the simulator's when the machine has any. It polls rather than
    waits on the socket, as a station busy between ticks does: a reader waiting on the socket
    would be woken by nearly every datagram, at the sender's expense."""

    def __init__(self, sink: socket.socket) -> None:
        self._proc = subprocess.Popen([sys.executable, "-c", _DRAIN, str(sink.fileno()), str(SINK_POLL_S)],
                                      pass_fds=(sink.fileno(),), stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        if hasattr(os, "sched_getaffinity"):
            others = set(range(os.cpu_count() or 1)) - os.sched_getaffinity(0)
            if others:
                os.sched_setaffinity(self._proc.pid, others)

    def mark(self) -> None:
        """The measured window starts: count from now."""
        assert self._proc.stdin is not None
        self._proc.stdin.write(b"\n")
        self._proc.stdin.flush()

    def stop(self) -> int:
        """Stop the child (waited for); the datagrams it received since `mark()`."""
        out, _ = self._proc.communicate(timeout=30)
        if self._proc.returncode != 0 or not out.strip().isdigit():
            raise RuntimeError(f"the sink process failed (exit {self._proc.returncode}, output {out!r})")
        return int(out)


async def _realtime_run(count: int, duration_real_s: float, tick_s: float, streams: str,
                        sink_mode: str = "process") -> dict[str, float]:
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setblocking(False)
    drain = None
    if sink_mode == "process":
        sink.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, SINK_RCVBUF_BYTES)
        drain = _SinkProcess(sink)
    fleets: list[SimFleet] = []
    remaining = count
    while remaining > 0:
        size = min(FLEET_MAX, remaining)
        fleets.append(SimFleet(_setups(size, streams=streams), gcs=sink.getsockname(), tick_s=tick_s,
                               seed=len(fleets) + 1))
        remaining -= size
    received = 0
    try:
        await asyncio.gather(*(fleet.start() for fleet in fleets))
        started = time.monotonic()
        cpu_started = time.process_time()
        if drain is not None:
            drain.mark()
        while time.monotonic() - started < duration_real_s:
            await asyncio.sleep(0.05)
            if drain is not None:
                continue
            # recv only, no parsing; most datagrams overflow the buffer between drains (see above)
            try:
                while True:
                    sink.recv(4096)
                    received += 1
            except BlockingIOError:
                pass
        wall_s = time.monotonic() - started
        cpu_s = time.process_time() - cpu_started
        busy_s = sum(f.pacing.busy_real_s for f in fleets)
        ticks = sum(f.pacing.ticks for f in fleets)
        mean_lag_s = sum(f.pacing.total_lag_s for f in fleets) / max(1, ticks)
        behind_s = max(f.pacing.behind_s for f in fleets)
        sent = sum(sum(c["downlink"]["delivered"] for c in f.counters().values()) for f in fleets)
        vehicle_s = min(f.now_s() for f in fleets)
    finally:
        await asyncio.gather(*(fleet.stop() for fleet in fleets))
        if drain is not None:
            received = drain.stop()
        sink.close()
    return {"vehicles": count, "wall_s": wall_s, "busy_fraction": busy_s / wall_s,
            "mean_lag_tick_fraction": mean_lag_s / tick_s, "behind_tick_fraction": behind_s / tick_s,
            "cpu_fraction": cpu_s / wall_s, "datagrams_per_s": sent / wall_s, "sink_received_per_s": received / wall_s,
            "vehicle_s": vehicle_s}


def keeps_up(result: dict[str, float]) -> bool:
    return (result["busy_fraction"] <= 0.9 and result["mean_lag_tick_fraction"] < 0.1
            and result["behind_tick_fraction"] < 1.0)


def realtime_capacity(duration_real_s: float, tick_s: float, start: int, limit: int, streams: str = "station",
                      sink_mode: str = "process") -> int:
    def trial(count: int) -> bool:
        result = asyncio.run(_realtime_run(count, duration_real_s, tick_s, streams, sink_mode))
        ok = keeps_up(result)
        print(f"realtime N={count:5d}: busy {100 * result['busy_fraction']:5.1f}%  "
              f"cpu {100 * result['cpu_fraction']:5.1f}%  "
              f"lag {100 * result['mean_lag_tick_fraction']:5.1f}% of tick  "
              f"behind {100 * result['behind_tick_fraction']:5.1f}% of tick  "
              f"{result['datagrams_per_s']:8.0f} datagrams/s ({result['sink_received_per_s']:8.0f} at the sink)  "
              f"-> {'keeps up' if ok else 'falls behind'}", flush=True)
        return ok

    good, bad = 0, None
    count = start
    while count <= limit:
        if trial(count):
            good = count
            count *= 2
        else:
            bad = count
            break
    if bad is None:
        return good
    low, high = good, bad
    while high - low > max(5, low // 20):
        middle = (low + high) // 2
        if trial(middle):
            low = middle
        else:
            high = middle
    return low


def virtual_wall_s(span_s: float, dt_s: float, streams: str = "station") -> float:
    fleet = VirtualFleet(_setups(7, streams=streams), seed=1, dt_s=dt_s)
    started = time.perf_counter()
    cpu_started = time.process_time()
    delivered = fleet.run(span_s)
    wall_s = time.perf_counter() - started
    cpu_s = time.process_time() - cpu_started
    print(f"virtual: 7 vehicles, {span_s:.0f} simulated s at dt {dt_s} s in {wall_s:.2f} s wall, "
          f"{cpu_s:.2f} s CPU ({delivered} datagrams, {span_s / wall_s:.0f}x real time)", flush=True)
    return wall_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trial-s", type=float, default=6.0,
                        help="real seconds per real-time trial (3 before 2026-12-24: 30 ticks, where one stall of "
                             "the machine decided a trial)")
    parser.add_argument("--tick", type=float, default=0.1, help="pacing tick in the real-time trials (s)")
    parser.add_argument("--start", type=int, default=50, help="first N tried")
    parser.add_argument("--limit", type=int, default=3200, help="largest N tried")
    parser.add_argument("--virtual-span-s", type=float, default=FOUR_HOURS_S,
                        help="simulated seconds timed for the virtual run (extrapolated to 4 h)")
    parser.add_argument("--virtual-dt", type=float, default=0.1, help="lockstep step of the virtual run (s)")
    parser.add_argument("--streams", choices=STREAMS, default="station",
                        help="station: the station's 10 Hz set only; firmware: each personality's defaults too")
    parser.add_argument("--sink", choices=SINKS, default="process",
                        help="process: a child process drains the sink (default); inline: the simulator's loop does")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    print(f"simulator: {compiled.STATUS}", flush=True)
    capacity = realtime_capacity(args.trial_s, args.tick, args.start, args.limit, args.streams, args.sink)
    wall_s = virtual_wall_s(args.virtual_span_s, args.virtual_dt, args.streams)
    four_hours_s = wall_s * FOUR_HOURS_S / args.virtual_span_s
    how = "measured" if args.virtual_span_s >= FOUR_HOURS_S else f"extrapolated from {args.virtual_span_s:.0f} s"
    print(f"virtual 4 h for 7 vehicles: {four_hours_s:.1f} s wall ({how})")
    print(json.dumps({"simulator": compiled.STATUS, "streams": args.streams, "sink": args.sink,
                      "realtime_vehicles_one_core": capacity, "virtual_4h_7_vehicles_wall_s": round(four_hours_s, 2)}))


if __name__ == "__main__":
    main()
