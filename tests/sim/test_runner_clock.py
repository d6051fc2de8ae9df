"""Clocks: scaled time from an injected monotonic source, and a virtual clock that never sleeps."""

from __future__ import annotations

import asyncio
import math
import time

import pytest

from vehicle_sim.clock import RealClock, ScaledClock, VirtualClock


class FakeMonotonic:
    def __init__(self) -> None:
        self.t_s = 100.0

    def __call__(self) -> float:
        return self.t_s


def test_scaled_clock_runs_speedup_times_real_time() -> None:
    real = FakeMonotonic()
    clock = ScaledClock(10.0, monotonic=real)
    assert clock.now_s() == 0.0
    real.t_s += 1.5
    assert clock.now_s() == pytest.approx(15.0)
    assert clock.real_s_until(25.0) == pytest.approx(1.0)
    clock.restart()
    assert clock.now_s() == 0.0


def test_real_clock_is_speedup_one() -> None:
    real = FakeMonotonic()
    clock = RealClock(monotonic=real)
    real.t_s += 2.0
    assert clock.now_s() == pytest.approx(2.0) and clock.speedup == 1.0


@pytest.mark.parametrize("speedup", [0.0, -1.0, math.inf, math.nan])
def test_scaled_clock_rejects_bad_speedup(speedup: float) -> None:
    with pytest.raises(ValueError, match="speedup"):
        ScaledClock(speedup)


@pytest.mark.realtime
def test_scaled_clock_sleeps_in_real_time_divided_by_speedup() -> None:
    async def body() -> float:
        clock = ScaledClock(50.0)
        started = time.monotonic()
        await clock.sleep_until(5.0)  # 5 vehicle s = 0.1 real s
        assert clock.now_s() >= 5.0
        return time.monotonic() - started

    elapsed_real_s = asyncio.run(body())
    assert 0.09 <= elapsed_real_s < 1.0


def test_virtual_clock_moves_only_when_told_and_never_sleeps() -> None:
    clock = VirtualClock()
    assert clock.now_s() == 0.0
    assert clock.advance(0.5) == 0.5
    assert clock.advance_to(0.25) == 0.5  # never backwards
    assert clock.advance_to(2.0) == 2.0
    with pytest.raises(ValueError):
        clock.advance(-1.0)

    async def body() -> float:
        started = time.monotonic()
        await clock.sleep_until(4 * 3600.0)
        return time.monotonic() - started

    assert asyncio.run(body()) < 0.5
    assert clock.now_s() == 4 * 3600.0
