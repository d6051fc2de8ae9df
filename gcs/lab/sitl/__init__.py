"""Real autopilots as a fleet: N SITL instances of a firmware for one mission config.

``firmware`` holds the firmware-neutral contract (an :class:`~gcs.lab.sitl.firmware.Instance`
planned per configured vehicle, the :class:`~gcs.lab.sitl.firmware.Firmware` protocol a backend
implements, the :class:`~gcs.lab.sitl.firmware.Launch` it returns); ``fleet`` plans the instances
from the config (homes at the bases, sysids, the station's port) and runs them, each under a
waiting parent shell in its own session, stopped by process group; ``bench`` is a second MAVLink
link to an instance for what a bench does by hand (parameters such as ``SIM_BATT_VOLTAGE``);
``arducopter`` is the ArduCopter backend. Part of ``gcs.lab``: imports ``gcs.edge`` and below.
"""

from __future__ import annotations

from gcs.lab.sitl.firmware import BACKENDS, Firmware, Home, Instance, Launch, firmware_named

__all__ = ["BACKENDS", "Firmware", "Home", "Instance", "Launch", "firmware_named"]
