"""The SITL launcher (``gcs.lab.sitl``, ``gcs sitl up``) without a firmware build: the plan from a
mission config, the ArduCopter command line, and whole fleets of the bundled simulator started as
SITL instances (``--firmware vehicle-sim``: one process per vehicle under a waiting parent shell
in its own session), heard over UDP at their bases, stopped by process group.

The fleet tests run real processes on the real clock (``realtime``); their waits are bounded by
messages arriving, the limits only catch a hang.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.cli.main import main
from gcs.common.errors import ConfigError
from gcs.common.geo import GeoOrigin, latlon_to_ned_m_scalar
from gcs.config.loader import parse_config
from gcs.config.schema import MissionConfig
from gcs.lab.sitl.arducopter import DEFAULTS_IN_TREE, ArduCopter
from gcs.lab.sitl.bench import BenchLink
from gcs.lab.sitl.firmware import firmware_named
from gcs.lab.sitl.fleet import SitlFleet, group_alive, plan_instances

CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"
WAIT_S = 60.0
"""Wall limit of any wait on the fleet (a hang); a message normally arrives within a second."""


def _doc(name: str, port: int) -> dict[str, Any]:
    doc = yaml.safe_load((CONFIG_DIR / name).read_text())
    doc["battery_model"] = str(CONFIG_DIR / doc["battery_model"])
    doc["link"]["connection"] = f"udpin:0.0.0.0:{port}"
    return doc


def _cfg(name: str = "sitl-3.yaml", port: int = 14550, **changes: Any) -> MissionConfig:
    doc = _doc(name, port)
    doc.update(changes)
    return parse_config(doc, CONFIG_DIR)


def _origin(cfg: MissionConfig) -> GeoOrigin:
    assert cfg.origin is not None
    return GeoOrigin(cfg.origin.lat_deg, cfg.origin.lon_deg, cfg.origin.alt_m)


def test_plan_homes_each_vehicle_at_its_base_with_its_system_id(tmp_path: Path) -> None:
    cfg = _cfg(port=14999)
    plan = plan_instances(cfg, firmware_named("arducopter"), tmp_path, speedup=3.0, first_index=4)
    assert [i.system_id for i in plan] == [v.system_id for v in cfg.vehicles]
    assert [i.index for i in plan] == [4, 5, 6]
    assert len({i.workdir for i in plan}) == 3 and all(i.workdir.parent == tmp_path for i in plan)
    for inst, v in zip(plan, cfg.vehicles):
        north_m, east_m = latlon_to_ned_m_scalar(inst.home.lat_deg, inst.home.lon_deg, _origin(cfg))
        assert math.hypot(north_m - v.base_ned_m[0], east_m - v.base_ned_m[1]) < 1e-6
        assert (inst.gcs_host, inst.gcs_port, inst.speedup) == ("127.0.0.1", 14999, 3.0)  # 0.0.0.0 -> loopback


@pytest.mark.parametrize(("change", "field"), [
    ({"origin": None}, "origin"),
    ({"link": {"connection": "tcp:127.0.0.1:5760"}}, "vehicles[0].connection"),
])
def test_plan_refuses_what_sitl_cannot_fly(tmp_path: Path, change: dict[str, Any], field: str) -> None:
    doc = _doc("sitl-3.yaml", 14550)
    for key, value in change.items():
        if value is None:
            doc.pop(key)
            doc.pop("autopilot_failsafes", None)
        else:
            doc[key] = {**doc[key], **value}
    if "origin" not in doc:
        doc["autopilot_failsafes"] = {"fence": {"enabled": False}}
    with pytest.raises(ConfigError, match=field.replace("[", r"\[").replace("]", r"\]")):
        plan_instances(parse_config(doc, CONFIG_DIR), firmware_named("arducopter"), tmp_path)


def test_gcs_sitl_up_refuses_a_vehicle_of_another_firmware_naming_it(tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    # demo-3's vehicle 3 is a PX4
    code = main(["sitl", "up", "--config", str(CONFIG_DIR / "demo-3.yaml"), "--binary", sys.executable,
                 "--workdir", str(tmp_path)])
    assert code == 2
    assert "vehicles[2].autopilot: is px4: --firmware arducopter flies arducopter vehicles only" in capsys.readouterr().err
    assert main(["sitl", "up", "--config", str(CONFIG_DIR / "sitl-3.yaml"), "--firmware", "betaflight",
                 "--binary", sys.executable]) == 2
    assert "--firmware: unknown firmware 'betaflight'" in capsys.readouterr().err


def _fake_tree(tmp_path: Path) -> Path:
    """An ArduPilot tree's shape: the binary where waf puts it and the autotest defaults."""
    binary = tmp_path / "ardupilot" / "build" / "sitl" / "bin" / "arducopter"
    binary.parent.mkdir(parents=True)
    binary.write_text("#!/bin/sh\n")
    binary.chmod(0o755)
    parm = tmp_path / "ardupilot" / DEFAULTS_IN_TREE
    parm.parent.mkdir(parents=True)
    parm.write_text("FRAME_CLASS 1\n")
    return binary


def test_arducopter_command_line_boots_each_instance_at_its_base(tmp_path: Path) -> None:
    binary = _fake_tree(tmp_path)
    cfg = _cfg(port=14777)
    fw = ArduCopter()
    fw.check(binary)
    params = fw.bench_params(cfg)
    assert params == {"SIM_BATT_VOLTAGE": 12.0, "BATT_LOW_VOLT": 0.0, "BATT_CRT_VOLT": 0.0}
    for inst, v in zip(plan_instances(cfg, fw, tmp_path / "run", first_index=1), cfg.vehicles):
        launch = fw.launch(binary, inst, params)
        argv = list(launch.argv)
        opt = {flag: argv[argv.index(flag) + 1] for flag in ("-I", "--sysid", "--home", "--serial0", "--defaults",
                                                             "--model", "--speedup")}
        assert argv[0] == str(binary.resolve()) and "-w" in argv  # EEPROM wiped: nothing left from a run before
        assert (opt["-I"], opt["--sysid"], opt["--model"]) == (str(inst.index), str(v.system_id), "quad")
        lat, lon, alt, heading = map(float, opt["--home"].split(","))
        north_m, east_m = latlon_to_ned_m_scalar(lat, lon, _origin(cfg))
        assert math.hypot(north_m - v.base_ned_m[0], east_m - v.base_ned_m[1]) < 0.01
        assert opt["--serial0"] == "udpclient:127.0.0.1:14777"
        assert opt["--defaults"].split(",") == [str((tmp_path / "ardupilot" / DEFAULTS_IN_TREE).resolve()), "bench.parm"]
        assert launch.files["bench.parm"].splitlines() == ["BATT_CRT_VOLT 0", "BATT_LOW_VOLT 0", "SIM_BATT_VOLTAGE 12"]
        assert fw.bench_connection(inst) == f"tcp:127.0.0.1:{5762 + 10 * inst.index}"


def test_arducopter_check_names_what_is_missing(tmp_path: Path) -> None:
    binary = _fake_tree(tmp_path)
    with pytest.raises(ConfigError, match="--binary"):
        ArduCopter().check(tmp_path / "nothing")
    binary.chmod(0o644)
    with pytest.raises(ConfigError, match="--binary"):
        ArduCopter().check(binary)
    binary.chmod(0o755)
    (tmp_path / "ardupilot" / DEFAULTS_IN_TREE).unlink()
    with pytest.raises(ConfigError, match="--defaults"):
        ArduCopter().check(binary)
    ArduCopter(defaults=CONFIG_DIR / "sitl-3.yaml").check(binary)  # any file given explicitly


# ---- whole fleets of the bundled simulator as SITL instances ------------------------------------

def _socket() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.5)
    return sock


def _listen(sock: socket.socket, until: Callable[[dict[int, dict[str, Any]]], bool],
            send: Callable[[tuple[str, int], int], None] | None = None) -> dict[int, dict[str, Any]]:
    """Read the fleet's datagrams into {sysid: {message type: last message, 'addr': source}}
    until ``until`` holds; ``send(addr, sysid)`` once per newly heard vehicle."""
    parser = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    parser.robust_parsing = True
    seen: dict[int, dict[str, Any]] = {}
    deadline = time.monotonic() + WAIT_S
    while not until(seen):
        assert time.monotonic() < deadline, f"heard only {sorted(seen)}"
        try:
            data, addr = sock.recvfrom(65536)
        except TimeoutError:
            continue
        for msg in parser.parse_buffer(data) or []:
            sid = msg.get_srcSystem()
            if sid not in seen and send is not None:
                send(addr, sid)
            seen.setdefault(sid, {})[msg.get_type()] = msg
            seen[sid]["addr"] = addr
    return seen


def _ask_for_positions(sock: socket.socket) -> Callable[[tuple[str, int], int], None]:
    encoder = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)

    def send(addr: tuple[str, int], sysid: int) -> None:
        msg = encoder.command_long_encode(sysid, 1, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                          mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 200_000, 0, 0, 0, 0, 0)
        sock.sendto(msg.pack(encoder), addr)
    return send


@pytest.mark.realtime
def test_vehicle_sim_fleet_flies_from_the_bases_and_stops_by_process_group(tmp_path: Path) -> None:
    with _socket() as sock:
        cfg = _cfg("demo-3.yaml", port=sock.getsockname()[1])
        fw = firmware_named("vehicle-sim")
        plan = plan_instances(cfg, fw, tmp_path, first_index=7)
        with SitlFleet(fw, Path(sys.executable), plan, fw.bench_params(cfg), tmp_path) as fleet:
            pgids = [r.pgid for r in fleet.running]
            assert all(group_alive(p) for p in pgids) and len(set(pgids)) == 3
            assert all(os.getpgid(r.shell.pid) == r.pgid != os.getpgrp() for r in fleet.running)
            seen = _listen(sock, lambda s: all("GLOBAL_POSITION_INT" in s.get(v.system_id, {}) for v in cfg.vehicles),
                           send=_ask_for_positions(sock))
            for v in cfg.vehicles:
                hb = seen[v.system_id]["HEARTBEAT"]
                expected = {"arducopter": mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, "px4": mavlink2.MAV_AUTOPILOT_PX4}
                assert hb.autopilot == expected[v.autopilot.value]
                pos = seen[v.system_id]["GLOBAL_POSITION_INT"]
                north_m, east_m = latlon_to_ned_m_scalar(pos.lat / 1e7, pos.lon / 1e7, _origin(cfg))
                assert math.hypot(north_m - v.base_ned_m[0], east_m - v.base_ned_m[1]) < 0.05, v.system_id
            with BenchLink(fw.bench_connection(plan[0]), plan[0].system_id) as bench:
                assert bench.get_param("SYSID_THISMAV") == 1.0
            state = json.loads((tmp_path / "fleet.json").read_text())
            assert [i["pgid"] for i in state["instances"]] == pgids and state["firmware"] == "vehicle-sim"
            assert fleet.exited() == []
        assert not any(group_alive(p) for p in pgids)  # the shells and the simulators: every process gone
        assert fleet.running == []


def _up(tmp_path: Path, spawn: Callable[..., subprocess.Popen[str]], port: int) -> tuple[subprocess.Popen[str], list[int]]:
    config = tmp_path / "mission.yaml"
    config.write_text(yaml.safe_dump(_doc("demo-3.yaml", port)))
    proc = spawn([sys.executable, "-m", "gcs", "sitl", "up", "--config", str(config), "--firmware", "vehicle-sim",
                  "--binary", sys.executable, "--workdir", str(tmp_path / "sitl"), "--first-instance", "12"],
                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert proc.stdout is not None
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if "Ctrl-C stops them" in line:
            break
    else:
        raise AssertionError("".join(lines))
    pgids = [i["pgid"] for i in json.loads((tmp_path / "sitl" / "fleet.json").read_text())["instances"]]
    return proc, pgids


@pytest.mark.realtime
def test_gcs_sitl_up_stops_every_instance_on_ctrl_c(tmp_path: Path, spawn: Callable[..., subprocess.Popen[str]]) -> None:
    with _socket() as sock:
        proc, pgids = _up(tmp_path, spawn, sock.getsockname()[1])
        seen = _listen(sock, lambda s: set(s) >= {1, 2, 3})
        assert {sid for sid in seen if "HEARTBEAT" in seen[sid]} >= {1, 2, 3}
    assert all(group_alive(p) for p in pgids)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=WAIT_S)
    assert proc.returncode == 0, out
    assert "stopped 3 instances" in out
    assert not any(group_alive(p) for p in pgids)


@pytest.mark.realtime
def test_gcs_sitl_up_ends_with_status_1_when_an_instance_dies(tmp_path: Path,
                                                              spawn: Callable[..., subprocess.Popen[str]]) -> None:
    with _socket() as sock:
        proc, pgids = _up(tmp_path, spawn, sock.getsockname()[1])
    os.killpg(pgids[1], signal.SIGKILL)
    out, _ = proc.communicate(timeout=WAIT_S)
    assert proc.returncode == 1, out
    assert "instance 13 (sysid 2) exited" in out
    assert not any(group_alive(p) for p in pgids)  # the two others stopped with it
