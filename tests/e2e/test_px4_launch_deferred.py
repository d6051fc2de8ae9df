"""A PX4 whose pre-arm checks fail for a while (EKF2's "horizontal velocity unstable"; v1.14.3 SIH
did so for tens of seconds at a time on the ground between sorties): its arm stays "temporarily
rejected" through every resend, and the launch goes back to STANDBY (event ``launch_deferred``,
its field slot freed) to be tried again ``LAUNCH_RETRY_S`` later, instead of faulting the vehicle
for the rest of the mission. Virtual clock, real MAVLink bytes.

Found against PX4 v1.14.3 SIH at 3x: vehicle 3's third launch FAULTED after 16 refused arms, and
the mission ended one docking short."""

from __future__ import annotations

import dataclasses
from dataclasses import replace
from typing import Any

from e2e_helpers import first

from gcs.config.schema import MissionConfig
from gcs.lab.harness import VirtualMission, sim_setups
from gcs.mavlink.autopilots import AutopilotKind
from gcs.mission.vehicle import LAUNCH_RETRY_S
from gcs.station.ground_station import GroundStation

PREARM_S = 40.0
"""Vehicle seconds after boot until vehicle 1 passes its pre-arm checks (the others at once)."""


def test_a_temporarily_refused_arm_defers_the_launch_and_it_flies_once_the_checks_pass(demo_cfg: MissionConfig) -> None:
    # demo-3's shrunk packs, every vehicle a PX4: the first return comes within a few minutes
    cfg = dataclasses.replace(demo_cfg, vehicles=tuple(dataclasses.replace(v, autopilot=AutopilotKind.PX4)
                                                       for v in demo_cfg.vehicles))
    setups = [replace(s, params=replace(s.params, prearm_wait_s=PREARM_S if s.params.system_id == 1 else 0.0))
              for s in sim_setups(cfg)]
    vm = VirtualMission(cfg, setups=setups)
    events: list[dict[str, Any]] = []

    def sink(station: GroundStation, now_s: float) -> None:
        events.extend(station.take_events())

    vm.run(300.0, sink)
    assert first(events, "fault") is None
    deferred = [e for e in events if e["event"] == "launch_deferred"]
    assert len(deferred) == 1 and deferred[0]["system_id"] == 1 and deferred[0]["tries"] == 1
    assert "temporarily rejected" in deferred[0]["reason"]
    failed = [e for e in events if e["event"] == "command_failed" and e["system_id"] == 1]
    assert "Preflight Fail: horizontal velocity unstable" in failed[0]["vehicle_said"]
    # its slot went at once to the vehicle waiting docked (the initial launches stay staggered)
    t_deferred = deferred[0]["t_s"]
    took = [e for e in events if e["event"] == "launch" and e["t_s"] >= t_deferred]
    assert took[0]["system_id"] == 2 and took[0]["t_s"] - t_deferred <= 0.5
    assert [e["system_id"] for e in took[:2]] == [2, 3]
    # it waited docked as the standby and was launched when the first slot came free, past its
    # checks by then: armed, up, covering, still its first cycle
    again = first(events, "launch", 1, after_s=t_deferred)
    assert again is not None and again["t_s"] >= t_deferred + LAUNCH_RETRY_S and again["t_s"] > PREARM_S
    assert again["cycle"] == 1
    cover_1 = [e for e in events if e["event"] == "phase" and e["system_id"] == 1 and e["to"] == "cover"]
    assert cover_1 and cover_1[0]["t_s"] > again["t_s"]
    assert first(events, "action_failed", 1) is None  # deferred, not failed
