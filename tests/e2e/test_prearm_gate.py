"""A fleet that boots as real ArduCopter SITL boots (no position estimate for tens of seconds,
arming refused meanwhile): the station launches nobody before its autopilot's pre-arm checks pass
(SYS_STATUS PREARM_CHECK) instead of faulting every launch on the refused arm, and the launches
held at the start stay staggered. Virtual clock, real MAVLink bytes.

Found against ArduCopter 4.5.4 SITL: ``gcs run`` started with a fresh ``gcs sitl up`` fleet had
every vehicle FAULTED 3 s into the mission ("Arm: Need Position Estimate")."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from e2e_helpers import CONFIG_DIR, first

from gcs.config.loader import load_config
from gcs.lab.harness import VirtualMission, sim_setups
from gcs.station.ground_station import GroundStation

PREARM_S = {1: 40.0, 2: 25.0, 3: 30.0}
"""Vehicle seconds after boot until each ArduCopter of config/sitl-3.yaml could arm."""


def _prearm(events: list[dict[str, Any]], system_id: int, ok: bool) -> dict[str, Any] | None:
    return next((e for e in events if e["event"] == "prearm" and e["system_id"] == system_id and e["ok"] is ok), None)


def test_launches_wait_for_the_prearm_checks_and_stay_staggered() -> None:
    cfg = load_config(CONFIG_DIR / "sitl-3.yaml")
    setups = [replace(s, params=replace(s.params, position_fix_s=8.0, prearm_wait_s=PREARM_S[s.params.system_id]))
              for s in sim_setups(cfg)]
    vm = VirtualMission(cfg, setups=setups)
    events: list[dict[str, Any]] = []

    def sink(station: GroundStation, now_s: float) -> None:
        events.extend(station.take_events())

    vm.run(90.0, sink)
    assert first(events, "fault") is None and first(events, "action_failed") is None
    launches = [e for e in events if e["event"] == "launch"]
    assert [e["system_id"] for e in launches] == [2, 3]  # the first two ready; vehicle 1 waits docked
    for e in launches:
        held, ready = _prearm(events, e["system_id"], False), _prearm(events, e["system_id"], True)
        assert held is not None and ready is not None and held["t_s"] < ready["t_s"] <= e["t_s"]
        assert e["t_s"] >= PREARM_S[e["system_id"]] - 1.0
    # vehicle 3 was ready 5 s after vehicle 2 went: it still goes a launch interval later
    assert launches[1]["t_s"] - launches[0]["t_s"] >= cfg.mission.launch_interval_s - 1e-6
    covering = {e["system_id"] for e in events if e["event"] == "phase" and e["to"] == "cover"}
    assert covering == {2, 3}
