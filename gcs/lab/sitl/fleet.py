"""N SITL instances for one mission: planned from the config, run, stopped, waited for.

``plan_instances`` turns a mission config into one :class:`Instance` per vehicle (config order):
home at the vehicle's base projected from ``origin`` (the config must have one: SITL homes are
geodetic), system id from the config, MAVLink to the vehicle's ``udpin`` connection (0.0.0.0
becomes 127.0.0.1), index ``first_index + i``.

``SitlFleet`` starts each instance as ``sh -c '"$@"; wait' sh ARGV...`` in a new session
(``start_new_session``, as ``setsid``): the shell is the firmware's parent for the instance's whole
life (SITL exits when its parent dies, and a shell running the last command of ``-c`` would
``exec`` it), the session keeps a Ctrl-C in the launcher's terminal away from the firmware, and
the process group (pgid = the shell's pid) holds both. ``stop`` sends SIGTERM to every group,
waits for the shells, then until no process is left in each group (SIGKILL after
``STOP_WAIT_S``). ``fleet.json`` in the working directory records the instances and their
process groups.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from enum import Enum
from pathlib import Path
from typing import IO, Any

from gcs.common.errors import ConfigError
from gcs.common.geo import GeoOrigin, ned_m_to_latlon
from gcs.config.connection import parse_connection
from gcs.config.schema import MissionConfig
from gcs.lab.sitl.firmware import Firmware, Home, Instance

STOP_WAIT_S = 10.0
"""Seconds each group has to exit after SIGTERM before SIGKILL (and again after SIGKILL)."""
POLL_S = 0.05
STATE_FILE = "fleet.json"


def plan_instances(cfg: MissionConfig, firmware: Firmware, workdir: Path, speedup: float = 1.0,
                   first_index: int = 0) -> list[Instance]:
    """One instance per configured vehicle (module docstring); ``ConfigError`` naming the field
    when the config has no origin, a vehicle's connection is not ``udpin`` or its autopilot is
    not the firmware's."""
    if cfg.origin is None:
        raise ConfigError("origin", "SITL homes are geodetic: the config needs an origin: {lat_deg, lon_deg, alt_m}")
    if not speedup > 0.0:
        raise ConfigError("--speedup", f"must be > 0, got {speedup}")
    origin = GeoOrigin(cfg.origin.lat_deg, cfg.origin.lon_deg, cfg.origin.alt_m)
    out = []
    for i, v in enumerate(cfg.vehicles):
        if v.autopilot not in firmware.autopilots:
            flies = ", ".join(sorted(k.value for k in firmware.autopilots))
            raise ConfigError(f"vehicles[{i}].autopilot", f"is {v.autopilot.value}: --firmware {firmware.name} "
                                                          f"flies {flies} vehicles only")
        spec = parse_connection(v.connection, f"vehicles[{i}].connection")
        if spec.kind != "udpin" or spec.port == 0:
            raise ConfigError(f"vehicles[{i}].connection", f"SITL instances send to the station's UDP port: "
                                                           f"needs udpin:HOST:PORT with a port, got '{v.connection}'")
        lat, lon = ned_m_to_latlon(v.base_ned_m, origin)
        host = "127.0.0.1" if spec.host in ("0.0.0.0", "localhost") else spec.host
        out.append(Instance(index=first_index + i, system_id=v.system_id, autopilot=v.autopilot,
                            home=Home(float(lat), float(lon), origin.alt_m), gcs_host=host, gcs_port=spec.port,
                            speedup=speedup, workdir=workdir / f"{first_index + i}"))
    return out


@dataclass
class Running:
    """One started instance: its parent shell (pgid = its pid) and its log file."""
    instance: Instance
    shell: subprocess.Popen[bytes]
    log: IO[bytes]

    @property
    def pgid(self) -> int:
        return self.shell.pid


class SitlFleet:
    """The instances of ``plan`` for ``firmware`` at ``binary``; start, watch, stop (module docstring).

    Use as a context manager (``with SitlFleet(...) as fleet:``) so that every group is stopped
    and waited for however the block ends."""

    def __init__(self, firmware: Firmware, binary: Path, plan: Sequence[Instance],
                 params: Mapping[str, float], workdir: Path) -> None:
        firmware.check(binary)
        self.firmware = firmware
        self.binary = binary
        self.plan = tuple(plan)
        self.params = dict(params)
        self.workdir = workdir
        self.running: list[Running] = []

    def __enter__(self) -> SitlFleet:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        """Start every planned instance (a second call is an error) and write ``fleet.json``."""
        if self.running:
            raise RuntimeError("the fleet is already started")
        self.workdir.mkdir(parents=True, exist_ok=True)
        try:
            for inst in self.plan:
                self.running.append(self._start_one(inst))
            self._write_state()
        except BaseException:
            self.stop()
            raise

    def _start_one(self, inst: Instance) -> Running:
        launch = self.firmware.launch(self.binary, inst, self.params)
        inst.workdir.mkdir(parents=True, exist_ok=True)
        for name, text in launch.files.items():
            (inst.workdir / name).write_text(text)
        log = open(inst.workdir / "firmware.log", "ab")
        try:
            shell = subprocess.Popen(["sh", "-c", '"$@"; wait', "sh", *launch.argv], cwd=inst.workdir,
                                     env={**os.environ, **launch.env}, stdin=subprocess.DEVNULL,
                                     stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        except BaseException:
            log.close()
            raise
        return Running(inst, shell, log)

    def _write_state(self) -> None:
        state = {"firmware": self.firmware.name, "binary": str(self.binary), "launcher_pid": os.getpid(),
                 "instances": [{**_jsonable(asdict(r.instance)), "pgid": r.pgid} for r in self.running]}
        (self.workdir / STATE_FILE).write_text(json.dumps(state, indent=1) + "\n")

    def exited(self) -> list[tuple[Instance, int]]:
        """Instances whose parent shell has exited (the firmware is gone), with its exit code."""
        return [(r.instance, code) for r in self.running if (code := r.shell.poll()) is not None]

    def stop(self, wait_s: float = STOP_WAIT_S) -> None:
        """SIGTERM every group, wait for the shells and until each group is empty (SIGKILL
        after ``wait_s``); close the logs. Safe to call twice."""
        running, self.running = self.running, []
        for r in running:
            _signal_group(r.pgid, signal.SIGTERM)
        for r in running:
            try:
                if not _wait_group(r, wait_s):
                    _signal_group(r.pgid, signal.SIGKILL)
                    _wait_group(r, wait_s)
            finally:
                r.log.close()


def _jsonable(d: dict[str, Any]) -> dict[str, Any]:
    """``asdict`` of an Instance as JSON: paths as strings, enums by value."""
    return {k: (str(v) if isinstance(v, Path) else v.value if isinstance(v, Enum)
                else _jsonable(v) if isinstance(v, dict) else v) for k, v in d.items()}


def _signal_group(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except ProcessLookupError:
        pass


def group_alive(pgid: int) -> bool:
    """A process is left in group ``pgid`` (signal 0 reaches one)."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _wait_group(r: Running, wait_s: float) -> bool:
    """Wait for the shell, then until its group is empty, ``wait_s`` at most; True if it emptied."""
    deadline = time.monotonic() + wait_s
    try:
        r.shell.wait(timeout=wait_s)
    except subprocess.TimeoutExpired:
        return False
    while group_alive(r.pgid):
        if time.monotonic() > deadline:
            return False
        time.sleep(POLL_S)  # the firmware is the shell's child, not ours: nothing to wait() on
    return True

