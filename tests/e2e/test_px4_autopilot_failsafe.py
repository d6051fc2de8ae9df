"""An autopilot's own failsafe in the middle of a sortie is the autopilot's, not an operator's
override: the station waits out its Hold, releases the vehicle at its Return
(``autopilot_failsafe``), never re-asserts its mode against the failsafe, and once the autopilot
has brought it home it is swapped and flies its unfinished cycle again. Virtual clock, real
MAVLink bytes, the simulator's PX4 v1.14 personality.

Found against PX4 v1.14.3 SIH at 3x (issue 17): EKF2 drifted vehicle 2 out of the geofence while it
covered; PX4 said "Failsafe activated, entering Hold for 5 seconds", held in AUTO.LOITER, returned
and landed at its home; the station counted an operator override and released it, and the
mission ended with 10 launches for 9 cycles and nothing saying why."""

from __future__ import annotations

import dataclasses
from typing import Any

import pytest

from gcs.config.schema import MissionConfig
from gcs.lab.harness import VirtualMission
from gcs.mavlink.autopilots import AutopilotKind
from gcs.station.ground_station import GroundStation

BREACHED_SID = 2
CEILING_M = 1.0
"""GF_MAX_VER_DIST lowered under the cover altitude (2 m) while vehicle 2 covers: PX4's geofence
failsafe (GF_ACTION Return: Hold COM_FAIL_ACT_T 5 s, then Return)."""


@pytest.mark.parametrize("texts_lost", [False, True], ids=["reported", "statustext-lost"])
def test_a_px4_geofence_failsafe_in_cover_releases_the_vehicle_and_is_never_fought(demo_cfg: MissionConfig,
                                                                                   texts_lost: bool) -> None:
    """statustext-lost: PX4's "Failsafe activated" texts never arrive (a lossy link; the simulator
    is told not to send them), the HEARTBEAT's MAV_STATE_CRITICAL alone says it."""
    vehicles = tuple(dataclasses.replace(v, autopilot=AutopilotKind.PX4) for v in demo_cfg.vehicles)
    cfg = dataclasses.replace(
        demo_cfg, vehicles=vehicles,
        mission=dataclasses.replace(demo_cfg.mission, cycles=2, duration_s=1500.0, on_override="reassert"),
        autopilot_failsafes=dataclasses.replace(demo_cfg.autopilot_failsafes, enabled=True))
    vm = VirtualMission(cfg)
    sim = vm.vehicles[BREACHED_SID]
    if texts_lost:
        sim.failsafes._notify = lambda kind, text: sim._event(kind, text, send=kind != "failsafe_px4")
    events: list[dict[str, Any]] = []
    state: dict[str, float] = {}

    def on_tick(station: GroundStation, now_s: float) -> None:
        events.extend(station.take_events())
        phase = station.planner.vehicle(BREACHED_SID).phase.value
        if "breach_s" not in state and phase == "cover":
            state.setdefault("cover_s", now_s)
            if now_s - state["cover_s"] >= 10.0:
                state["breach_s"], state["ceiling_m"] = now_s, sim.autopilot.setting("fence_alt_max_m")
                sim.autopilot.set_setting("fence_alt_max_m", CEILING_M)
        if "breach_s" in state and "restored_s" not in state and not sim.armed:
            state["restored_s"] = now_s  # down and disarmed: the fence the station set, again
            sim.autopilot.set_setting("fence_alt_max_m", state["ceiling_m"])

    vm.run(1500.0, on_tick)
    assert "restored_s" in state
    plan = vm.station.planner
    mine = [e for e in events if e.get("system_id") == BREACHED_SID]
    failsafed = [e for e in mine if e["event"] == "autopilot_failsafe"]
    # its Hold (COM_FAIL_ACT_T, 5 s) waited out, released at its Return
    assert len(failsafed) == 1 and failsafed[0]["phase"] == "cover" and failsafed[0]["mode"] == "RTL"
    # v1.14.3's text as the delayed action starts, or the HEARTBEAT's flag alone
    assert failsafed[0]["report"] == ("HEARTBEAT system_status CRITICAL" if texts_lost else "Failsafe activated")
    t_fs = failsafed[0]["t_s"]
    assert 5.0 <= t_fs - state["breach_s"] < 8.0
    assert not [e for e in mine if e["event"] == "mode_rerequested"]
    # not an override, and the station never asked for OFFBOARD again while the autopilot flew it home
    assert not [e for e in events if e["event"] in ("override", "override_reasserted", "fault")]
    assert plan.overrides == 0 and plan.released == 1
    assert not [e for e in mine if e["event"] == "action" and t_fs <= e["t_s"] <= state["restored_s"]]
    # the autopilot's Return brought it to its base: swapped, and its unfinished cycle flown again
    phases = [(e["from"], e["to"]) for e in mine if e["event"] == "phase" and e["t_s"] >= t_fs]
    assert phases[:3] == [("cover", "released"), ("released", "swap"), ("swap", "standby")]
    launches = [e for e in mine if e["event"] == "launch"]
    assert [e["cycle"] for e in launches] == [1, 1, 2]  # its first cycle flown again, then its second
    assert vm.station.finished
    assert [(v.phase.value, v.cycles_done) for v in plan.vehicles] == [("done", 2)] * 3
    counters = plan.counters()
    assert counters["launches"] == 3 * 2 + 1
    assert counters["dockings_succeeded"] == counters["dockings_attempted"] == 3 * 2
