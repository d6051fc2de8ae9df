"""A flood of valid-looking strangers' HEARTBEATs over UDP (issue 12: "50 000 valid HEARTBEATs from
1 000 random system ids in 1.4 s"), for tests/security/test_flood_udp.py and benchmarks/flood.py.

``stranger_heartbeats(n, seed)`` builds ``n`` distinct, CRC-valid MAVLink 2 autopilot HEARTBEATs
(quadrotor, ArduPilot) with random system ids 1..255 (so some claim the fleet's own ids), component
ids and sequence numbers; ``Flooder`` sends them round robin from ``sources`` sockets in bursts of
``rate x burst_period_s`` every ``burst_period_s`` of its clock (the running loop's: on a virtual
clock the flood lands in bursts at fixed mission times). The callers judge the figures.
"""

from __future__ import annotations

import asyncio
import random
import socket

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA = 2, 3


def stranger_heartbeats(count: int, seed: int = 12) -> list[bytes]:
    """``count`` valid HEARTBEAT datagrams from random (system id, component id) senders."""
    rng = random.Random(seed)
    out = []
    for _ in range(count):
        mav = mavlink2.MAVLink(None, srcSystem=rng.randint(1, 255), srcComponent=rng.randint(1, 255))
        mav.seq = rng.randint(0, 255)
        out.append(bytes(mav.heartbeat_encode(MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA, 0x81, 4, 4, 3)
                         .pack(mav)))
    return out


class Flooder:
    """Sends ``datagrams`` round robin to ``target`` from ``sources`` local UDP sockets."""

    def __init__(self, target: tuple[str, int], datagrams: list[bytes], sources: int = 4) -> None:
        self.target = target
        self.datagrams = datagrams
        self.sockets = []
        for _ in range(sources):
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setblocking(False)
            sock.bind(("127.0.0.1", 0))
            self.sockets.append(sock)
        self.sent = 0
        self.send_errors = 0

    @property
    def addresses(self) -> list[tuple[str, int]]:
        """The flood's source addresses."""
        return [sock.getsockname()[:2] for sock in self.sockets]

    def burst(self, count: int) -> None:
        """Send ``count`` datagrams now."""
        datagrams, sockets, target = self.datagrams, self.sockets, self.target
        n, k = len(datagrams), len(sockets)
        for i in range(self.sent, self.sent + count):
            try:
                sockets[i % k].sendto(datagrams[i % n], target)
            except OSError:  # a full send buffer: that datagram is not sent
                self.send_errors += 1
        self.sent += count

    async def run(self, rate_per_s: float, duration_s: float, burst_period_s: float = 0.01) -> int:
        """Flood at ``rate_per_s`` for ``duration_s`` of the loop's clock; returns datagrams sent."""
        loop = asyncio.get_running_loop()
        start = loop.time()
        due = 0.0
        sent_before = self.sent
        while loop.time() - start < duration_s:
            due += rate_per_s * burst_period_s
            self.burst(int(due) - (self.sent - sent_before))
            await asyncio.sleep(burst_period_s)
        return self.sent - sent_before

    def close(self) -> None:
        for sock in self.sockets:
            sock.close()
