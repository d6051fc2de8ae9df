"""Clocks for the simulator: vehicle (simulation) time in seconds since the clock started.

- `RealClock`: vehicle time is real elapsed time.
- `ScaledClock(speedup)`: vehicle time is `speedup` x real elapsed time; vehicles stamp
  time_boot_ms in this time, so a ground station must time things from the stamps.
- `VirtualClock`: time moves only when told (`advance`, `advance_to`); `sleep_until` jumps
  instead of waiting, for in-process lockstep runs that go as fast as the CPU allows.

Every clock has `now_s()` and `async sleep_until(t_s)`; the runner's pacing loop uses only these.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable
from typing import Protocol


class Clock(Protocol):
    """What the pacing loop needs from a clock."""

    @property
    def speedup(self) -> float:
        """Vehicle seconds per real second (math.inf for a virtual clock)."""
        ...

    def now_s(self) -> float:
        """Vehicle time in seconds since the clock started."""
        ...

    async def sleep_until(self, t_s: float) -> None:
        """Return once vehicle time has reached `t_s`."""
        ...


class ScaledClock:
    """Vehicle time = `speedup` x real time elapsed since construction (or `restart`)."""

    def __init__(self, speedup: float = 1.0, monotonic: Callable[[], float] = time.monotonic) -> None:
        if not (math.isfinite(speedup) and speedup > 0.0):
            raise ValueError(f"speedup must be a finite number > 0, got {speedup!r}")
        self._speedup = float(speedup)
        self._monotonic = monotonic
        self._t0_real_s = monotonic()

    @property
    def speedup(self) -> float:
        return self._speedup

    def restart(self) -> None:
        """Make vehicle time 0 now."""
        self._t0_real_s = self._monotonic()

    def now_s(self) -> float:
        return (self._monotonic() - self._t0_real_s) * self._speedup

    def real_s_until(self, t_s: float) -> float:
        """Real seconds until vehicle time `t_s` (negative if already past)."""
        return (t_s - self.now_s()) / self._speedup

    async def sleep_until(self, t_s: float) -> None:
        delay_real_s = self.real_s_until(t_s)
        await asyncio.sleep(max(0.0, delay_real_s))


class RealClock(ScaledClock):
    """Vehicle time is real time since construction."""

    def __init__(self, monotonic: Callable[[], float] = time.monotonic) -> None:
        super().__init__(1.0, monotonic)


class VirtualClock:
    """Time that moves only when told to; never sleeps."""

    def __init__(self, start_s: float = 0.0) -> None:
        self._now_s = float(start_s)

    @property
    def speedup(self) -> float:
        return math.inf

    def now_s(self) -> float:
        return self._now_s

    def advance(self, dt_s: float) -> float:
        """Move time forward by `dt_s` (>= 0); returns the new time."""
        if not dt_s >= 0.0:
            raise ValueError(f"dt_s must be >= 0, got {dt_s!r}")
        self._now_s += dt_s
        return self._now_s

    def advance_to(self, t_s: float) -> float:
        """Move time forward to `t_s` (no-op if already there or past); returns the new time."""
        if t_s > self._now_s:
            self._now_s = float(t_s)
        return self._now_s

    async def sleep_until(self, t_s: float) -> None:
        """Jump to `t_s` and let other tasks run once (trio's autojump, in spirit)."""
        self.advance_to(t_s)
        await asyncio.sleep(0)
