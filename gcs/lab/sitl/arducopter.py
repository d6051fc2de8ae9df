"""The ArduCopter SITL backend (facts measured on 4.5.4: /work/shared/SITL.md, README "Flying real SITL").

Instance i runs ``arducopter -S -w --model quad --speedup N -I i --sysid SYSID --home
LAT,LON,ALT,HDG --serial0 udpclient:HOST:PORT --defaults copter.parm,bench.parm`` in its working
directory (EEPROM wiped at every start: the parameters are the defaults files', nothing left from
an earlier run). ``copter.parm`` is the ArduPilot tree's ``Tools/autotest/default_params/copter.parm``
(the tree is found from a binary at ``TREE/build/sitl/bin/arducopter``, or given). Besides the
station's link the instance serves TCP 5760+10i (serial0's default, unused) and 5762+10i
(serial1): the bench's second link.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

from gcs.common.errors import ConfigError
from gcs.config.schema import MissionConfig
from gcs.lab.sitl.firmware import BACKENDS, Instance, Launch
from gcs.mavlink.autopilots import AutopilotKind

DEFAULTS_IN_TREE = Path("Tools/autotest/default_params/copter.parm")
BENCH_PARM = "bench.parm"
SERIAL1_TCP_BASE = 5762
PORT_STRIDE = 10
"""ArduPilot SITL offsets every port of instance ``-I i`` by 10 i."""


def tree_of(binary: Path) -> Path:
    """The ArduPilot source tree of a waf-built SITL binary (``TREE/build/sitl/bin/arducopter``)."""
    return binary.resolve().parents[3]


class ArduCopter:
    """ArduCopter SITL (``--model quad``); ``defaults`` the copter.parm to boot with (None: the
    binary's tree's)."""

    name = "arducopter"
    autopilots = frozenset({AutopilotKind.ARDUCOPTER})

    def __init__(self, defaults: Path | None = None) -> None:
        self.defaults = defaults

    def defaults_file(self, binary: Path) -> Path:
        return self.defaults if self.defaults is not None else tree_of(binary) / DEFAULTS_IN_TREE

    def check(self, binary: Path) -> None:
        if not binary.is_file() or not os.access(binary, os.X_OK):
            raise ConfigError("--binary", f"{binary} is not an executable file (build it with "
                                          "tools/sitl/build_arducopter.sh: TREE/build/sitl/bin/arducopter)")
        defaults = self.defaults_file(binary)
        if not defaults.is_file():
            raise ConfigError("--defaults", f"{defaults} not found: give the ArduPilot tree's "
                                            f"{DEFAULTS_IN_TREE} (the binary is not in a tree's build/sitl/bin)")

    def bench_params(self, cfg: MissionConfig) -> Mapping[str, float]:
        """A bench that forces pack voltages and emulates swaps: the simulated pack (unlimited
        capacity with ``--model quad``: it holds whatever ``SIM_BATT_VOLTAGE`` says) starts at the
        mission's charged voltage, and ArduCopter's own battery failsafe, which latches and
        blocks re-arming after a forced low voltage, is off until the station sets its own."""
        return {"SIM_BATT_VOLTAGE": cfg.mission.charged_voltage_v, "BATT_LOW_VOLT": 0.0, "BATT_CRT_VOLT": 0.0}

    def launch(self, binary: Path, instance: Instance, params: Mapping[str, float]) -> Launch:
        h = instance.home
        argv = (str(binary.resolve()), "-S", "-w", "--model", "quad", "--speedup", f"{instance.speedup:g}",
                "-I", str(instance.index), "--sysid", str(instance.system_id),
                "--home", f"{h.lat_deg:.8f},{h.lon_deg:.8f},{h.alt_m:.2f},{h.heading_deg:.1f}",
                "--serial0", f"udpclient:{instance.gcs_host}:{instance.gcs_port}",
                "--defaults", f"{self.defaults_file(binary).resolve()},{BENCH_PARM}")
        parm = "".join(f"{name} {value:g}\n" for name, value in sorted(params.items()))
        return Launch(argv=argv, files={BENCH_PARM: parm})

    def bench_connection(self, instance: Instance) -> str:
        return f"tcp:127.0.0.1:{SERIAL1_TCP_BASE + PORT_STRIDE * instance.index}"


BACKENDS[ArduCopter.name] = ArduCopter
