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
    """``mode`` is abstract: :data:`GUIDED` (the profile maps it to the firmware's mode)."""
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
    system_id: int
    action_id: int


Action = Arm | Disarm | SetMode | Takeoff | Land
