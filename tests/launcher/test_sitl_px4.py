"""The PX4 SITL backend (``gcs.lab.sitl.px4``, ``gcs sitl up --firmware px4``) without a PX4 build:
its command line, environment and startup files, and a stand-in ``px4`` started by the launcher
that reports what the real one would find (its arguments, its environment, the startup files on
``PATH`` the way PX4's rcS looks them up, the old parameter files gone).
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

from gcs.cli.main import main
from gcs.common.errors import ConfigError
from gcs.common.geo import GeoOrigin, latlon_to_ned_m_scalar
from gcs.config.loader import parse_config
from gcs.config.schema import MissionConfig
from gcs.lab.sitl.firmware import firmware_named
from gcs.lab.sitl.fleet import SitlFleet, group_alive, plan_instances
from gcs.lab.sitl.px4 import BINARY_IN_TREE, DEFAULT_TIMEOUTS, PX4, etc_of

CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"
WAIT_S = 60.0
"""Wall limit of a wait on a stand-in's report (a hang); it normally comes within a second."""

# What the stand-in reports: its argv, the environment PX4 reads, the `param` and `mavlink`
# commands of the startup files its rcS would source (PATH as px4 and rcS make it: the binary's
# folder first, init.d-posix, with PX4's own px4-rc.* files, last; `. NAME` searches PATH),
# whether the old parameter files survived; then it waits to be stopped.
FAKE_PX4 = """#!/bin/sh
PATH="$(dirname "$0"):$PATH:$(dirname "$0")/../etc/init.d-posix"
param() { echo "sourced=param $*"; }
mavlink() { echo "sourced=mavlink $*"; }
{
  printf 'argv='; printf '%s|' "$@"; echo
  echo "cwd=$(pwd)"
  for v in PX4_SYS_AUTOSTART PX4_SIMULATOR PX4_SIM_MODEL PX4_HOME_LAT PX4_HOME_LON PX4_SIM_SPEED_FACTOR; do
    eval "echo $v=\\$$v"
  done
  . px4-rc.params
  . px4-rc.mavlink
  for f in parameters.bson parameters_backup.bson dataman; do [ -e "$f" ] && echo "left=$f"; done
} > report.tmp
mv report.tmp report.txt
exec sleep 3600
"""


def _cfg(name: str = "sitl-px4-3.yaml", port: int = 14550) -> MissionConfig:
    doc = yaml.safe_load((CONFIG_DIR / name).read_text())
    doc["battery_model"] = str(CONFIG_DIR / doc["battery_model"])
    doc["link"]["connection"] = f"udpin:0.0.0.0:{port}"
    return parse_config(doc, CONFIG_DIR)


def _origin(cfg: MissionConfig) -> GeoOrigin:
    assert cfg.origin is not None
    return GeoOrigin(cfg.origin.lat_deg, cfg.origin.lon_deg, cfg.origin.alt_m)


def _fake_tree(tmp_path: Path, script: str = "#!/bin/sh\n") -> Path:
    """A PX4 tree's build shape: bin/px4 and etc/init.d-posix/ (with PX4's own rc files) beside it."""
    tree = tmp_path / "px4"
    binary = tree / BINARY_IN_TREE
    binary.parent.mkdir(parents=True)
    binary.write_text(script)
    binary.chmod(0o755)
    init = etc_of(binary) / "init.d-posix"
    init.mkdir(parents=True)
    (init / "rcS").write_text("#!/bin/sh\n")
    for name in ("px4-rc.params", "px4-rc.mavlink"):  # what an instance must not source
        (init / name).write_text("param set FROM_THE_TREE 1\nmavlink start -u 18570 -r 4000000\n")
    return tree


def _rc_params(text: str) -> dict[str, str]:
    out = {}
    for line in text.splitlines():
        param, verb, name, value = line.split()
        assert (param, verb) == ("param", "set"), line
        out[name] = value
    return out


@pytest.mark.parametrize("speedup", [1.0, 3.0])
def test_px4_launch_boots_each_instance_at_its_base_with_its_sysid_and_the_stations_port(
        tmp_path: Path, speedup: float) -> None:
    binary = _fake_tree(tmp_path) / BINARY_IN_TREE
    cfg = _cfg(port=14777)
    fw = PX4(drain_s=120.0)
    fw.check(binary)
    params = fw.bench_params(cfg)
    assert params == {"BAT1_N_CELLS": 3.0, "BAT1_V_CHARGED": pytest.approx(4.05), "BAT1_V_EMPTY": pytest.approx(3.3),
                      "SIM_BAT_DRAIN": 120.0, "SIM_BAT_MIN_PCT": 0.0, "SDLOG_MODE": -1.0}
    for inst, v in zip(plan_instances(cfg, fw, tmp_path / "run", speedup=speedup, first_index=2), cfg.vehicles):
        launch = fw.launch(binary, inst, params)
        argv = list(launch.argv)
        # the old parameters and dataman removed, then px4 itself in the launcher's shell
        assert argv[:2] == ["/bin/sh", "-c"] and "rm -f parameters.bson parameters_backup.bson dataman" in argv[2]
        assert argv[3:] == [str(binary.resolve()), "-i", str(inst.index), "-d", "-w", str(inst.workdir.resolve()),
                            str(etc_of(binary))]
        env = launch.env
        assert (env["PX4_SYS_AUTOSTART"], env["PX4_SIMULATOR"], env["PX4_SIM_MODEL"]) == ("10040", "sihsim",
                                                                                        "sihsim_quadx")
        lat_e7, lon_e7 = int(env["PX4_HOME_LAT"]), int(env["PX4_HOME_LON"])  # INT32 deg * 1e7, verbatim
        north_m, east_m = latlon_to_ned_m_scalar(lat_e7 / 1e7, lon_e7 / 1e7, _origin(cfg))
        assert math.hypot(north_m - v.base_ned_m[0], east_m - v.base_ned_m[1]) < 0.02
        assert env["PATH"].split(":")[0] == str(inst.workdir.resolve())
        assert env.get("PX4_SIM_SPEED_FACTOR") == (None if speedup == 1.0 else "3")
        rc = _rc_params(launch.files["px4-rc.params"])
        assert rc["MAV_SYS_ID"] == str(v.system_id) and rc["SIH_LOC_H0"] == "0"
        assert (rc["BAT1_N_CELLS"], rc["BAT1_V_CHARGED"], rc["BAT1_V_EMPTY"]) == ("3", "4.05", "3.3")
        assert (rc["SIM_BAT_DRAIN"], rc["SIM_BAT_MIN_PCT"], rc["SDLOG_MODE"]) == ("120", "0", "-1")
        # rcS stretches these by the speed factor for a wall-clock GCS; the station runs scaled too
        timeouts = {k: rc.get(k) for k in DEFAULT_TIMEOUTS}
        assert timeouts == ({k: None for k in DEFAULT_TIMEOUTS} if speedup == 1.0 else
                            {"COM_DL_LOSS_T": "10", "COM_RC_LOSS_T": "0.5", "COM_OF_LOSS_T": "1", "COM_OBC_LOSS_T": "5"})
        mav = launch.files["px4-rc.mavlink"].splitlines()
        assert f"mavlink start -x -u {18570 + inst.index} -r 4000000 -f -t 127.0.0.1 -o 14777" in mav
        assert f"mavlink start -x -u {14580 + inst.index} -r 4000000 -f -m onboard -o {14540 + inst.index}" in mav
        assert sum(line.startswith("mavlink start") for line in mav) == 2  # GCS and API links only
        assert not [line for line in mav if line.startswith("mavlink stream")]  # normal mode's rates
        assert fw.bench_connection(inst) == f"udpout:127.0.0.1:{14580 + inst.index}"


def test_px4_refuses_a_missing_build_and_a_pack_that_is_not_3s(tmp_path: Path) -> None:
    binary = _fake_tree(tmp_path) / BINARY_IN_TREE
    with pytest.raises(ConfigError, match="--binary: .* is not an executable file .*build_px4.sh"):
        PX4().check(tmp_path / "nothing")
    (etc_of(binary) / "init.d-posix" / "rcS").unlink()
    with pytest.raises(ConfigError, match="--binary: .*rcS not found"):
        PX4().check(binary)
    with pytest.raises(ConfigError, match="--drain-s"):
        PX4(drain_s=0.0)
    doc = yaml.safe_load((CONFIG_DIR / "sitl-px4-3.yaml").read_text())
    doc["battery_model"] = str(CONFIG_DIR / doc["battery_model"])
    doc["mission"]["charged_voltage_v"] = 16.8  # a 4S pack's
    with pytest.raises(ConfigError, match="mission.charged_voltage_v: PX4's SIH pack is 3S"):
        PX4().bench_params(parse_config(doc, CONFIG_DIR))
    with pytest.raises(ConfigError, match=r"vehicles\[0\].autopilot: is arducopter: --firmware px4 flies px4"):
        plan_instances(_cfg("sitl-3.yaml"), firmware_named("px4"), tmp_path)


def _report(workdir: Path) -> dict[str, Any]:
    deadline = time.monotonic() + WAIT_S
    while not (workdir / "report.txt").exists():
        assert time.monotonic() < deadline, f"no report in {workdir}: {(workdir / 'firmware.log').read_text()}"
        time.sleep(0.05)  # the stand-in writes it once at its start
    out: dict[str, Any] = {"left": [], "sourced": []}
    for line in (workdir / "report.txt").read_text().splitlines():
        key, _, value = line.partition("=")
        if key in ("left", "sourced"):
            out[key].append(value)
        else:
            out[key] = value
    return out


@pytest.mark.realtime
def test_px4_instances_find_their_startup_files_start_fresh_and_stop_by_process_group(tmp_path: Path) -> None:
    binary = _fake_tree(tmp_path, FAKE_PX4) / BINARY_IN_TREE
    cfg = _cfg(port=14888)
    fw = PX4()
    plan = plan_instances(cfg, fw, tmp_path / "sitl", speedup=2.0)
    for inst in plan:  # a run before left its parameters and missions behind
        inst.workdir.mkdir(parents=True)
        for name in ("parameters.bson", "parameters_backup.bson", "dataman"):
            (inst.workdir / name).write_bytes(b"old")
    with SitlFleet(fw, binary, plan, fw.bench_params(cfg), tmp_path / "sitl") as fleet:
        pgids = [r.pgid for r in fleet.running]
        for inst in plan:
            rep = _report(inst.workdir)
            wd = str(inst.workdir.resolve())
            assert rep["argv"] == f"-i|{inst.index}|-d|-w|{wd}|{etc_of(binary)}|"
            assert rep["cwd"] == wd
            files = (inst.workdir / "px4-rc.params").read_text() + (inst.workdir / "px4-rc.mavlink").read_text()
            assert rep["sourced"] == [line for line in files.splitlines() if line and not line.startswith("#")]
            assert rep["left"] == []
            assert (rep["PX4_SYS_AUTOSTART"], rep["PX4_SIM_SPEED_FACTOR"]) == ("10040", "2")
            assert _rc_params((inst.workdir / "px4-rc.params").read_text())["MAV_SYS_ID"] == str(inst.system_id)
        assert fleet.exited() == [] and all(group_alive(p) for p in pgids)
    assert not any(group_alive(p) for p in pgids)


def test_gcs_sitl_up_px4_options_are_px4s(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = str(CONFIG_DIR / "sitl-px4-3.yaml")
    assert main(["sitl", "up", "--config", str(CONFIG_DIR / "sitl-3.yaml"), "--source", str(tmp_path),
                 "--workdir", str(tmp_path / "w")]) == 2
    assert "--source: only for --firmware px4 (got arducopter)" in capsys.readouterr().err
    assert main(["sitl", "up", "--config", config, "--firmware", "px4", "--workdir", str(tmp_path / "w")]) == 2
    assert "--binary: required" in capsys.readouterr().err
    assert main(["sitl", "up", "--config", config, "--firmware", "px4", "--source", str(tmp_path / "nowhere"),
                 "--workdir", str(tmp_path / "w")]) == 2
    err = capsys.readouterr().err
    assert f"--binary: {tmp_path / 'nowhere' / BINARY_IN_TREE} is not an executable file" in err and "build_px4.sh" in err
    assert main(["sitl", "up", "--config", config, "--firmware", "arducopter", "--drain-s", "100",
                 "--binary", sys.executable]) == 2
    assert "--drain-s: only for --firmware px4" in capsys.readouterr().err


@pytest.mark.realtime
def test_gcs_sitl_up_px4_from_a_source_tree_stops_on_ctrl_c(tmp_path: Path,
                                                           spawn: Callable[..., subprocess.Popen[str]]) -> None:
    tree = _fake_tree(tmp_path, FAKE_PX4)
    doc = yaml.safe_load((CONFIG_DIR / "sitl-px4-3.yaml").read_text())
    doc["battery_model"] = str(CONFIG_DIR / doc["battery_model"])
    config = tmp_path / "mission.yaml"
    config.write_text(yaml.safe_dump(doc))
    proc = spawn([sys.executable, "-m", "gcs", "sitl", "up", "--config", str(config), "--firmware", "px4",
                  "--source", str(tree), "--drain-s", "90", "--workdir", str(tmp_path / "sitl")],
                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert proc.stdout is not None
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if "Ctrl-C stops them" in line:
            break
    else:
        raise AssertionError("".join(lines))
    state = json.loads((tmp_path / "sitl" / "fleet.json").read_text())
    assert state["firmware"] == "px4" and state["binary"] == str(tree / BINARY_IN_TREE)
    pgids = [i["pgid"] for i in state["instances"]]
    for i in range(3):
        assert _report(tmp_path / "sitl" / str(i))["PX4_HOME_LAT"]
        assert _rc_params((tmp_path / "sitl" / str(i) / "px4-rc.params").read_text())["SIM_BAT_DRAIN"] == "90"
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=WAIT_S)
    assert proc.returncode == 0, "".join(lines) + out
    assert not any(group_alive(p) for p in pgids)
