"""A mission against real SITL for the tests: the fleet through the project's own launcher
(``gcs.lab.sitl``), ``gcs run`` in a child process, the bench's second links, and readers of the
run's files (events, metrics, tlog).

Deadlines are in mission time (the metrics rows' ``t_s``: the station's clock, which runs at the
same speedup as the instances) or in vehicle time (``time_boot_ms`` of the autopilot's own
messages, where the station is gone); the wall limits only catch a hang.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs.common.geo import GeoOrigin, latlon_to_ned_m_scalar
from gcs.config.loader import load_config
from gcs.config.schema import MissionConfig
from gcs.lab.sitl.arducopter import ArduCopter
from gcs.lab.sitl.bench import BenchLink
from gcs.lab.sitl.firmware import Firmware, Instance
from gcs.lab.sitl.fleet import SitlFleet, plan_instances

SITL_ENV = "ARDUPILOT_SITL_BIN"
SPEEDUPS_ENV = "SITL_SPEEDUPS"
CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"
POLL_S = 0.2
"""How often the run's files are read (polling a child's files, not pacing an assertion)."""
WALL_SLACK = 4.0
"""Wall limit = mission deadline / speedup * WALL_SLACK + WALL_BASE_S: a hang, not slowness."""
WALL_BASE_S = 120.0
ARDUCOPTER_MODES = {"STABILIZE": 0, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9, "BRAKE": 17}


def speedups(env: str = SPEEDUPS_ENV, default: str = "1,3") -> list[float]:
    """The speedups each scenario flies at: ``env`` (comma-separated, ``SITL_SPEEDUPS``), else ``default``."""
    return [float(x) for x in os.environ.get(env, default).split(",") if x.strip()]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def rows(path: Path) -> list[dict[str, Any]]:
    """The JSON lines of a file a child is writing (the line being written is skipped)."""
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            pass
    return out


def tlog_messages(path: Path, types: tuple[str, ...]) -> list[Any]:
    """Every message of ``types`` in a .tlog, in order."""
    log = mavutil.mavlink_connection(str(path), robust_parsing=True)
    out = []
    try:
        while (msg := log.recv_match(type=list(types))) is not None:
            out.append(msg)
    finally:
        log.close()
    return out


def sitl_config(tmp_path: Path, port: int, config: str = "sitl-3.yaml", **mission: Any) -> Path:
    """config/``config`` (default sitl-3.yaml) with the station on ``port`` and ``mission`` changes."""
    doc = yaml.safe_load((CONFIG_DIR / config).read_text())
    doc["battery_model"] = str(CONFIG_DIR / doc["battery_model"])
    doc["link"]["connection"] = f"udpin:127.0.0.1:{port}"
    doc["link"]["heartbeat_timeout_s"] = 5.0  # a busy machine can stall a SITL for a second
    doc["mission"].update(mission)
    path = tmp_path / "mission.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def first_positions(sock: socket.socket, proc: subprocess.Popen[str], origin: GeoOrigin, count: int,
                    autopilot: int, fix_by_s: float, wall_s: float, ask_interval_us: int | None = None,
                    after_boot_ms: int = 0) -> dict[int, tuple[float, float]]:
    """The first position (north, east of ``origin``, m) of each of ``count`` vehicles talking to
    ``sock`` (a fleet ``proc`` started), by system id: GLOBAL_POSITION_INT with a fix and
    ``time_boot_ms`` past ``after_boot_ms``, which must come by ``fix_by_s`` vehicle seconds. Every
    autopilot HEARTBEAT (component 1) must be a quadrotor's of ``autopilot``; ``ask_interval_us``
    asks each vehicle for its position at that interval on its first HEARTBEAT (ArduPilot streams
    nothing unasked). Fails if ``proc`` exits or ``wall_s`` pass (a hang)."""
    codec = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    codec.robust_parsing = True
    asked: set[int] = set()
    at: dict[int, tuple[float, float]] = {}
    wall_limit = time.monotonic() + wall_s
    while len(at) < count:
        assert time.monotonic() < wall_limit, f"positions of {sorted(at)} only"
        assert proc.poll() is None, proc.communicate()[0]
        try:
            data, addr = sock.recvfrom(65536)
        except TimeoutError:
            continue
        for msg in codec.parse_buffer(data) or []:
            sid = msg.get_srcSystem()
            if msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:
                assert msg.autopilot == autopilot and msg.type == mav.MAV_TYPE_QUADROTOR, msg
                if ask_interval_us is not None and sid not in asked:
                    asked.add(sid)
                    sock.sendto(codec.command_long_encode(sid, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                          mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, ask_interval_us,
                                                          0, 0, 0, 0, 0).pack(codec), addr)
            if msg.get_type() == "GLOBAL_POSITION_INT" and msg.lat != 0 and msg.time_boot_ms > after_boot_ms:
                assert msg.time_boot_ms <= fix_by_s * 1000, f"vehicle {sid}: no position by {fix_by_s:g} s"
                at[sid] = latlon_to_ned_m_scalar(msg.lat / 1e7, msg.lon / 1e7, origin)
    return at


@dataclass
class SitlMission:
    """Three ArduCopter SITL instances and ``gcs run`` flying them (``start``/``stop``)."""

    tmp_path: Path
    binary: Path
    speedup: float
    spawn: Callable[..., subprocess.Popen[str]]
    mission: dict[str, Any] = field(default_factory=dict)
    firmware: Firmware = field(default_factory=ArduCopter)
    benches: dict[int, BenchLink] = field(default_factory=dict)
    config: str = "sitl-3.yaml"
    """The mission config in config/ (PX4: sitl-px4-3.yaml)."""

    def start(self) -> None:
        self.config_path = sitl_config(self.tmp_path, free_udp_port(), self.config, **self.mission)
        self.cfg: MissionConfig = load_config(self.config_path)
        self.out = self.tmp_path / "run"
        self.plan: list[Instance] = plan_instances(self.cfg, self.firmware, self.tmp_path / "sitl", self.speedup)
        self.fleet = SitlFleet(self.firmware, self.binary, self.plan, self.firmware.bench_params(self.cfg),
                               self.tmp_path / "sitl")
        self.fleet.start()
        self.started_wall_s = time.monotonic()
        self.proc = self.spawn(
            [sys.executable, "-m", "gcs", "run", "--config", str(self.config_path), "--speedup", f"{self.speedup:g}",
             "--no-live", "--out", str(self.out)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})

    def stop(self) -> None:
        for bench in self.benches.values():
            bench.close()
        self.benches.clear()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.communicate(timeout=120)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.communicate()
        self.fleet.stop()

    # ---- the run's files
    def events(self) -> list[dict[str, Any]]:
        return rows(self.out / "events.jsonl")

    def metrics(self) -> list[dict[str, Any]]:
        return rows(self.out / "metrics.jsonl")

    def mission_s(self) -> float:
        m = self.metrics()
        return float(m[-1]["t_s"]) if m else 0.0

    def vehicle_row(self, system_id: int) -> dict[str, Any]:
        """The vehicle's entry of the last metrics row."""
        return next(v for v in self.metrics()[-1]["vehicles"] if v["system_id"] == system_id)

    def output(self) -> str:
        """What ``gcs run`` printed (once it has exited)."""
        out, _ = self.proc.communicate(timeout=120)
        return out or ""

    # ---- waiting
    def wait_until(self, what: str, predicate: Callable[[list[dict[str, Any]]], Any], by_mission_s: float) -> Any:
        """Poll the events until ``predicate(events)`` is truthy, failing once the mission clock passes
        ``by_mission_s``, ``gcs run`` exits, or the wall limit passes. Its value (the events for True)."""
        wall_limit = time.monotonic() + by_mission_s / self.speedup * WALL_SLACK + WALL_BASE_S
        while True:
            events = self.events()
            found = predicate(events)
            if found:
                return events if found is True else found
            t = self.mission_s()
            assert t < by_mission_s, f"{what}: not by mission t={by_mission_s:.0f} s (now {t:.0f} s)"
            assert self.proc.poll() is None, f"{what}: gcs run exited: {self.output()[-3000:]}"
            assert time.monotonic() < wall_limit, f"{what}: hung at mission t={t:.0f} s"
            gone = self.fleet.exited()
            assert not gone, f"{what}: SITL instance exited: {gone}"
            time.sleep(POLL_S)

    def wait_mission_s(self, t_s: float) -> None:
        """Until the mission clock reaches ``t_s``."""
        self.wait_until(f"mission time {t_s:.1f} s", lambda _: self.mission_s() >= t_s, t_s + 30.0)

    def bench(self, system_id: int) -> BenchLink:
        """The bench's second link to a vehicle (opened once)."""
        if system_id not in self.benches:
            inst = next(i for i in self.plan if i.system_id == system_id)
            self.benches[system_id] = BenchLink(self.firmware.bench_connection(inst), system_id)
        return self.benches[system_id]


def sitl_mission(tmp_path: Path, binary: Path, speedup: float, spawn: Callable[..., subprocess.Popen[str]],
                 **mission: Any) -> Iterator[SitlMission]:
    """A started :class:`SitlMission`, stopped however the test ends (a generator for fixtures)."""
    run = SitlMission(tmp_path, binary, speedup, spawn, mission)
    run.start()
    try:
        yield run
    finally:
        run.stop()


# ---- event queries
def first(events: list[dict[str, Any]], kind: str, system_id: int | None = None, after_s: float = -1.0,
          **fields: Any) -> dict[str, Any] | None:
    """The first event of ``kind`` (of ``system_id``) after ``after_s`` whose ``fields`` match."""
    for e in events:
        if e["event"] == kind and e["t_s"] > after_s and (system_id is None or e.get("system_id") == system_id) \
                and all(e.get(k) == v for k, v in fields.items()):
            return e
    return None


def phase_at(events: list[dict[str, Any]], system_id: int, to: str, after_s: float = -1.0) -> dict[str, Any] | None:
    """The first change of ``system_id`` into phase ``to`` after ``after_s``."""
    return first(events, "phase", system_id, after_s, to=to)


def covering(events: list[dict[str, Any]]) -> set[int]:
    """Vehicles whose latest phase is cover."""
    last: dict[int, str] = {}
    for e in events:
        if e["event"] == "phase":
            last[e["system_id"]] = e["to"]
    return {sid for sid, p in last.items() if p == "cover"}
