"""Who flies a real ArduCopter when the station does not: a second ground station's mode change
(an override: the station releases that vehicle and leaves it alone), then the station killed
outright with the autopilot failsafes it armed (every vehicle it was flying returns and lands by
itself, on FS_GCS_ENABLE).

After the kill the station's files end: the bench's own links watch the vehicles, in vehicle time
(``time_boot_ms`` of their messages).
"""

from __future__ import annotations

import math
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from sitl_helpers import (
    ARDUCOPTER_MODES,
    SitlMission,
    covering,
    first,
    phase_at,
    sitl_mission,
    speedups,
    tlog_messages,
)

from gcs.common.errors import LinkError
from gcs.lab.sitl.bench import BenchLink

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(1800)]

COVER_BY_S = 240.0
STAGE_S = 120.0
HELD_S = 8.0
"""Mission seconds after the override within which the station must not take the vehicle back."""
LAND_BY_S = 90.0
"""Vehicle seconds after the kill by which every vehicle the station flew is down and disarmed."""
MAV_CMD_SET_MESSAGE_INTERVAL = 511
GLOBAL_POSITION_INT = 33


@pytest.fixture(params=speedups(), ids=lambda s: f"x{s:g}")
def run(request: pytest.FixtureRequest, arducopter_bin: Path, tmp_path: Path,
        spawn: Callable[..., subprocess.Popen[str]]) -> Iterator[SitlMission]:
    yield from sitl_mission(tmp_path, arducopter_bin, float(request.param), spawn)


def _watch(bench: BenchLink, until: Callable[[Any, Any], bool], vehicle_s: float) -> tuple[Any, Any]:
    """Read HEARTBEAT and GLOBAL_POSITION_INT on the bench link until ``until(heartbeat, position)``;
    fail once ``vehicle_s`` vehicle seconds (``time_boot_ms``) have passed since the first position
    read. The last pair."""
    hb, pos = None, None
    start_ms = None
    while True:
        msg = bench.recv(("HEARTBEAT", "GLOBAL_POSITION_INT"), 30.0)
        if msg is None:
            raise LinkError(f"vehicle {bench.system_id}: silent on the bench link")
        if msg.get_type() == "HEARTBEAT":
            if msg.get_srcComponent() == 1:
                hb = msg
        else:
            pos = msg
            start_ms = msg.time_boot_ms if start_ms is None else start_ms
        if hb is not None and pos is not None:
            if until(hb, pos):
                return hb, pos
            assert pos.time_boot_ms - start_ms <= vehicle_s * 1000, \
                f"vehicle {bench.system_id}: mode {hb.custom_mode} armed {bool(hb.base_mode & 128)} " \
                f"alt {pos.relative_alt / 1000:.2f} m after {vehicle_s:g} vehicle s"


def test_override_by_a_second_gcs_then_the_station_killed(run: SitlMission) -> None:
    run.wait_until("vehicles 1 and 2 cover", lambda ev: covering(ev) >= {1, 2}, COVER_BY_S)
    for sid in (1, 2, 3):  # the bench's own position stream (ArduPilot keeps rates per link)
        assert run.bench(sid).command(MAV_CMD_SET_MESSAGE_INTERVAL, (GLOBAL_POSITION_INT, 200_000)) == 0

    # a second GCS switches vehicle 1 to LOITER: the station releases it, frees its slot, stays off it
    t_override = run.mission_s()
    assert run.bench(1).set_mode(ARDUCOPTER_MODES["LOITER"]) == 0
    ov = run.wait_until("override seen", lambda ev: first(ev, "override", 1, t_override), t_override + STAGE_S)
    assert ov["mode"] == "LOITER" and ov["action"] == "release"
    assert phase_at(run.events(), 1, "released", t_override) is not None
    run.wait_until("vehicle 3 launched into the freed slot", lambda ev: first(ev, "launch", 3, t_override),
                   ov["t_s"] + STAGE_S)
    run.wait_until("vehicle 3 covers", lambda ev: 3 in covering(ev), ov["t_s"] + STAGE_S)
    run.wait_mission_s(max(run.mission_s(), ov["t_s"] + HELD_S))
    beats = [m for m in tlog_messages(run.out / "telemetry.tlog", ("HEARTBEAT",))
             if m.get_srcSystem() == 1 and m.get_srcComponent() == 1]
    after = [m.custom_mode for m in beats[-int(HELD_S):]]  # ArduCopter's HEARTBEAT: 1 Hz
    assert after and set(after) == {ARDUCOPTER_MODES["LOITER"]}, after

    # the station killed: what it flew returns by itself; vehicle 1 stays with the GCS that took it
    flown = {2, 3}
    for sid in (1, 2, 3):
        run.bench(sid).drain()
    run.proc.kill()
    run.proc.communicate(timeout=60)
    homes = {i.system_id: i.home for i in run.plan}
    for sid in sorted(flown):
        hb, _ = _watch(run.bench(sid), lambda hb, pos: hb.custom_mode in (ARDUCOPTER_MODES["RTL"], ARDUCOPTER_MODES["LAND"]),
                       run.cfg.autopilot_failsafes.gcs_loss.timeout_s + 5.0)
        hb, pos = _watch(run.bench(sid), lambda hb, pos: not hb.base_mode & 128, LAND_BY_S)
        north_m = (pos.lat / 1e7 - homes[sid].lat_deg) * math.pi / 180 * 6378137.0
        east_m = (pos.lon / 1e7 - homes[sid].lon_deg) * math.pi / 180 * 6378137.0 * math.cos(math.radians(homes[sid].lat_deg))
        assert math.hypot(north_m, east_m) < 1.5, f"vehicle {sid} landed {math.hypot(north_m, east_m):.2f} m from home"
        assert abs(pos.relative_alt) < 300, pos.relative_alt
    hb, _ = _watch(run.bench(1), lambda hb, pos: True, 5.0)
    assert hb.custom_mode == ARDUCOPTER_MODES["LOITER"] and hb.base_mode & 128  # FS_OPTIONS 16: a pilot mode goes on
