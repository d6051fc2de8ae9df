"""The contract between the SITL launcher (``gcs.lab.sitl.fleet``) and a firmware backend.

The launcher plans one :class:`Instance` per configured vehicle (in config order: index i,
system id ``vehicles[i].system_id``, home at that vehicle's base projected from the config's
``origin``, MAVLink sent to the vehicle's ``udpin`` port, the mission's speedup, a working
directory of its own) and asks the backend for everything firmware-specific.

How a backend plugs in: write a class with the members of :class:`Firmware` (a ``name`` and
the ``autopilots`` kinds it flies;
``check`` of a binary or tree; ``bench_params`` for a mission; ``launch`` of one instance
returning a :class:`Launch`: argv, extra environment, files to write in the working directory
first; ``bench_connection`` of one instance: a connection string for a second MAVLink link the
bench uses to set parameters), and register it in ``BACKENDS`` below under its ``--firmware``
name. The launcher never looks inside a Launch: it writes the files, starts ``argv`` with the
environment under a waiting parent shell in a new session, in the instance's working
directory, with stdout/stderr to ``firmware.log`` there, and stops it by process group.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from gcs.common.errors import ConfigError
from gcs.config.schema import MissionConfig
from gcs.mavlink.autopilots import AutopilotKind


@dataclass(frozen=True)
class Home:
    """Where an instance boots: geodetic, altitude AMSL metres, heading degrees from north."""
    lat_deg: float
    lon_deg: float
    alt_m: float
    heading_deg: float = 0.0


@dataclass(frozen=True)
class Instance:
    """One SITL process of the fleet.

    ``index`` counts from the fleet's first instance number (a firmware offsets its ports by it);
    ``autopilot`` the vehicle's configured kind;
    ``gcs_host``/``gcs_port`` where its MAVLink goes (the station's ``udpin`` port);
    ``speedup`` vehicle time / wall time; ``workdir`` its own folder (EEPROM, logs, firmware.log)."""
    index: int
    system_id: int
    autopilot: AutopilotKind
    home: Home
    gcs_host: str
    gcs_port: int
    speedup: float
    workdir: Path


@dataclass(frozen=True)
class Launch:
    """How to start one instance: ``argv`` (argv[0] an executable path), ``env`` added to the
    launcher's environment, ``files`` (name relative to the working directory -> text) written
    before the start."""
    argv: tuple[str, ...]
    env: Mapping[str, str] = field(default_factory=dict)
    files: Mapping[str, str] = field(default_factory=dict)


class Firmware(Protocol):
    """What the launcher asks of a firmware backend (see the module docstring)."""

    name: str
    """The ``--firmware`` name (``arducopter``, ``px4``)."""
    autopilots: frozenset[AutopilotKind]
    """The config's ``vehicles[].autopilot`` kinds it flies (the launcher refuses a vehicle configured otherwise)."""

    def check(self, binary: Path) -> None:
        """Refuse what cannot be launched (``ConfigError`` naming ``--binary``): a missing or
        non-executable binary, a tree without the files a launch needs."""

    def bench_params(self, cfg: MissionConfig) -> Mapping[str, float]:
        """Parameters every instance boots with for this mission (before the station sets its
        own failsafes): whatever a bench that forces voltages and emulates swaps needs."""

    def launch(self, binary: Path, instance: Instance, params: Mapping[str, float]) -> Launch:
        """The command, environment and files that start ``instance`` with ``params``."""

    def bench_connection(self, instance: Instance) -> str:
        """A connection string (``gcs.config.connection`` grammar) for a second MAVLink link to
        ``instance``, apart from the station's."""


BACKENDS: dict[str, Callable[[], Firmware]] = {}
"""``--firmware`` name -> a factory of its backend; each backend module registers itself."""


def firmware_named(name: str) -> Firmware:
    """The backend for ``--firmware name`` (``ConfigError`` naming ``--firmware`` if none)."""
    _load_builtin_backends()
    factory = BACKENDS.get(name)
    if factory is None:
        raise ConfigError("--firmware", f"unknown firmware '{name}' (one of {', '.join(sorted(BACKENDS))})")
    return factory()


def _load_builtin_backends() -> None:
    from gcs.lab.sitl import arducopter, px4, vehiclesim  # noqa: F401  (each registers itself)
