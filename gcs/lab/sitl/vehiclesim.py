"""The bundled simulator as a SITL firmware (``--firmware vehicle-sim``): one ``vehicle-sim``
process per vehicle, started, homed and stopped exactly as a real SITL instance is.

It rehearses the SITL workflow (``gcs sitl up`` in one terminal, ``gcs run`` in another) without
building a firmware, and lets the regular test suite check the launcher itself. ``--binary`` is
the Python interpreter that has this package (it runs ``-m vehicle_sim``). Each instance writes
a one-vehicle fleet YAML (its home, the configured personality, any bench parameters as firmware
parameters set at boot) and listens on UDP 15760+10i, where the bench's second link sends.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path

from gcs.common.errors import ConfigError
from gcs.config.schema import MissionConfig
from gcs.lab.sitl.firmware import BACKENDS, Instance, Launch
from gcs.mavlink.autopilots import AutopilotKind

FLEET_FILE = "fleet.yaml"
PORT_BASE = 15760
PORT_STRIDE = 10


class VehicleSim:
    """``vehicle-sim`` per instance; either personality. ``vehicle_params``: fields of the
    simulator's ``VehicleParams`` for every instance (e.g. ``{"prearm_wait_s": 42}``: a boot as
    real ArduCopter SITL boots)."""

    name = "vehicle-sim"
    autopilots = frozenset({AutopilotKind.ARDUCOPTER, AutopilotKind.PX4})

    def __init__(self, vehicle_params: Mapping[str, object] | None = None) -> None:
        self.vehicle_params = dict(vehicle_params or {})

    def check(self, binary: Path) -> None:
        if not binary.is_file() or not os.access(binary, os.X_OK):
            raise ConfigError("--binary", f"{binary} is not an executable file (vehicle-sim: a Python interpreter "
                                          "with this package installed)")

    def bench_params(self, cfg: MissionConfig) -> Mapping[str, float]:
        return {}

    def launch(self, binary: Path, instance: Instance, params: Mapping[str, float]) -> Launch:
        h = instance.home
        vehicle: dict[str, object] = {"system_id": instance.system_id, "personality": instance.autopilot.value,
                                      "home": {"ned_m": [0.0, 0.0]}, "port": PORT_BASE + PORT_STRIDE * instance.index}
        extra: dict[str, object] = dict(self.vehicle_params)
        if params:
            extra["firmware_params"] = dict(params)
        if extra:
            vehicle["params"] = extra
        fleet = {"origin": {"lat_deg": h.lat_deg, "lon_deg": h.lon_deg, "alt_m": h.alt_m}, "vehicles": [vehicle]}
        argv = (str(binary), "-m", "vehicle_sim", "--fleet", FLEET_FILE, "--gcs",
                f"{instance.gcs_host}:{instance.gcs_port}", "--speedup", f"{instance.speedup:g}",
                "--status-interval", "0")
        return Launch(argv=argv, files={FLEET_FILE: json.dumps(fleet, indent=1) + "\n"})  # JSON is YAML

    def bench_connection(self, instance: Instance) -> str:
        return f"udpout:127.0.0.1:{PORT_BASE + PORT_STRIDE * instance.index}"


BACKENDS[VehicleSim.name] = VehicleSim
