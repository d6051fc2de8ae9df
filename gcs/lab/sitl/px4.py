"""The PX4 SITL backend: v1.14.3 with SIH, its own physics inside the px4 process (no Gazebo).

Build: ``tools/sitl/build_px4.sh --source TREE`` gives ``TREE/build/px4_sitl_default/bin/px4``,
its startup scripts in ``../etc`` (``check`` wants both). Instance i runs, in its working
directory, ``px4 -i i -d -w WORKDIR ETC`` with ``PX4_SYS_AUTOSTART=10040`` (sihsim_quadx),
``PX4_SIMULATOR=sihsim``, ``PX4_HOME_LAT/LON`` as integers of deg * 1e7 (v1.14 copies them into
the INT32 ``SIH_LOC_LAT0/LON0`` verbatim) and, away from 1x, ``PX4_SIM_SPEED_FACTOR`` (SIH's
lockstep loop runs that many times real time). Parameters and the dataman file are removed first,
so each start is a fresh vehicle, as ArduCopter's ``-w``.

The startup script sources ``px4-rc.params`` and ``px4-rc.mavlink`` from ``PATH`` before its own
folder, so the working directory (first on ``PATH``) holds both:

- ``px4-rc.params``: ``MAV_SYS_ID``, ``SIH_LOC_H0`` (home altitude), the bench parameters and,
  away from 1x, PX4's datalink/offboard timeouts back at their defaults: rcS lengthens them by the
  speed factor for a ground station that runs on the wall clock, while the station runs on the
  same scaled clock as the vehicle.
- ``px4-rc.mavlink``: PX4's own GCS link (local port 18570+i) sent to the station's host and
  port instead of 14550, and PX4's API link (local port 14580+i), the bench's second link
  (``udpout`` to that port: PX4 answers the address it last heard). The GCS link streams PX4's
  normal-mode set (about 60 messages a second), as a vehicle on a telemetry radio does: the stock
  file adds seven streams at 50 Hz for SITL viewers (420 datagrams a second an instance, 1260 at
  3x), which cost the station its control rate on two busy cores (an unbound vehicle's heartbeats
  still get through the stranger budget, ``gcs.station.intake``, however much that address streams). The payload,
  gimbal and SIH-display links are left out (nothing listens to them).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

from gcs.common.errors import ConfigError
from gcs.config.schema import MissionConfig
from gcs.lab.sitl.firmware import BACKENDS, Instance, Launch
from gcs.mavlink.autopilots import AutopilotKind

BINARY_IN_TREE = Path("build/px4_sitl_default/bin/px4")
AUTOSTART_SIH_QUADX = "10040"
GCS_LOCAL_PORT_BASE = 18570
API_LOCAL_PORT_BASE = 14580
API_REMOTE_PORT_BASE = 14540
CELLS = 3
"""The mission's voltages (config/battery/lipo3s-hover.yaml, charged 12 V, v_empty 9.9 V) are a 3S pack's."""
FRESH_HEADROOM_V = 0.15
"""A full SIH pack is this far above ``mission.charged_voltage_v`` (12.15 V for 12 V: PX4's default
BAT1_V_CHARGED, 4.05 V a cell): PX4 reports a 1 s low-pass of the voltage, truncated to mV, which
after a refill approaches the full voltage from below and never reaches it (11.999 V of 12.000)."""
DRAIN_S = 300.0
"""SIM_BAT_DRAIN: armed seconds from charged to empty (PX4's default is 60 s)."""
DEFAULT_TIMEOUTS = {"COM_DL_LOSS_T": 10.0, "COM_RC_LOSS_T": 0.5, "COM_OF_LOSS_T": 1.0, "COM_OBC_LOSS_T": 5.0}
"""v1.14's defaults of the timeouts rcS multiplies by PX4_SIM_SPEED_FACTOR."""
SDLOG_OFF = -1.0
"""SDLOG_MODE -1: rc.logging does not start the logger."""
WIPE = ("parameters.bson", "parameters_backup.bson", "dataman")

# PX4's init.d-posix/px4-rc.mavlink (v1.14.3) less its SITL-viewer streams: the GCS link in
# PX4's normal mode, sent to the station; the API link for the bench.
MAVLINK_RC = """\
# written by gcs.lab.sitl.px4: PX4's GCS link (normal mode) sent to the station, the API link for the bench
mavlink start -x -u {gcs_local} -r 4000000 -f -t {gcs_host} -o {gcs_port}
mavlink start -x -u {api_local} -r 4000000 -f -m onboard -o {api_remote}
"""


def binary_of_tree(tree: Path) -> Path:
    """The px4 binary ``tools/sitl/build_px4.sh`` builds in a PX4 source tree."""
    return tree / BINARY_IN_TREE


def etc_of(binary: Path) -> Path:
    """The startup files beside a px4 binary (``BUILD/bin/px4`` -> ``BUILD/etc``)."""
    return binary.resolve().parent.parent / "etc"


def home_e7(deg: float) -> str:
    """A SIH home coordinate as v1.14 takes it from the environment: integer deg * 1e7."""
    return str(round(deg * 1e7))


class PX4:
    """PX4 v1.14 SIH quad (module docstring); ``drain_s`` its SIM_BAT_DRAIN."""

    name = "px4"
    autopilots = frozenset({AutopilotKind.PX4})

    def __init__(self, drain_s: float = DRAIN_S) -> None:
        if not 10.0 <= drain_s <= 86_400.0:
            raise ConfigError("--drain-s", f"SIM_BAT_DRAIN must be 10 .. 86400 s, got {drain_s:g}")
        self.drain_s = drain_s

    def check(self, binary: Path) -> None:
        if not binary.is_file() or not os.access(binary, os.X_OK):
            raise ConfigError("--binary", f"{binary} is not an executable file (build it with "
                                          f"tools/sitl/build_px4.sh --source TREE: TREE/{BINARY_IN_TREE})")
        rcs = etc_of(binary) / "init.d-posix" / "rcS"
        if not rcs.is_file():
            raise ConfigError("--binary", f"{rcs} not found: the binary is not in a px4_sitl build folder "
                                          f"(TREE/{BINARY_IN_TREE} with its etc/ beside bin/)")

    def bench_params(self, cfg: MissionConfig) -> Mapping[str, float]:
        """A 3S pack between ``FRESH_HEADROOM_V`` above the mission's charged voltage (the voltage
        from which the station counts a pack as fresh) and v_empty that drains linearly over
        ``drain_s`` armed seconds, to empty (SIM_BAT_MIN_PCT 0; PX4 stops at 50 % by default),
        and refills on disarm (PX4's battery simulator): a swap. PX4's logger is off: SITL's full
        ULog grows by about 15 MB an instance-minute (the station's tlog has what the bench needs)."""
        charged_v = (cfg.mission.charged_voltage_v + FRESH_HEADROOM_V) / CELLS
        empty_v = cfg.control.v_empty_v / CELLS
        if not 3.0 <= empty_v < charged_v <= 4.35:
            raise ConfigError("mission.charged_voltage_v",
                              f"PX4's SIH pack is {CELLS}S: {cfg.mission.charged_voltage_v:g} V charged and "
                              f"{cfg.control.v_empty_v:g} V empty are not LiPo cell voltages of one")
        return {"BAT1_N_CELLS": float(CELLS), "BAT1_V_CHARGED": charged_v, "BAT1_V_EMPTY": empty_v,
                "SIM_BAT_DRAIN": self.drain_s, "SIM_BAT_MIN_PCT": 0.0, "SDLOG_MODE": SDLOG_OFF}

    def launch(self, binary: Path, instance: Instance, params: Mapping[str, float]) -> Launch:
        workdir = instance.workdir.resolve()
        binary = binary.resolve()
        every = {"MAV_SYS_ID": float(instance.system_id), "SIH_LOC_H0": instance.home.alt_m, **params}
        if instance.speedup != 1.0:
            every = {**DEFAULT_TIMEOUTS, **every}
        rc_params = "".join(f"param set {name} {_param_text(value)}\n" for name, value in sorted(every.items()))
        rc_mavlink = MAVLINK_RC.format(gcs_local=GCS_LOCAL_PORT_BASE + instance.index, gcs_host=instance.gcs_host,
                                       gcs_port=instance.gcs_port, api_local=API_LOCAL_PORT_BASE + instance.index,
                                       api_remote=API_REMOTE_PORT_BASE + instance.index)
        env = {"PX4_SYS_AUTOSTART": AUTOSTART_SIH_QUADX, "PX4_SIMULATOR": "sihsim", "PX4_SIM_MODEL": "sihsim_quadx",
               "PX4_HOME_LAT": home_e7(instance.home.lat_deg), "PX4_HOME_LON": home_e7(instance.home.lon_deg),
               "PATH": f"{workdir}{os.pathsep}{os.environ.get('PATH', os.defpath)}"}
        if instance.speedup != 1.0:
            env["PX4_SIM_SPEED_FACTOR"] = f"{instance.speedup:g}"
        # a fresh vehicle at every start; exec keeps px4 the launcher's shell's child
        wipe = f'rm -f {" ".join(WIPE)} && exec "$0" "$@"'
        argv = ("/bin/sh", "-c", wipe, str(binary), "-i", str(instance.index), "-d", "-w", str(workdir),
                str(etc_of(binary)))
        return Launch(argv=argv, env=env, files={"px4-rc.params": rc_params, "px4-rc.mavlink": rc_mavlink})

    def bench_connection(self, instance: Instance) -> str:
        """PX4's API link: sent to its local port, it answers whoever it heard last."""
        return f"udpout:127.0.0.1:{API_LOCAL_PORT_BASE + instance.index}"


def _param_text(value: float) -> str:
    """A value as ``param set`` takes it: integers without a decimal point (INT32 parameters)."""
    return str(int(value)) if float(value).is_integer() else f"{value:.6g}"


BACKENDS[PX4.name] = PX4
