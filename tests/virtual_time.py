"""Virtual time for asyncio tests over real sockets (trio's ``MockClock(autojump_threshold=0)``).

``run_in_virtual_time(main())`` runs a coroutine on an event loop whose clock, ``loop.time()``,
starts at 0 and jumps to the next timer whenever the loop has nothing else to do: no callback ready
and no socket readable. Real I/O still happens; a datagram sent to 127.0.0.1 is in the receiving
socket's queue before ``sendto`` returns (Linux delivers loopback traffic within the sender's system
call; tests/test_virtual_time.py checks it), so nothing is in flight when the clock jumps. A ground
station and a simulated fleet on this loop, each paced by a clock that reads ``loop.time()``
(``loop_clocks``), fly as fast as the CPU allows, and what they do depends on mission time only,
never on how loaded the machine is (the full cycle of tests/e2e/test_mission_udp.py writes the same
events and metrics bytes on an idle machine and beside three busy loops).
``asyncio.sleep``, ``wait_for`` timeouts and ``call_later`` run
in the same time, so a test's deadlines are in mission seconds (pytest-timeout bounds the wall).

For code that runs in the loop's thread only: a thread, a child process or a pty (whose bytes the
kernel passes on later) does not hold the clock back (MAVSDK, the ``gcs``/``vehicle-sim``
subprocesses stay on the real clock, marked ``realtime``). Computing takes no virtual time: while
a task keeps the loop busy (a flood that never sleeps), the clock stands still.
"""

from __future__ import annotations

import asyncio
import selectors
from collections.abc import Coroutine
from typing import Any, TypeVar

import gcs.edge.clock
import vehicle_sim.clock

T = TypeVar("T")


class _AutojumpSelector(selectors.DefaultSelector):
    """A selector that, instead of blocking until the next timer, moves virtual time to it."""

    def __init__(self) -> None:
        super().__init__()
        self.now_s = 0.0
        self.jumps = 0

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        ready = super().select(0)
        if ready or (timeout is not None and timeout <= 0):
            return ready
        if timeout is None:  # no timer at all: only I/O (or another thread) can wake the loop
            return super().select(None)
        self.now_s += timeout
        self.jumps += 1
        return []


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """A selector event loop on virtual time (seconds since the loop was made)."""

    def __init__(self) -> None:
        self._autojump = _AutojumpSelector()
        super().__init__(self._autojump)

    def time(self) -> float:
        return self._autojump.now_s

    @property
    def jumps(self) -> int:
        """How many times the clock jumped to the next timer."""
        return self._autojump.jumps


def run_in_virtual_time(main: Coroutine[Any, Any, T]) -> T:
    """``asyncio.run(main)`` on a ``VirtualTimeLoop``."""
    with asyncio.Runner(loop_factory=VirtualTimeLoop) as runner:
        return runner.run(main)


def loop_clocks(speedup: float = 1.0) -> tuple[gcs.edge.clock.ScaledClock, vehicle_sim.clock.ScaledClock]:
    """The service's and the fleet's clocks on the running loop's time (virtual on a
    ``VirtualTimeLoop``), both at ``speedup`` mission seconds per loop second, both at 0 now."""
    loop_time = asyncio.get_running_loop().time
    return (gcs.edge.clock.ScaledClock(speedup, monotonic=loop_time),
            vehicle_sim.clock.ScaledClock(speedup, monotonic=loop_time))
