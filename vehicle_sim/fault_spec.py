"""The link fault settings of one vehicle (`Faults`), and the two directions of a link: plain data,
validated and normalised when made (from a fleet YAML or by hand). `vehicle_sim.faults` applies
them; it is compiled (`vehicle_sim.compiled`), this is not, so that a settings object is made by the
ordinary Python rules (any iterable of directions, windows as lists, ints for floats).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

__all__ = ["PERFECT_LINK", "Direction", "Faults"]


class Direction(str, Enum):
    """Which way a channel carries datagrams."""

    UPLINK = "uplink"  # ground station -> vehicle
    DOWNLINK = "downlink"  # vehicle -> ground station


@dataclass(frozen=True)
class Faults:
    """Fault knobs for one vehicle's link; the default is a perfect link.

    Probabilities are per datagram in [0, 1]; times are vehicle time in seconds.
    `blackout_windows_s` are half-open [start_s, end_s) spans in which the vehicle's outgoing
    datagrams are lost; `silent_after_s` is the time from which nothing goes in or out.
    """

    loss_prob: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    duplicate_prob: float = 0.0
    reorder_prob: float = 0.0
    reorder_window_s: float = 0.2
    blackout_windows_s: tuple[tuple[float, float], ...] = ()
    silent_after_s: float | None = None
    directions: frozenset[Direction] = field(
        default_factory=lambda: frozenset({Direction.UPLINK, Direction.DOWNLINK})
    )

    def __post_init__(self) -> None:
        for name in ("loss_prob", "duplicate_prob", "reorder_prob"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
                raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}")
        for name in ("delay_s", "jitter_s", "reorder_window_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite time >= 0 s, got {value!r}")
        windows = tuple((float(start), float(end)) for start, end in self.blackout_windows_s)
        for start_s, end_s in windows:
            if not (math.isfinite(start_s) and math.isfinite(end_s) and end_s > start_s):
                raise ValueError(f"blackout window must have end_s > start_s, got {(start_s, end_s)!r}")
        object.__setattr__(self, "blackout_windows_s", tuple(sorted(windows)))
        if self.silent_after_s is not None and not math.isfinite(self.silent_after_s):
            raise ValueError(f"silent_after_s must be finite or None, got {self.silent_after_s!r}")
        object.__setattr__(self, "directions", frozenset(Direction(d) for d in self.directions))

    def random_knobs_active(self, direction: Direction) -> bool:
        """Whether loss, delay, jitter, duplication or reordering act on `direction`."""
        if direction not in self.directions:
            return False
        return (
            self.loss_prob > 0.0
            or self.delay_s > 0.0
            or self.jitter_s > 0.0
            or self.duplicate_prob > 0.0
            or self.reorder_prob > 0.0
        )

    def in_blackout(self, now_s: float) -> bool:
        """Whether `now_s` falls in a telemetry blackout window."""
        return any(start_s <= now_s < end_s for start_s, end_s in self.blackout_windows_s)

    def is_silent(self, now_s: float) -> bool:
        """Whether the vehicle's radio is dead at `now_s`."""
        return self.silent_after_s is not None and now_s >= self.silent_after_s


PERFECT_LINK = Faults()
