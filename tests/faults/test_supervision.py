"""Supervision of what each vehicle reports (issue 11), over real MAVLink bytes to the simulator on
the virtual clock: a stranger's disarm in the air, a second GCS's mode switch (released, or
re-asserted), a stalled position stream, a stream rate cut by another GCS, and an unknown landed
state at arming."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import pytest

from gcs.config.schema import MissionConfig
from gcs.lab.harness import VirtualMission
from gcs.mavlink.autopilots import MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MODES
from gcs.mission.types import Phase
from gcs.station.ground_station import GroundStation
from tests.faults.fault_helpers import demo_cfg, short_cfg
from vehicle_sim.mavframe import FrameEncoder, mavlink

STRANGER = FrameEncoder(200, 190)
"""Another GCS (system id 200)."""
MSG_SET_POSITION_TARGET_LOCAL_NED, MSG_GLOBAL_POSITION_INT, MSG_EXTENDED_SYS_STATE = 84, 33, 245
MSG_COMMAND_ACK = 77
ARDUCOPTER_LOITER = 5


def _command(target: int, command: int, *params: float) -> bytes:
    p = list(params) + [0.0] * (7 - len(params))
    return STRANGER.encode(mavlink.MAVLink_command_long_message, target, 1, command, 0, *p)


def _msg_id(frame: bytes) -> int:
    return int.from_bytes(frame[7:10], "little") if frame[:1] == b"\xfd" else frame[5]


class Run:
    """A virtual mission with an event log, per-vehicle setpoint counts, a downlink filter and a
    hook run after every tick."""

    def __init__(self, cfg: MissionConfig) -> None:
        self.vm = VirtualMission(cfg)
        self.station = self.vm.station
        self.events: list[dict[str, Any]] = []
        self.setpoints: dict[int, list[float]] = {}
        self.drop: Callable[[int, int, float], bool] = lambda sid, msg_id, t: False
        self.hook: Callable[[Run, float], bool] = lambda run, t: False
        self.phase_s: dict[tuple[int, str], float] = {}
        self.arrivals: dict[tuple[int, int], list[float]] = {}
        self.seen: dict[int, float] = {}
        """Per vehicle, when a HEARTBEAT watched by :func:`_heartbeat_time` first arrived."""
        st = self.station
        take, handle = st.take_outbox, st.handle_bytes

        def take_outbox() -> list[tuple[bytes, int | None]]:
            out = take()
            for data, sid in out:
                if sid is not None and _msg_id(data) == MSG_SET_POSITION_TARGET_LOCAL_NED:
                    self.setpoints.setdefault(sid, []).append(self.vm.now_s)
            return out

        def handle_bytes(data: bytes, source: Any, now_s: float, stream: bool = False) -> None:
            sid, mid = source[1], _msg_id(data)
            if self.drop(sid, mid, now_s):
                return
            self.arrivals.setdefault((sid, mid), []).append(now_s)
            handle(data, source, now_s, stream)

        st.take_outbox = take_outbox  # type: ignore[method-assign]
        st.handle_bytes = handle_bytes  # type: ignore[method-assign]

    def send(self, sid: int, datagram: bytes) -> None:
        self.vm.fleet.deliver(datagram, self.vm.now_s, sid)

    def phase(self, sid: int) -> Phase:
        return self.station.planner.vehicle(sid).phase

    def run(self, duration_s: float) -> None:
        def on_tick(station: GroundStation, now_s: float) -> bool:
            self.events.extend(station.take_events())
            for vm in station.planner.vehicles:
                self.phase_s.setdefault((vm.system_id, vm.phase.value), now_s)
            return self.hook(self, now_s)
        self.vm.run(duration_s, on_tick)
        self.events.extend(self.station.take_events())

    def kinds(self, kind: str, sid: int | None = None) -> list[dict[str, Any]]:
        return [e for e in self.events if e["event"] == kind and (sid is None or e.get("system_id") == sid)]

    def violations(self, exclude: set[int]) -> list[dict[str, Any]]:
        return [e for e in self.events if e["event"] == "invariant_violation" and e.get("system_id") not in exclude]


def _until_cover(*sids: int, extra_s: float = 5.0) -> Callable[[Run, float], bool]:
    """Stop once every vehicle of ``sids`` has been in COVER for ``extra_s``."""
    def hook(run: Run, now_s: float) -> bool:
        return all(now_s - run.phase_s.get((s, "cover"), now_s) >= extra_s
                   and (s, "cover") in run.phase_s for s in sids)
    return hook


def _heartbeat_time(run: Run, sid: int, test: Callable[[Any], bool]) -> Callable[[Run, float], bool]:
    """A hook recording (in ``run.seen``) when a HEARTBEAT passing ``test`` first arrived."""
    def hook(r: Run, now_s: float) -> bool:
        hb = r.station.fleet.records[sid].heartbeat
        if hb is not None and test(hb) and sid not in r.seen:
            r.seen[sid] = float(r.station.fleet.records[sid].heartbeat_rx_s or now_s)
        return False
    return hook


def test_disarmed_in_air_is_released_and_replaced() -> None:
    run = Run(short_cfg(demo_cfg(), duration_s=400.0))
    run.hook = _until_cover(1, 2)
    run.run(200.0)
    assert run.phase(1) is Phase.COVER
    run.send(1, _command(1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0))
    t_inject = run.vm.now_s
    watch = _heartbeat_time(run, 1, lambda hb: not hb.armed)
    run.hook = lambda r, t: bool(watch(r, t)) or t - t_inject > 20.0
    run.run(30.0)
    seen_s = run.seen[1]
    released_s = run.phase_s[(1, "released")]
    assert 0.0 <= released_s - seen_s <= 1.0
    assert run.station.planner.vehicle(1).release_reason in ("disarmed_in_air", "crashed")
    assert run.kinds("disarmed_in_air", 1) or run.kinds("crashed", 1)
    assert not run.station.planner.control_view().covering[0]
    launches = [e for e in run.kinds("launch", 3) if e["t_s"] >= released_s]
    assert launches and launches[0]["t_s"] - released_s <= 1.0  # the standby takes the slot
    assert run.station.planner.counters()["released"] == 1
    assert run.violations(exclude={1}) == []
    assert not [t for t in run.setpoints.get(1, []) if t > released_s + 0.2]


def _override_cfg(**mission: Any) -> MissionConfig:
    cfg = short_cfg(demo_cfg(), duration_s=600.0, field_count=3, **mission)
    return cfg


def _switch_modes(run: Run) -> None:
    run.send(1, _command(1, mavlink.MAV_CMD_DO_SET_MODE, float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                         float(ARDUCOPTER_LOITER)))
    main, sub = PX4_MODES["POSCTL"]
    run.send(3, _command(3, mavlink.MAV_CMD_DO_SET_MODE, float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                         float(main), float(sub)))


def test_second_gcs_mode_switch_releases_and_shutdown_does_not_wait() -> None:
    run = Run(_override_cfg())
    run.hook = _until_cover(1, 2, 3)
    run.run(200.0)
    assert [run.phase(s) for s in (1, 2, 3)] == [Phase.COVER] * 3
    _switch_modes(run)
    t_inject = run.vm.now_s
    w1 = _heartbeat_time(run, 1, lambda hb: hb.mode_name == "LOITER")
    w3 = _heartbeat_time(run, 3, lambda hb: hb.mode_name == "POSCTL")
    run.hook = lambda r, t: bool(w1(r, t)) or bool(w3(r, t)) or t - t_inject > 5.0
    run.run(10.0)
    for sid in (1, 3):
        released_s = run.phase_s[(sid, "released")]
        assert 0.0 <= released_s - run.seen[sid] <= 1.0
        assert run.station.planner.vehicle(sid).release_reason == "override"
        assert run.kinds("override", sid)
        assert not [t for t in run.setpoints.get(sid, []) if t > released_s + 0.2]
    assert run.phase(2) is Phase.COVER
    counts = {sid: len(run.setpoints.get(sid, [])) for sid in (1, 3)}
    run.station.request_shutdown(run.vm.now_s, "return")
    t_shutdown = run.vm.now_s
    run.hook = lambda r, t: False
    run.run(120.0)
    assert run.station.finished
    assert run.vm.now_s - t_shutdown < 60.0
    assert run.phase(1) is Phase.RELEASED and run.phase(3) is Phase.RELEASED
    assert {sid: len(run.setpoints.get(sid, [])) for sid in (1, 3)} == counts  # none after release
    end = run.kinds("mission_end")[-1]
    assert end["overrides"] == 2 and end["released"] == 2
    assert not run.vm.vehicles[1].landed  # still flown by the other GCS: nobody waited for it
    assert run.violations(exclude={1, 3}) == []


def test_override_reasserted_when_configured() -> None:
    run = Run(_override_cfg(on_override="reassert"))
    run.hook = _until_cover(1, 2, 3)
    run.run(200.0)
    _switch_modes(run)
    t_inject = run.vm.now_s
    run.hook = lambda r, t: t - t_inject > 8.0
    run.run(10.0)
    for sid, mode in ((1, "GUIDED"), (3, "OFFBOARD")):
        assert run.kinds("override_reasserted", sid)
        assert run.phase(sid) in (Phase.COVER, Phase.FAILSAFE, Phase.EXIT)
        assert run.station.fleet.records[sid].heartbeat.mode_name == mode  # type: ignore[union-attr]
    assert run.station.planner.counters()["released"] == 0


def test_stalled_position_stream_holds_and_leaves_partition() -> None:
    run = Run(short_cfg(demo_cfg(), duration_s=400.0))
    run.hook = _until_cover(1, 2)
    run.run(200.0)
    t0 = run.vm.now_s
    run.drop = lambda sid, mid, t: sid == 1 and mid == MSG_GLOBAL_POSITION_INT and t0 <= t < t0 + 3.0
    held: list[tuple[float, bool]] = []

    def hook(r: Run, now_s: float) -> bool:
        held.append((now_s, 1 in r.station.stale_position_ids))
        return now_s > t0 + 6.0
    run.hook = hook
    run.run(10.0)
    bound_s = run.station.position_stale_s
    stale = run.kinds("position_stale", 1)
    assert len(stale) == 1 and t0 + bound_s <= stale[0]["t_s"] <= t0 + bound_s + 0.25
    fresh = run.kinds("position_fresh", 1)
    assert len(fresh) == 1 and t0 + 3.0 <= fresh[0]["t_s"] <= t0 + 3.3
    assert [t for t, h in held if h and not (t0 < t < t0 + 3.3)] == []
    assert run.phase(1) is Phase.COVER  # held, not released
    assert run.station.supervision_counters()["stale_position_holds"] == 1
    assert run.violations(exclude=set()) == []


def test_stream_rate_cut_by_another_gcs_is_restored() -> None:
    run = Run(short_cfg(demo_cfg(), duration_s=400.0))
    run.run(30.0)
    t0 = run.vm.now_s
    run.send(1, STRANGER.encode(mavlink.MAVLink_request_data_stream_message, 1, 1, 6, 2, 1))
    run.run(12.0)
    times = run.arrivals[(1, MSG_GLOBAL_POSITION_INT)]
    cut = [t for t in times if t0 + 1.0 <= t < t0 + 2.0]
    assert len(cut) <= 3  # the stranger's 2 Hz did take effect
    restored = [t for t in times if t0 + 5.0 <= t < t0 + 6.0]
    assert len(restored) >= 9
    low = run.kinds("stream_rate_low", 1)
    assert low and low[0]["msg_id"] == MSG_GLOBAL_POSITION_INT and low[0]["t_s"] <= t0 + 5.0
    assert run.station.supervision_counters()["stream_rerequests"] >= 1


def test_arming_before_any_landed_state_still_takes_off() -> None:
    """No EXTENDED_SYS_STATE arrives for the first 40 s, both launches included (ArduCopter SITL
    armed before its first one): the landed state is unknown, never guessed from the armed flag,
    so the takeoff is not skipped; the vehicles fly and the mission completes."""
    cfg = short_cfg(demo_cfg(), duration_s=120.0)
    run = Run(dataclasses.replace(cfg))
    def drop(sid: int, mid: int, t: float) -> bool:
        if mid == MSG_EXTENDED_SYS_STATE and t < 40.0:
            return True
        # the arm's COMMAND_ACK comes only after a HEARTBEAT showed the vehicle armed (SITL's order)
        pending = run.station.planner.vehicle(sid).pending
        hb = run.station.fleet.records[sid].heartbeat
        return mid == MSG_COMMAND_ACK and pending is not None and pending.kind == "arm" \
            and (hb is None or not hb.armed)
    run.drop = drop
    run.run(400.0)
    assert run.station.finished
    assert (1, "cover") in run.phase_s and (2, "cover") in run.phase_s
    assert not run.kinds("fault")
    assert not [p for (_, p) in run.phase_s if p in ("faulted", "released")]


if __name__ == "__main__":  # pragma: no cover
    pytest.main([__file__, "-q"])


def test_a_stalled_station_gets_px4s_setpoint_loss_fallback_back_instead_of_releasing() -> None:
    # The station stops ticking for 1.5 s (a busy machine: measured on real PX4 at 3x): PX4 falls
    # back to POSCTL after COM_OF_LOSS_T 1 s, ArduCopter keeps GUIDED (GUID_TIMEOUT 3 s). The
    # fallback is the autopilot's answer to the station's own gap: the mode is asked again, nobody
    # is released, and PX4 flies OFFBOARD on.
    run = Run(_override_cfg())
    run.hook = _until_cover(1, 2, 3)
    run.run(200.0)
    assert [run.phase(s) for s in (1, 2, 3)] == [Phase.COVER] * 3
    st, tick = run.station, run.station.tick
    stall_from = run.vm.now_s + 0.05
    st.tick = lambda now_s: None if stall_from <= now_s < stall_from + 1.5 else tick(now_s)  # type: ignore[method-assign]
    fell_back = _heartbeat_time(run, 3, lambda hb: hb.mode_name == "POSCTL")
    run.hook = fell_back
    run.run(8.0)
    assert run.seen[3] >= stall_from + 1.0  # PX4's fallback showed
    gaps = [e for e in run.kinds("invariant_violation") if e["invariant"] == "setpoint_gap"]
    assert {e["system_id"] for e in gaps} == {3}  # the station knows it stalled past PX4's 1 s
    asked = run.kinds("mode_rerequested", 3)
    assert [(e["cause"], e["mode"], e["phase"]) for e in asked][:1] == [("setpoint_gap", "POSCTL", "cover")]
    assert len(asked) <= 5 and not run.kinds("mode_rerequested", 1) and not run.kinds("mode_rerequested", 2)
    assert [run.phase(s) for s in (1, 2, 3)] == [Phase.COVER] * 3
    assert not run.kinds("override") and run.station.planner.counters()["released"] == 0
    assert run.station.fleet.records[3].heartbeat.mode_name == "OFFBOARD"
    assert run.vm.vehicles[3].mode_name == "OFFBOARD"
