"""The service and the bundled fleet over real UDP on 127.0.0.1, both personalities, in virtual time
(``virtual_time``: both sides on the event loop's clock, which jumps whenever the loop is idle, so
the mission flies as fast as the CPU allows and its course does not depend on the machine's load)."""

from __future__ import annotations

import asyncio
import dataclasses
from pathlib import Path
from typing import Any

from e2e_helpers import first, phases_of
from pymavlink import mavutil
from virtual_time import loop_clocks, run_in_virtual_time

from gcs.config.schema import MissionConfig, SimVehicleConfig
from gcs.edge.outputs import RunOutputs, read_jsonl
from gcs.edge.service import run_service
from gcs.lab.harness import sim_config, sim_setups
from gcs.mission.types import Phase
from gcs.station.ground_station import GroundStation
from vehicle_sim.runner import SimFleet


async def _fly(cfg: MissionConfig, out: Path, timeout_s: float) -> tuple[GroundStation, SimFleet]:
    clock, fleet_clock = loop_clocks()
    station_box: list[GroundStation] = []
    fleets: list[SimFleet] = []
    stop = asyncio.Event()

    async def start_fleet(port: int) -> None:
        fleet = SimFleet(sim_setups(cfg), gcs=("127.0.0.1", port), clock=fleet_clock, seed=cfg.sim.seed)
        fleets.append(fleet)
        await fleet.start()

    tasks: list[asyncio.Task[None]] = []

    def on_endpoints(endpoints: list[Any]) -> None:
        tasks.append(asyncio.get_running_loop().create_task(start_fleet(endpoints[0].local_address[1])))

    def watch(now_s: float) -> None:
        plan = station_box[0].planner
        v1 = plan.vehicle(1)
        if v1.cycles_done >= 1 and v1.phase in (Phase.TRANSIT_IN, Phase.COVER):
            stop.set()  # vehicle 1 docked, swapped and is back in the field: land everyone

    with RunOutputs(out) as outputs:
        station = GroundStation(cfg, tlog=outputs.tlog)
        station_box.append(station)
        await asyncio.wait_for(run_service(station, clock, outputs=outputs, stop=stop, status=watch,
                                           status_period_s=0.5, install_signal_handlers=False,
                                           on_endpoints=on_endpoints), timeout_s)
    for task in tasks:
        await task  # re-raises if the fleet failed to start
    for fleet in fleets:
        await fleet.stop()
    return station, fleets[0]


def test_full_cycle_over_udp_both_personalities(demo_cfg: MissionConfig, tmp_path: Path) -> None:
    # Short packs so that a whole cycle and a redeploy fit in ~150 s of mission time.
    sim = dataclasses.replace(demo_cfg.sim, vehicles={1: SimVehicleConfig(0.12), 2: SimVehicleConfig(0.14),
                                                      3: SimVehicleConfig(0.3)})
    # v_s 11.3 V: packs this small drain the hover model ~8x faster; returning at 11.0 V would leave
    # too little for t_E + t_B + landing and the ground (gcs.battery_health) would call the fail-safe.
    cfg = dataclasses.replace(demo_cfg, sim=sim, mission=dataclasses.replace(demo_cfg.mission, duration_s=None, cycles=3),
                              control=dataclasses.replace(demo_cfg.control, v_s_v=11.3))
    cfg = sim_config(cfg, 0)
    station, fleet = run_in_virtual_time(_fly(cfg, tmp_path, timeout_s=400.0))
    events = read_jsonl(tmp_path / "events.jsonl")

    seq = [p for _, p in phases_of(events, 1)]
    it = iter(seq)
    assert all(p in it for p in ["cover", "exit", "land", "swap", "standby", "launch", "transit_in"]), seq
    assert first(events, "docking_succeeded", 1) is not None
    assert fleet.vehicles[1].counters.swaps >= 1
    # The PX4 vehicle flew in OFFBOARD (accepted only once setpoints streamed), the others in GUIDED.
    assert any(p == "cover" for _, p in phases_of(events, 3))
    assert not [e for e in events if e["event"] in ("command_failed", "link_lost")]
    # Shutdown on stop: nobody is left in the air.
    assert station.finished
    assert all(not v.armed for v in fleet.vehicles.values())
    assert station.planner.counters()["failsafe_activations"] == 0

    metrics = read_jsonl(tmp_path / "metrics.jsonl")
    assert max(m["coverage"] for m in metrics) > 0.35

    # The .tlog reads back with pymavlink and holds the telemetry the station used.
    log = mavutil.mavlink_connection(str(tmp_path / "telemetry.tlog"), dialect="ardupilotmega")
    seen: dict[str, int] = {}
    while (msg := log.recv_match()) is not None:
        seen[msg.get_type()] = seen.get(msg.get_type(), 0) + 1
    log.close()
    for kind in ("HEARTBEAT", "GLOBAL_POSITION_INT", "BATTERY_STATUS", "COMMAND_ACK", "EXTENDED_SYS_STATE"):
        assert seen.get(kind, 0) > 0, (kind, seen)
    assert seen["GLOBAL_POSITION_INT"] > 1000
