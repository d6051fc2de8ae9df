"""Benchmark: per-message decode and encode cost of the ground codec, fast path against pymavlink.

For each hot telemetry message (one frame per datagram, as vehicles send them) it times
``MavlinkCodec.decode_frames`` with the fast decoders and with them switched off (pymavlink's
decode plus the typed conversion), and the setpoint/heartbeat encoders against pymavlink's
``*_encode(...).pack``. Both sides run in this process, interleaved, so the ratio holds on a
loaded machine; figures are medians of ``--repeats`` rounds, in microseconds per message.

Usage: ``python benchmarks/codec_paths.py [--number 20000] [--repeats 5]``. The last line is JSON.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import timeit
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from gcs.mavlink.codec import MavlinkCodec  # noqa: E402


def _frames() -> dict[str, bytes]:
    mav = mavlink2.MAVLink(None, srcSystem=3, srcComponent=1)
    msgs = {
        "HEARTBEAT": mav.heartbeat_encode(2, 3, 209, 4, 4),
        "SYS_STATUS": mav.sys_status_encode(1, 1, 1, 0, 11650, 1500, 80, 0, 0, 0, 0, 0, 0),
        "LOCAL_POSITION_NED": mav.local_position_ned_encode(123456, 1.5, -0.5, -2.0, 0.3, 0.1, 0.0),
        "GLOBAL_POSITION_INT": mav.global_position_int_encode(123456, 473977123, 85456321, 2000, 2000, 12, -5, 0, 65535),
        "BATTERY_STATUS": mav.battery_status_encode(0, 1, 1, 2500, [11650] + [65535] * 9, 1500, -1, -1, 80, 0, 0,
                                                    [0, 0, 0, 0]),
        "EXTENDED_SYS_STATE": mav.extended_sys_state_encode(0, 2),
        "COMMAND_ACK": mav.command_ack_encode(511, 0, 0, 0, 255, 190),
    }
    return {name: bytes(m.pack(mav)) for name, m in msgs.items()}


def _us(fn: Callable[[], Any], number: int) -> float:
    return timeit.timeit(fn, number=number) / number * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--number", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    fast, slow = MavlinkCodec(), MavlinkCodec()
    slow._fast_decoders = {}
    rows: dict[str, dict[str, float]] = {}
    for name, frame in _frames().items():
        assert fast.decode_frames(frame) == slow.decode_frames(frame)
        f, s = [], []
        for _ in range(args.repeats):
            f.append(_us(lambda frame=frame: fast.decode_frames(frame), args.number))
            s.append(_us(lambda frame=frame: slow.decode_frames(frame), args.number))
        rows[f"decode {name}"] = {"fast_us": statistics.median(f), "pymavlink_us": statistics.median(s)}
    codec = MavlinkCodec()
    ref = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    vel = (0.5, -0.25, 0.1)
    encoders = {
        "encode SET_POSITION_TARGET_LOCAL_NED": (
            lambda: codec.encode_velocity_setpoint(3, vel, 123456),
            lambda: ref.set_position_target_local_ned_encode(123456, 3, 1, 1, 0x0DC7, 0.0, 0.0, 0.0, *vel,
                                                             0.0, 0.0, 0.0, 0.0, 0.0).pack(ref)),
        "encode HEARTBEAT": (codec.encode_heartbeat, lambda: ref.heartbeat_encode(6, 8, 0, 0, 4).pack(ref)),
    }
    for name, (mine, theirs) in encoders.items():
        f, s = [], []
        for _ in range(args.repeats):
            f.append(_us(mine, args.number))
            s.append(_us(theirs, args.number))
        rows[name] = {"fast_us": statistics.median(f), "pymavlink_us": statistics.median(s)}
    print(f"{'':40s} {'fast us':>8s} {'pymavlink us':>13s} {'ratio':>6s}")
    for name, r in rows.items():
        print(f"{name:40s} {r['fast_us']:8.2f} {r['pymavlink_us']:13.2f} {r['pymavlink_us'] / r['fast_us']:6.1f}x")
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
