"""The persistent mission on three real PX4 v1.14.3 SIH instances (issue 17): demo-3's geometry
(config/sitl-px4-3.yaml), 3 cycles per vehicle, launched by the project's own launcher
(``--firmware px4``) and flown by ``gcs run``, at each speedup of ``PX4_SITL_SPEEDUPS`` (default 3:
PX4_SIM_SPEED_FACTOR and ``gcs run --speedup``; 1 takes three times as long). Skipped unless
``PX4_SITL_TREE`` names a tree built by tools/sitl/build_px4.sh (README "Flying real SITL").

The SIH pack drains by itself (SIM_BAT_DRAIN, ``PX4_SITL_DRAIN_S``, default 300 armed seconds)
and refills on disarm, so nothing is forced: every return is a low-voltage one, every swap the
firmware's. Verdicts come from the run's events, metrics, tlog and status line; deadlines are
mission seconds, the wall limits only catch a hang. The figures (launches, dockings, the
OFFBOARD/LOITER race, vehicle time against mission time) are printed (``-s``).
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import statistics
import struct
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav
from sitl_helpers import SitlMission, first_positions, free_udp_port, sitl_config, speedups, tlog_messages

from gcs.common.geo import GeoOrigin
from gcs.config.loader import load_config
from gcs.lab.sitl.bench import BenchLink
from gcs.lab.sitl.fleet import group_alive, plan_instances
from gcs.lab.sitl.px4 import PX4, binary_of_tree

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(3600)]

TREE_ENV, SPEEDUPS_ENV, DRAIN_ENV = "PX4_SITL_TREE", "PX4_SITL_SPEEDUPS", "PX4_SITL_DRAIN_S"
CONFIG = "sitl-px4-3.yaml"
CYCLES = 3
MISSION_BY_S = 1500.0
"""Mission seconds by which 3 cycles of 3 vehicles end (measured 900 s at SIM_BAT_DRAIN 300)."""
FIX_BY_S = 60.0
"""Vehicle seconds by which each instance reports its position (SIH's GPS and EKF2 up: ~10 s)."""
AT_BASE_M = 1.0
"""SIH's EKF position wanders 0.13-0.28 m (std) around a vehicle on the ground."""
OFFBOARD, LOITER = 6 << 16, (4 << 16) | (3 << 24)


@pytest.fixture(scope="session")
def px4_bin() -> Path:
    """The px4 binary of the tree in ``PX4_SITL_TREE`` (skip if unset, error if it is not built)."""
    value = os.environ.get(TREE_ENV)
    if not value:
        pytest.skip(f"{TREE_ENV} is not set: a PX4-Autopilot v1.14.3 tree built with "
                    "tools/sitl/build_px4.sh --source TREE (README 'Flying real SITL')")
    binary = binary_of_tree(Path(value))
    PX4().check(binary)
    return binary


def _speedups() -> list[float]:
    return speedups(SPEEDUPS_ENV, "3")


def _firmware() -> PX4:
    return PX4(drain_s=float(os.environ.get(DRAIN_ENV, "300")))


@pytest.mark.parametrize("speedup", _speedups(), ids=lambda s: f"x{s:g}")
def test_gcs_sitl_up_px4_boots_the_fleet_at_the_bases(px4_bin: Path, tmp_path: Path, speedup: float,
                                                      spawn: Callable[..., subprocess.Popen[str]]) -> None:
    port = free_udp_port()
    config = sitl_config(tmp_path, port, CONFIG)
    cfg = load_config(config)
    assert cfg.origin is not None
    origin = GeoOrigin(cfg.origin.lat_deg, cfg.origin.lon_deg, cfg.origin.alt_m)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(0.5)
    tree = px4_bin.parents[3]  # TREE/build/px4_sitl_default/bin/px4
    proc = spawn([sys.executable, "-m", "gcs", "sitl", "up", "--config", str(config), "--firmware", "px4",
                  "--source", str(tree), "--speedup", f"{speedup:g}", "--drain-s", "240",
                  "--workdir", str(tmp_path / "sitl")], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    with sock:  # PX4 streams positions unasked; those of its first 10 s (GPS and EKF2 coming up) are skipped
        at = first_positions(sock, proc, origin, len(cfg.vehicles), mav.MAV_AUTOPILOT_PX4, FIX_BY_S,
                             FIX_BY_S / speedup * 4 + 120, after_boot_ms=10_000)
    assert sorted(at) == [v.system_id for v in cfg.vehicles]
    for v in cfg.vehicles:
        north_m, east_m = at[v.system_id]
        assert math.hypot(north_m - v.base_ned_m[0], east_m - v.base_ned_m[1]) < AT_BASE_M, (v.system_id, at[v.system_id])
    plan = plan_instances(cfg, _firmware(), tmp_path / "sitl", speedup)
    with BenchLink(PX4().bench_connection(plan[1]), plan[1].system_id) as bench:  # the API link
        raw = bench.get_param("MAV_SYS_ID")  # an INT32 sent bytewise in the float
        assert struct.unpack("<i", struct.pack("<f", raw))[0] == plan[1].system_id
        assert bench.get_param("SIM_BAT_DRAIN") == pytest.approx(240.0)
        assert bench.get_param("BAT1_V_CHARGED") == pytest.approx(4.05)
    pgids = [i["pgid"] for i in json.loads((tmp_path / "sitl" / "fleet.json").read_text())["instances"]]
    assert all(group_alive(p) for p in pgids)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, out
    assert not any(group_alive(p) for p in pgids), "an instance outlived gcs sitl up"


@pytest.fixture(params=_speedups(), ids=lambda s: f"x{s:g}")
def run(request: pytest.FixtureRequest, px4_bin: Path, tmp_path: Path,
        spawn: Callable[..., subprocess.Popen[str]]) -> Iterator[SitlMission]:
    mission = SitlMission(tmp_path, px4_bin, float(request.param), spawn, firmware=_firmware(), config=CONFIG)
    mission.start()
    try:
        yield mission
    finally:
        mission.stop()


def _race(events: list[dict[str, Any]], beats: list[Any], alts: list[Any]) -> list[dict[str, Any]]:
    """Per OFFBOARD ack of a launch: when it came after the takeoff's ack, the altitude then, and
    whether PX4's takeoff-done AUTO.LOITER showed after it (the race the re-request answers)."""
    t0 = min(m._timestamp for m in (beats[:1] + alts[:1])) if beats or alts else 0.0  # mission t = 0
    out = []
    for e in events:
        if e["event"] != "action_ok" or e.get("action") != "mode":
            continue
        sid, t = e["system_id"], e["t_s"]
        takeoffs = [x["t_s"] for x in events if x["event"] == "action_ok" and x.get("action") == "takeoff"
                    and x["system_id"] == sid and x["t_s"] < t]
        if not takeoffs:
            continue
        mine = [(a._timestamp - t0, a.relative_alt / 1000.0) for a in alts if a.get_srcSystem() == sid]
        alt = min(mine, key=lambda x: abs(x[0] - t))[1] if mine else math.nan
        after = [b for b in beats if b.get_srcSystem() == sid and t <= b._timestamp - t0 <= t + 20.0]
        out.append({"system_id": sid, "takeoff_to_offboard_s": t - max(takeoffs), "altitude_m": alt,
                    "undone": any(b.custom_mode == LOITER for b in after),
                    "offboard_seen_s": next((b._timestamp - t0 - t for b in after if b.custom_mode == OFFBOARD), None)})
    return out


def test_three_px4_vehicles_fly_three_cycles_each_every_relaunch_and_docking_counted(run: SitlMission) -> None:
    ev = run.wait_until("the mission's end", lambda ev: any(e["event"] == "mission_end" for e in ev), MISSION_BY_S)
    out, _ = run.proc.communicate(timeout=300)
    assert run.proc.returncode == 0, out
    end = next(e for e in ev if e["event"] == "mission_end")
    assert end["reason"] == "cycles", end
    n = len(run.cfg.vehicles)
    # a launch whose arm stayed temporarily rejected (EKF2's pre-flight checks, on the ground
    # between sorties) goes back to STANDBY and is tried again: counted, never a fault
    deferred = [e for e in ev if e["event"] == "launch_deferred"]
    # PX4's own failsafe taking a vehicle over (SIH's EKF2 once drifted one out of the geofence:
    # Hold, then Return) releases it, reported as such, never an override; back at its base it
    # flies its unfinished cycle again: one more launch and swap each
    failsafed = [e for e in ev if e["event"] == "autopilot_failsafe"]
    notable = [(round(e["t_s"], 1), e.get("system_id"), e["event"]) for e in ev if e["event"] in (
        "launch", "launch_deferred", "link_lost", "link_back", "lost_slot_released", "fault", "action_failed",
        "docking_failed", "landed_away", "override", "mode_rerequested", "predictive_release", "autopilot_failsafe")]
    assert end["launches"] == n * CYCLES + len(deferred) + len(failsafed), (end, notable)
    assert end["dockings_succeeded"] == end["dockings_attempted"] == n * CYCLES, end
    assert end["swaps"] == n * CYCLES + len(failsafed) and end["released"] == len(failsafed), end
    assert end["overrides"] == 0, (end, notable)
    assert end["invariants"]["total"] == 0 and not any(end.get("rejected", {}).values()), end
    bad = [e for e in ev if e["event"] in ("fault", "action_failed", "command_failed", "failsafe", "released",
                                           "docking_failed", "override")]
    assert bad == [], bad
    for sid in (v.system_id for v in run.cfg.vehicles):  # every relaunch after a docking went up
        launches = [e for e in ev if e["event"] == "launch" and e["system_id"] == sid]
        docked = [e for e in ev if e["event"] == "docking_succeeded" and e["system_id"] == sid]
        assert sorted({e["cycle"] for e in launches}) == list(range(1, CYCLES + 1)) and len(docked) == CYCLES, sid
    status = [line for line in out.splitlines() if "dropped=" in line]
    assert status and all(line.split("dropped=")[1].split()[0] == "0" for line in status), status[-1:]
    # the tlog: each sortie flew OFFBOARD, and after each disarm PX4 was back in OFFBOARD (the hold
    # step before the arm is what made every relaunch armable)
    beats = [m for m in tlog_messages(run.out / "telemetry.tlog", ("HEARTBEAT",)) if m.get_srcComponent() == 1]
    alts = tlog_messages(run.out / "telemetry.tlog", ("GLOBAL_POSITION_INT",))
    for sid in (v.system_id for v in run.cfg.vehicles):
        mine = [m for m in beats if m.get_srcSystem() == sid]
        offboard_sorties = sum(1 for a, b in zip(mine, mine[1:]) if b.custom_mode == OFFBOARD and b.base_mode & 128
                               and not (a.custom_mode == OFFBOARD and a.base_mode & 128))
        assert offboard_sorties >= CYCLES, sid
        assert not mine[-1].base_mode & 128, f"vehicle {sid} still armed at the end"
    race = _race(ev, beats, alts)
    assert len(race) >= n * CYCLES
    rerequested = [e for e in ev if e["event"] == "mode_rerequested"]
    # PX4's clock against the station's (SIH in lockstep at PX4_SIM_SPEED_FACTOR)
    rates = []
    for sid in (v.system_id for v in run.cfg.vehicles):
        mine = [m for m in alts if m.get_srcSystem() == sid]
        rates.append((mine[-1].time_boot_ms - mine[0].time_boot_ms) / 1000.0 / (mine[-1]._timestamp - mine[0]._timestamp))
    wall_s = time.monotonic() - run.started_wall_s
    print(f"\nPX4 SIH x{run.speedup:g}, SIM_BAT_DRAIN {run.firmware.bench_params(run.cfg)['SIM_BAT_DRAIN']:g} s: "
          f"mission {end['t_s']:.0f} s in {wall_s:.0f} s wall; launches {end['launches']} ({len(deferred)} "
          f"deferred, {len(failsafed)} after an autopilot failsafe), dockings {end['dockings_succeeded']}/"
          f"{end['dockings_attempted']}, faults 0, dropped=0; vehicle/mission time {min(rates):.4f}-{max(rates):.4f}")
    for e in failsafed:
        print(f"autopilot failsafe: vehicle {e['system_id']} at {e['t_s']:.0f} s in {e['phase']}: {e['report']!r} -> {e['mode']}")
    print(f"OFFBOARD acks {len(race)}: undone by the takeoff-done LOITER {sum(r['undone'] for r in race)}, "
          f"mode_rerequested {len(rerequested)}; takeoff ack -> OFFBOARD ack median "
          f"{statistics.median(r['takeoff_to_offboard_s'] for r in race):.2f} s at "
          f"{statistics.median(r['altitude_m'] for r in race):.2f} m (PX4's own end of takeoff: ~1.7 m)")
    assert min(rates) > 0.9, rates  # the speedup was honoured, within a busy machine's lockstep lag
