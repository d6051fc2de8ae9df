"""What the mission asks of one vehicle, firmware-neutral: the vocabulary between the mission
machine (``gcs.mission``, which decides them) and the MAVLink layer (``gcs.mavlink.profiles``,
whose per-firmware profile turns each into a COMMAND_LONG). Pure data.

``action_id`` ties an action to its result (``gcs.mission.types.ActionResult``).
"""

from __future__ import annotations

from dataclasses import dataclass

GUIDED = "guided"
"""The one abstract mode of :class:`SetMode`: where velocity setpoints fly (ArduCopter GUIDED,
PX4 OFFBOARD; the profile names it)."""
HOLD = "hold"
"""The autopilot's own position hold, which a launch may need before it arms (PX4 AUTO.LOITER:
after a disarm PX4 is back in its last user mode, OFFBOARD, where it refuses to arm)."""


@dataclass(frozen=True)
class Arm:
    system_id: int
    action_id: int


@dataclass(frozen=True)
class Disarm:
    system_id: int
    action_id: int


@dataclass(frozen=True)
class SetMode:
    """``mode`` is abstract: :data:`GUIDED` or :data:`HOLD` (the profile maps it to the firmware's mode)."""
    system_id: int
    mode: str
    action_id: int


@dataclass(frozen=True)
class Takeoff:
    """Climb to ``altitude_m`` above home."""
    system_id: int
    altitude_m: float
    action_id: int


@dataclass(frozen=True)
class Land:
    """Land; the profile aims it at the vehicle's base where the firmware takes a position."""
    system_id: int
    action_id: int


Action = Arm | Disarm | SetMode | Takeoff | Land
