"""The ground service SIGKILLed mid-mission and restarted from its journal (issue 6).

The simulated fleet runs in its own process (``vehicle-sim``, fleet YAML generated from
config/demo-3.yaml), the service in another (``gcs run``), both at SPEEDUP. All three vehicles are
launched (field_count 3) so that both autopilots are in the air at the kill. While the service is
dead the autopilots hold on their own timeouts (ArduCopter: GUIDED velocity timeout, 3 s, then it
brakes to a stop; PX4: offboard loss, 1 s, then POSCTL); ``gcs run --resume`` then takes the
mission back: every vehicle LOST until it is heard, mode re-asserted, setpoints flow, COVER again,
and the mission goes on to its end with its cycle counts and events log continued.

A real-time smoke test (``realtime``): every deadline is in the vehicles' own time (their
time_boot_ms, which a loaded machine slows down with them); the wall limits only catch a hang. The
heartbeat timeout is generous: a loaded machine can stall a child for a second, several mission
seconds at this speedup.
"""

from __future__ import annotations

import functools
import math
import os
import signal
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest
from restart_helpers import (
    Listener,
    free_udp_port,
    read_events,
    start,
    wait_for,
    write_fleet_yaml,
    write_mission_yaml,
)

from gcs.config.loader import load_config
from gcs.edge.journal import load_journal
from gcs.mavlink.autopilots import AutopilotKind

SPEEDUP = 3.0  # each child needs ~0.04 CPU s per mission s: 3x keeps up on a loaded machine
HOLD_SPEED_M_S = 0.05
DOWN_MISSION_S = 12.0
"""How long (vehicle seconds) the service stays dead: longer than either autopilot's timeout."""
GCS_LOSS_TIMEOUT_S = 60.0
"""The autopilots' GCS-loss failsafe timeout (vehicle s): well beyond the downtime and restart."""
COVER_BY_S = 200.0
"""Vehicle time by which all three cover (about 35 s when the CPU keeps up)."""

pytestmark = [pytest.mark.realtime,
              pytest.mark.skipif(os.name != "posix", reason="SIGKILL and UDP subprocesses: POSIX only")]


def _phase_of(events: list[dict], sid: int, after: int = 0) -> str | None:
    phases = [e["to"] for e in events[after:] if e["event"] == "phase" and e.get("system_id") == sid]
    return phases[-1] if phases else None


def test_sigkill_then_resume_from_the_journal(tmp_path: Path, spawn: Callable[..., subprocess.Popen[bytes]]) -> None:
    port = free_udp_port()
    # All three fly (the PX4 one too); the mission ends well after the restart, and every vehicle
    # docks after it (returning at the end). The autopilots' own failsafes are set up (the default),
    # with a GCS-loss timeout longer than the downtime: the vehicles hold, not return, meanwhile.
    mission = write_mission_yaml(tmp_path / "mission.yaml", port, link={"heartbeat_timeout_s": 10.0},
                                 failsafes={"gcs_loss": {"timeout_s": GCS_LOSS_TIMEOUT_S}}, field_count=3,
                                 launch_interval_s=2, duration_s=120)
    cfg = load_config(mission)
    fleet = write_fleet_yaml(tmp_path / "fleet.yaml", mission)
    out = tmp_path / "run"
    events_path, journal_path = out / "events.jsonl", out / "journal.json"
    listener = Listener()
    sim_log, gcs_log = tmp_path / "vehicle-sim.log", tmp_path / "gcs.log"
    sim = start(spawn, ["-m", "vehicle_sim", "--fleet", str(fleet), "--gcs", f"127.0.0.1:{port}",
                 "--gcs", f"127.0.0.1:{listener.port}", "--speedup", str(SPEEDUP), "--status-interval", "0"],
                sim_log)
    gcs_cmd = ["-m", "gcs", "run", "--config", str(mission), "--out", str(out), "--no-live",
               "--speedup", str(SPEEDUP)]
    gcs = start(spawn, gcs_cmd, gcs_log)
    procs, logs = [sim, gcs], [sim_log, gcs_log]
    try:
        # ---- 1. the mission flies: every vehicle covers
        def all_cover() -> bool:
            ev = read_events(events_path)
            return all(_phase_of(ev, v.system_id) == "cover" for v in cfg.vehicles)

        wait_for("all three vehicles in COVER", all_cover, COVER_BY_S, listener, procs, logs)
        covered_s = wait_for("the journal", journal_path.exists, None, listener, procs, logs)

        # ---- 2. SIGKILL: no shutdown, no landing, nothing flushed beyond what was written
        gcs.send_signal(signal.SIGKILL)
        gcs.wait(timeout=10)
        listener.poll()
        killed_s = max(covered_s, listener.vehicle_s())  # vehicle time at the kill
        before = read_events(events_path)
        journal = load_journal(journal_path, cfg)
        # The journal is as far as the log, or one tick behind it (killed between the two writes).
        unjournaled = before[journal.event_seq:]
        assert journal.event_seq <= len(before) and len({e["t_s"] for e in unjournaled}) <= 1, unjournaled
        assert journal.planner["counters"]["launches"] == 3

        def holding(sid: int) -> bool:
            v = listener.vehicles.get(sid)
            if v is None or not v.history or v.history[-1][0] <= killed_s:
                return False
            # PX4 v1.14: offboard lost -> POSCTL (COM_OBL_RC_ACT 0); ArduCopter brakes in GUIDED
            mode_ok = v.mode == "POSCTL" if cfg.vehicle(sid).autopilot is AutopilotKind.PX4 else v.mode == "GUIDED"
            return mode_ok and v.armed and v.speed_m_s < HOLD_SPEED_M_S and v.altitude_m > 1.0

        for v in cfg.vehicles:
            wait_for(f"vehicle {v.system_id} holding", functools.partial(holding, v.system_id),
                     killed_s + DOWN_MISSION_S, listener, [sim], [sim_log])
        hold_after_s, speed_before_m_s = {}, {}
        for v in cfg.vehicles:  # when each came to a stop (vehicle s after the kill), from what speed
            hist = listener.vehicles[v.system_id].history
            stopped = next(h[0] for h in hist if h[0] > killed_s and h[3] < HOLD_SPEED_M_S
                           and all(g[3] < HOLD_SPEED_M_S for g in hist if g[0] >= h[0]))
            hold_after_s[v.system_id] = round(stopped - killed_s, 2)
            speed_before_m_s[v.system_id] = round(max(h[3] for h in hist if 0 <= killed_s - h[0] <= 2.0), 3)
        # They stay put, in the air, until the service is back.
        wait_for("the downtime", lambda: listener.vehicle_s() >= killed_s + DOWN_MISSION_S, None,
                 listener, [sim], [sim_log])
        for v in cfg.vehicles:
            tail = [h for h in listener.vehicles[v.system_id].history
                    if h[0] > killed_s + hold_after_s[v.system_id] + 1.0]
            assert tail and all(armed and alt > 1.0 and speed < HOLD_SPEED_M_S for _, _, armed, speed, alt in tail), \
                (v.system_id, tail[-5:])
        print(f"stopped after (vehicle s): {hold_after_s}; peak speed before the kill (m/s): {speed_before_m_s}")

        # ---- 3. restart with --resume: the vehicles are taken back
        gcs = start(spawn, [*gcs_cmd, "--resume"], gcs_log)
        procs = [sim, gcs]
        restart_s = listener.vehicle_s()

        def taken_back() -> bool:
            ev = read_events(events_path)[len(before):]
            return all(_phase_of(ev, v.system_id) == "cover" for v in cfg.vehicles) and all(
                listener.vehicles[v.system_id].mode in ("GUIDED", "OFFBOARD") for v in cfg.vehicles)

        took_back_s = wait_for("every vehicle back in COVER", taken_back, restart_s + 150.0, listener, procs, logs)
        held_s = took_back_s - killed_s
        print(f"held for {held_s:.1f} vehicle s; taken back {took_back_s - restart_s:.1f} vehicle s after the restart")
        # Setpoints flow again: PX4 stays in OFFBOARD (it would drop to POSCTL within 1 s without them).
        px4 = [v.system_id for v in cfg.vehicles if v.autopilot is AutopilotKind.PX4]

        def offboard_for(sid: int, span_s: float) -> bool:
            hist = [h for h in listener.vehicles[sid].history if h[0] > restart_s]
            run = [h for h in hist if h[1] == "OFFBOARD"]
            return bool(run) and all(h[1] == "OFFBOARD" for h in hist if h[0] >= run[0][0]) \
                and run[-1][0] - run[0][0] >= span_s

        for sid in px4:
            wait_for(f"PX4 vehicle {sid} in OFFBOARD for 5 s", functools.partial(offboard_for, sid, 5.0),
                     took_back_s + 100.0, listener, procs, logs)

        # ---- 4. the mission goes on to its end (duration, on the service's clock), nobody stranded
        wait_for("the resumed mission to end", lambda: gcs.poll() is not None, None, listener, [sim], [sim_log])
        assert gcs.returncode == 0, gcs_log.read_text()[-3000:]
        ended_s = listener.vehicle_s()
        wait_for("every vehicle disarmed", lambda: all(not listener.vehicles[v.system_id].armed for v in cfg.vehicles),
                 ended_s + 50.0, listener, [sim], [sim_log])
    finally:
        for proc in (gcs, sim):
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)  # the spawn fixture waits for them (and kills a laggard)
        listener.close()

    events = read_events(events_path)
    after = events[len(before):]
    # One mission: started once, resumed once, ended once; the log was appended to.
    assert [e["event"] for e in events].count("mission_start") == 1
    resumed = [e for e in after if e["event"] == "resumed"]
    assert len(resumed) == 1 and resumed[0]["event_seq"] == journal.event_seq
    assert resumed[0]["unjournaled_events"] == len(before) - journal.event_seq
    assert resumed[0]["down_s"] >= DOWN_MISSION_S - 1.0
    recovered = {e["system_id"]: e["t_s"] for e in after if e["event"] == "recovered"}
    assert set(recovered) == {v.system_id for v in cfg.vehicles}
    back_in_cover = {sid: next(e["t_s"] for e in after if e["event"] == "phase" and e.get("system_id") == sid
                               and e["to"] == "cover") for sid in recovered}
    print(f"service up at t={resumed[0]['t_s']:.1f} s; recovered at {recovered}; COVER again at {back_in_cover}")
    end = events[-1]
    assert end["event"] == "mission_end" and end["reason"] == "duration"
    # Counters continue from the journal (launches 3 before the kill; nothing counted twice).
    for name, value in journal.planner["counters"].items():
        assert end[name] >= value
    assert end["dockings_succeeded"] > journal.planner["counters"]["dockings_succeeded"]
    cycles_before = {v["system_id"]: v["cycles_done"] for v in journal.planner["vehicles"]}
    docked_after = [e for e in after if e["event"] == "docking_succeeded"]
    assert docked_after and all(e["cycles_done"] > cycles_before[e["system_id"]] for e in docked_after)
    # Nobody stranded: every vehicle came home (swap/standby/done at base), no fault.
    assert not [e for e in after if e["event"] in ("fault", "command_failed")], after
    for v in cfg.vehicles:
        assert _phase_of(events, v.system_id) in ("swap", "standby", "done"), (v.system_id, _phase_of(events, v.system_id))
    assert end["invariants"]["total"] == 0
    # The vehicles flew under the restarted service (home at the end of the mission).
    for v in cfg.vehicles:
        assert max(h[3] for h in listener.vehicles[v.system_id].history if h[0] > restart_s) > 0.3
    assert math.isfinite(held_s)
