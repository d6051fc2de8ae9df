"""One retry policy, counted on the wire: the ground station against the bundled simulator, on the
virtual clock, with a no-ack fault (the vehicle executes the command but its COMMAND_ACK never
reaches the station). The command goes out exactly ``1 + link.command_retries`` times, the same
COMMAND_LONG with confirmation 0, 1, 2, ..., one ``command_timeout_s`` apart; then the mission
decides (a launch on the ground is aborted: faulted) and never sends it again."""

from __future__ import annotations

import dataclasses
import itertools
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.common.actions import GUIDED, HOLD, Arm, SetMode
from gcs.config.schema import MissionConfig, without_autopilot_failsafes
from gcs.lab.harness import VirtualMission
from gcs.mavlink.autopilots import AutopilotKind
from gcs.mavlink.profiles import profile_for
from gcs.station.ground_station import GroundStation

COMMAND_ACK = 77


def _ack_of(datagram: bytes, system_id: int, command_id: int) -> bool:
    """Whether a MAVLink 2 datagram is a COMMAND_ACK from ``system_id`` answering ``command_id``."""
    return (len(datagram) > 12 and datagram[0] == 0xFD and datagram[5] == system_id
            and int.from_bytes(datagram[7:10], "little") == COMMAND_ACK
            and int.from_bytes(datagram[10:12], "little") == command_id)


def _drop_acks(station: GroundStation, system_id: int, command_id: int) -> list[float]:
    """Make ``station`` deaf to one vehicle's acks of one command; returns when each was dropped."""
    handle, dropped = station.handle_bytes, []

    def deaf(data: bytes, source: Any, now_s: float, stream: bool = False) -> None:
        if _ack_of(data, system_id, command_id):
            dropped.append(now_s)
            return
        handle(data, source, now_s, stream)

    station.handle_bytes = deaf  # type: ignore[method-assign]
    return dropped


def _record_commands(station: GroundStation, system_id: int, command_id: int) -> list[tuple[float, Any]]:
    """Every COMMAND_LONG ``command_id`` the station sends to ``system_id``: (tick time, message)."""
    take, sent, parser = station.take_outbox, [], mavlink2.MAVLink(None)

    def recording() -> list[tuple[bytes, int | None]]:
        out = take()
        for data, _ in out:
            msg = parser.decode(bytearray(data))
            if msg.get_type() == "COMMAND_LONG" and msg.target_system == system_id and msg.command == command_id:
                sent.append((station._tick_s, msg))
        return out

    station.take_outbox = recording  # type: ignore[method-assign]
    return sent


FIRST_ACTION = {"mode": SetMode(1, GUIDED, 0), "arm": Arm(1, 0), "hold": SetMode(1, HOLD, 0)}
"""The first action of a launch program, by its first step (ArduCopter: mode; PX4: hold)."""


@pytest.mark.parametrize(("autopilot", "retries"), [(AutopilotKind.ARDUCOPTER, None), (AutopilotKind.PX4, 3),
                                                    (AutopilotKind.ARDUCOPTER, 1)])
def test_unacked_command_goes_out_exactly_one_plus_retries_times(
        demo_cfg: MissionConfig, autopilot: AutopilotKind, retries: int | None) -> None:
    """``retries`` None: the config's default."""
    vehicles = tuple(dataclasses.replace(v, autopilot=autopilot) if v.system_id == 1 else v for v in demo_cfg.vehicles)
    link = demo_cfg.link if retries is None else dataclasses.replace(demo_cfg.link, command_retries=retries)
    # without the autopilot failsafe setup: the launch (and so the first command) starts at t=0 on the
    # tick grid, where the spacing of the resends is exact in floating point
    cfg = without_autopilot_failsafes(dataclasses.replace(demo_cfg, vehicles=vehicles, link=link))
    retries = cfg.link.command_retries
    profile = profile_for(autopilot)
    command = profile.command_for(FIRST_ACTION[profile.launch_steps[0]], home_amsl_m=0.0)
    vm = VirtualMission(cfg)  # vehicle 1 launches first
    dropped = _drop_acks(vm.station, 1, command.command_id)
    sent = _record_commands(vm.station, 1, command.command_id)
    events: list[dict[str, Any]] = []
    vm.run(40.0, lambda station, now_s: events.extend(station.take_events()))

    first = [(t, m) for t, m in sent if m.param1 == command.params[0]]  # PX4's disarm that follows: p1 0
    assert len(first) == 1 + retries  # not (1 + retries) x (1 + mission retries)
    assert [m.confirmation for _, m in first] == list(range(1 + retries))
    assert {(m.param1, m.param2, m.param3) for _, m in first} == {command.params[:3]}  # the same command
    times = [t for t, _ in first]
    assert [round(b - a, 6) for a, b in itertools.pairwise(times)] == [cfg.link.command_timeout_s] * retries
    assert dropped  # the vehicle did answer: the fault kept its acks from the station
    failed = [e for e in events if e["event"] == "command_failed" and e.get("system_id") == 1]
    assert failed and f"after {1 + retries} attempts" in failed[0]["error"]
    assert failed[0]["t_s"] == pytest.approx(times[-1] + cfg.link.command_timeout_s)  # when it gave up
    faults = [e for e in events if e["event"] == "fault" and e.get("system_id") == 1 and e["phase"] == "launch"]
    assert len(faults) == 1
    assert vm.station.planner.vehicle(1).phase.value == "faulted"
    later = [e["action"] for e in events if e["event"] == "action" and e.get("system_id") == 1
             and e["t_s"] > faults[0]["t_s"]]
    assert later in ([], ["disarm"])  # only the faulted vehicle's best-effort disarm (PX4 armed)
