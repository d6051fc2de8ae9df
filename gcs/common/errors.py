"""Error types of the ground station: one root, so callers can catch everything we raise.

    GcsError
    ├── ConfigError          a mission/fleet/battery config is invalid (names the field)
    ├── GeometryError        a region, density or generator set the control core cannot use
    ├── BatteryModelError    a voltage model cannot be fitted, loaded or inverted
    ├── LinkError            a MAVLink endpoint cannot be opened or used
    └── CommandError         a command was denied, failed or timed out (names command and vehicle)
        └── CommandTimeout   no COMMAND_ACK after every retry
"""

from __future__ import annotations


class GcsError(Exception):
    """Root of every error the ground station raises on purpose."""


class ConfigError(GcsError, ValueError):
    """A configuration value is invalid; ``field`` is the dotted path of the offending key."""

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        super().__init__(f"{field}: {message}")


class GeometryError(GcsError, ValueError):
    """The control core was handed geometry it cannot use (non-convex region, bad shapes...)."""


class BatteryModelError(GcsError, ValueError):
    """A battery voltage model cannot be fitted, loaded or inverted."""


class LinkError(GcsError):
    """A MAVLink link cannot be opened or used."""


class CommandError(GcsError):
    """A vehicle refused or failed a command."""

    def __init__(self, system_id: int, command: str, message: str) -> None:
        self.system_id = system_id
        self.command = command
        super().__init__(f"vehicle {system_id}: {command}: {message}")


class CommandTimeout(CommandError):
    """No acknowledgement arrived after every retry."""
