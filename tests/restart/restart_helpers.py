"""Helpers of the restart test: generated mission/fleet YAML, processes, a MAVLink listener that
keeps the vehicles' own time (time_boot_ms), waits whose deadlines are in that time."""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from pymavlink import mavutil  # type: ignore[import-untyped]
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # type: ignore[import-untyped]

REPO = Path(__file__).resolve().parents[2]
CONFIG_DIR = REPO / "config"
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def write_mission_yaml(path: Path, port: int, link: dict[str, Any] | None = None,
                       failsafes: dict[str, Any] | None = None, **mission: Any) -> Path:
    """config/demo-3.yaml on ``udpin:127.0.0.1:port`` with ``link``, ``autopilot_failsafes`` and
    ``mission`` keys overridden."""
    doc = yaml.safe_load((CONFIG_DIR / "demo-3.yaml").read_text())
    doc["link"]["connection"] = f"udpin:127.0.0.1:{port}"
    doc["link"].update(link or {})
    if failsafes:
        doc.setdefault("autopilot_failsafes", {}).update(failsafes)
    doc["battery_model"] = str(CONFIG_DIR / doc["battery_model"])
    doc["mission"].update(mission)
    path.write_text(yaml.safe_dump(doc))
    return path


def write_fleet_yaml(path: Path, mission_yaml: Path, seed: int = 3) -> Path:
    """The mission's simulated fleet for ``vehicle-sim``: homes at the base stations, the same
    personalities and pack sizes, the mission's swap time."""
    doc = yaml.safe_load(mission_yaml.read_text())
    packs = (doc.get("sim") or {}).get("vehicles") or {}
    vehicles = []
    for v in doc["vehicles"]:
        sid = v["system_id"]
        pack = packs.get(sid, {})
        vehicles.append({
            "system_id": sid, "personality": v.get("autopilot", "arducopter"),
            "home": {"ned_m": list(v["base_ned_m"])},
            "battery": {"capacity_scale": pack.get("capacity_scale", 1.0),
                        "voltage_bias_v": pack.get("voltage_bias_v", 0.0)},
            "params": {"swap_s": doc["mission"]["swap_s"],
                       "gcs_system_id": doc["link"].get("gcs_system_id", 255)}})
    path.write_text(yaml.safe_dump({"origin": doc["origin"], "seed": seed, "vehicles": vehicles}))
    return path


def start(spawn: Callable[..., subprocess.Popen[bytes]], args: list[str], log: Path) -> subprocess.Popen[bytes]:
    """A child process (started by the ``spawn`` fixture, which stops and waits for it at the end
    of the test) with its output in ``log``."""
    with open(log, "ab") as f:
        return spawn([sys.executable, *args], stdout=f, stderr=subprocess.STDOUT, env=ENV, cwd=REPO)


def read_events(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:  # a line being written right now
            pass
    return rows


@dataclass
class VehicleView:
    """What the listener last heard from one vehicle."""

    mode: str = ""
    armed: bool = False
    speed_m_s: float = math.nan
    altitude_m: float = math.nan
    history: list[tuple[float, str, bool, float, float]] = field(default_factory=list)
    """(vehicle_s, mode, armed, horizontal speed m/s, altitude m) per GLOBAL_POSITION_INT;
    vehicle_s is the vehicle's own time (time_boot_ms), which a loaded machine slows down."""


class Listener:
    """A passive UDP peer the simulator also sends to (``vehicle-sim --gcs``): decodes HEARTBEAT
    and GLOBAL_POSITION_INT with pymavlink; never sends."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = int(self.sock.getsockname()[1])
        self.mav = mavlink2.MAVLink(None)
        self.mav.robust_parsing = True
        self.vehicles: dict[int, VehicleView] = {}

    def poll(self) -> None:
        while True:
            try:
                data = self.sock.recv(65535)
            except BlockingIOError:
                return
            try:
                msgs = self.mav.parse_buffer(data) or []
            except Exception:  # noqa: BLE001 - a frame it cannot read is not the test's concern
                continue
            for msg in msgs:
                self._handle(msg)

    def _handle(self, msg: Any) -> None:
        view = self.vehicles.setdefault(msg.get_srcSystem(), VehicleView())
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            view.mode = mavutil.mode_string_v10(msg)
            view.armed = bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "GLOBAL_POSITION_INT":
            view.speed_m_s = math.hypot(msg.vx, msg.vy) / 100.0
            view.altitude_m = msg.relative_alt / 1000.0
            view.history.append((msg.time_boot_ms / 1000.0, view.mode, view.armed, view.speed_m_s, view.altitude_m))

    def vehicle_s(self) -> float:
        """The latest vehicle time heard from any vehicle (0 before any)."""
        return max((v.history[-1][0] for v in self.vehicles.values() if v.history), default=0.0)

    def close(self) -> None:
        self.sock.close()


WALL_LIMIT_S = 120.0
"""What any one wait may take in wall time: a hang guard only (the deadlines are vehicle time)."""


def wait_for(what: str, predicate: Callable[[], bool], until_vehicle_s: float | None, listener: Listener,
             procs: list[subprocess.Popen[bytes]], logs: list[Path]) -> float:
    """Poll ``predicate`` (feeding the listener) until true, failing once the vehicles' time
    passes ``until_vehicle_s`` (None: no vehicle-time deadline); returns the vehicle time then."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < WALL_LIMIT_S:
        listener.poll()
        if predicate():
            return listener.vehicle_s()
        if until_vehicle_s is not None and listener.vehicle_s() > until_vehicle_s:
            break
        for proc, log in zip(procs, logs):
            if proc.poll() is not None and proc.returncode != 0:
                raise AssertionError(f"{what}: {proc.args!r} exited {proc.returncode}:\n{log.read_text()[-3000:]}")
        time.sleep(0.05)  # polling other processes' output, not pacing an assertion
    tails = "\n".join(log.read_text()[-2000:] for log in logs)
    raise AssertionError(f"no {what} by vehicle time {until_vehicle_s} s (at {listener.vehicle_s():.1f} s, "
                         f"{time.monotonic() - t0:.0f} s wall)\n{tails}")
