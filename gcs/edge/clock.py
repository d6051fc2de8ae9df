"""Mission clocks for the asyncio edge. Pure code never reads these: it is handed ``now_s``.

- ``ScaledClock(speedup)``: mission time = speedup x real time elapsed since start (1.0: real time).
  Pairs with a simulated fleet running at the same speedup, whose vehicles stamp time_boot_ms in
  their own (scaled) time.
  ``monotonic`` is the time source it scales (``time.monotonic``; a test hands it the event
  loop's time to run the service on a virtual-time loop, beside a fleet on the same time).
- Virtual time (as fast as the CPU allows) is not a clock here: ``gcs.lab.harness`` drives the
  station and the vehicles in lockstep and passes each step's time in.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable


class ScaledClock:
    """Monotonic mission time in seconds, running ``speedup`` times faster than the wall."""

    def __init__(self, speedup: float = 1.0, start_s: float = 0.0,
                 monotonic: Callable[[], float] = time.monotonic) -> None:
        if not speedup > 0:
            raise ValueError(f"speedup must be > 0, got {speedup}")
        self.speedup = float(speedup)
        self._monotonic = monotonic
        self._t0_wall_s = monotonic()
        self._start_s = float(start_s)

    def now_s(self) -> float:
        return self._start_s + (self._monotonic() - self._t0_wall_s) * self.speedup

    async def sleep_until(self, mission_t_s: float) -> None:
        """Sleep until the mission clock reads ``mission_t_s`` (returns at once if it has passed)."""
        delay_s = (mission_t_s - self.now_s()) / self.speedup
        await asyncio.sleep(max(0.0, delay_s))
