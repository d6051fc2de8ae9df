"""A takeoff whose acks are lost until the vehicle has left the ground, on the virtual clock against
the bundled ArduCopter: the tracker resends it, the autopilot accepts the copies while it spools up
on the ground (land_complete still set, as ArduCopter 4.5 does for the 3.3 s before lift-off) and,
climbing, refuses the next copy (ArduCopter answers a takeoff in the air with FAILED). With the
landed state stale (EXTENDED_SYS_STATE lost, as at 30 % loss), the station once took the refusal
for a failed launch on the ground: FAULTED, a disarm the flying vehicle refused, and the vehicle
left hovering until its pack ran out (benchmarks/soak.py, seed 1, vehicle 3). The launch must go on: the climb wait decides."""

from __future__ import annotations

from typing import Any

from gcs.config.schema import MissionConfig
from gcs.lab.harness import VirtualMission
from gcs.mavlink.autopilots import AutopilotKind
from gcs.station.ground_station import GroundStation

COMMAND_ACK, EXTENDED_SYS_STATE, MAV_CMD_NAV_TAKEOFF = 77, 245, 22
STALE_LANDED_S = 20.0
"""How long after the takeoff is first sent the vehicle's landed state is kept from the station."""
LOST_ACKS_S = 3.5
"""How long after the takeoff is first sent its acks are lost: past the spool-up (3.3 s), so the
first ack the station hears is the refusal of a copy that reached the vehicle in the air."""


def _msg_id(datagram: bytes) -> int | None:
    return int.from_bytes(datagram[7:10], "little") if len(datagram) > 12 and datagram[0] == 0xFD else None


def _lose_first_takeoff_ack(station: GroundStation, system_id: int) -> dict[str, Any]:
    """The station misses ``system_id``'s takeoff acks for ``LOST_ACKS_S`` and its EXTENDED_SYS_STATE
    for ``STALE_LANDED_S`` after the takeoff was first sent (its last landed state: ON_GROUND)."""
    handle, take = station.handle_bytes, station.take_outbox
    state: dict[str, Any] = {"takeoff_s": None, "acks_dropped": 0, "states_dropped": 0}

    def sending() -> list[tuple[bytes, int | None]]:
        out = take()
        for data, sid in out:
            if (state["takeoff_s"] is None and sid == system_id and _msg_id(data) == 76
                    and int.from_bytes(data[38:40], "little") == MAV_CMD_NAV_TAKEOFF):
                state["takeoff_s"] = station._tick_s
        return out

    def lossy(data: bytes, source: Any, now_s: float, stream: bool = False) -> bool:
        sent_s, msg_id = state["takeoff_s"], _msg_id(data)
        if sent_s is not None and data[5] == system_id:
            if (msg_id == COMMAND_ACK and now_s < sent_s + LOST_ACKS_S
                    and int.from_bytes(data[10:12], "little") == MAV_CMD_NAV_TAKEOFF):
                state["acks_dropped"] += 1
                return True
            if msg_id == EXTENDED_SYS_STATE and now_s < sent_s + STALE_LANDED_S:
                state["states_dropped"] += 1
                return True
        return handle(data, source, now_s, stream)

    station.handle_bytes = lossy  # type: ignore[method-assign]
    station.take_outbox = sending  # type: ignore[method-assign]
    return state


def test_refused_copy_of_an_accepted_takeoff_does_not_abandon_the_vehicle(demo_cfg: MissionConfig) -> None:
    assert demo_cfg.vehicles[0].autopilot is AutopilotKind.ARDUCOPTER
    vm = VirtualMission(demo_cfg)  # vehicle 1 launches first
    state = _lose_first_takeoff_ack(vm.station, 1)
    events: list[dict[str, Any]] = []
    vm.run(90.0, lambda station, now_s: events.extend(station.take_events()))

    assert state["takeoff_s"] is not None and state["acks_dropped"] >= 3 and state["states_dropped"] > 0
    mine = [e for e in events if e.get("system_id") == 1]
    refused = [e for e in mine if e["event"] == "command_failed" and e["command"] == "MAV_CMD_NAV_TAKEOFF"]
    assert len(refused) == 1  # the fault did what it is for: the resent copy was refused
    assert [e["event"] for e in mine if e["event"] in ("fault", "takeoff_unconfirmed")] == ["takeoff_unconfirmed"]
    phases = [e["to"] for e in mine if e["event"] == "phase"]
    assert "faulted" not in phases and "transit_in" in phases  # the launch went on
    sim = vm.vehicles[1]
    assert sim.armed and not sim.landed and vm.station.planner.vehicle(1).phase.value in ("transit_in", "cover")
