"""Hostile traffic against the service and the bundled fleet over real UDP on 127.0.0.1, in virtual
time (issue 12): a flood of strangers' HEARTBEATs loses no real link and rebinds no slot, a first
speaker does not win a slot, a pinned address is the only one a slot listens to, and a resumed
station keeps its journaled addresses."""

from __future__ import annotations

import asyncio
import dataclasses
import socket
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from test_signing_udp import signed_cfg
from virtual_time import loop_clocks, run_in_virtual_time

from gcs.common.errors import ConfigError
from gcs.config.loader import load_config, parse_config
from gcs.config.schema import MissionConfig
from gcs.edge.journal import MissionJournal, load_journal, resume_station
from gcs.edge.outputs import RunOutputs, read_jsonl
from gcs.edge.service import run_service
from gcs.lab.flood import Flooder, stranger_heartbeats
from gcs.lab.harness import sim_config, sim_setups
from gcs.mission.types import Phase
from gcs.station.ground_station import GroundStation
from vehicle_sim.fleet import VehicleSetup
from vehicle_sim.runner import SimFleet

CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"
FLOOD_RATE_PER_S = 50_000 / 1.4  # the issue's: 50 000 HEARTBEATs in 1.4 s
FLOOD_S = 1.4


def _cfg() -> MissionConfig:
    return sim_config(load_config(CONFIG_DIR / "demo-3.yaml"), 0)


async def _serve(cfg: MissionConfig, out: Path, setups: list[VehicleSetup],
                 hostile: Callable[[int], Any], duration_s: float) -> tuple[GroundStation, SimFleet]:
    """The service and the fleet for ``duration_s`` mission s; ``hostile(port)`` runs beside them."""
    clock, fleet_clock = loop_clocks()
    fleets: list[SimFleet] = []
    tasks: list[asyncio.Task[Any]] = []

    async def start(port: int) -> None:
        fleet = SimFleet(setups, gcs=("127.0.0.1", port), clock=fleet_clock, seed=cfg.sim.seed)
        fleets.append(fleet)
        await fleet.start()

    def on_endpoints(endpoints: list[Any]) -> None:
        port = endpoints[0].local_address[1]
        tasks.append(asyncio.get_running_loop().create_task(hostile(port)))
        tasks.append(asyncio.get_running_loop().create_task(start(port)))

    try:
        with RunOutputs(out) as outputs:
            station = GroundStation(cfg, tlog=outputs.tlog)
            await run_service(station, clock, duration_s=duration_s, outputs=outputs, shutdown_grace_s=1.0,
                              install_signal_handlers=False, on_endpoints=on_endpoints)
        for task in tasks:
            await task
    finally:
        for fleet in fleets:
            await fleet.stop()
    return station, fleets[0]


@pytest.mark.parametrize("signing", [False, True], ids=["unsigned", "signing-station"])
def test_a_flood_of_strangers_loses_no_real_link_and_rebinds_no_slot(tmp_path: Path, signing: bool) -> None:
    cfg = signed_cfg(tmp_path) if signing else _cfg()
    flooders: list[Flooder] = []

    async def flood(port: int) -> None:
        await asyncio.sleep(40.0)  # vehicles 1 and 2 are covering
        flooder = Flooder(("127.0.0.1", port), stranger_heartbeats(1000))
        flooders.append(flooder)
        try:
            await flooder.run(FLOOD_RATE_PER_S, FLOOD_S)
        finally:
            flooder.close()

    station, _ = run_in_virtual_time(_serve(cfg, tmp_path, sim_setups(cfg), flood, duration_s=60.0))
    events = read_jsonl(tmp_path / "events.jsonl")
    kinds = Counter(e["event"] for e in events)
    assert flooders[0].sent >= 49_000
    assert kinds["link_lost"] == 0 and kinds["position_stale"] == 0, kinds
    assert station.fleet.counters["source_rebound"] == 0
    phases = [(e["system_id"], e["to"]) for e in events if e["event"] == "phase"]
    assert not [p for p in phases if p[1] == Phase.LOST.value] and {(1, "cover"), (2, "cover")} <= set(phases)
    # Bounded events: at most one roaming rejection a second per vehicle, no per-frame record.
    assert kinds["link_roaming_rejected"] <= 3 * (FLOOD_S + 2)
    assert kinds["signing_rejected"] <= 3 * FLOOD_RATE_PER_S * FLOOD_S / 255 * 1.5  # only the fleet's ids pass
    gate = station.gate.counters
    assert gate["stranger_unknown_system"] > 0.95 * flooders[0].sent  # dropped on the header
    assert gate["stranger_admitted"] < 0.03 * flooders[0].sent
    # The gate's drops: one stranger_dropped event a second at most; the counters (mission_end's and
    # the metrics' 'rejected') hold them all.
    dropped = [e for e in events if e["event"] == "stranger_dropped"]
    assert dropped and all(b["t_s"] - a["t_s"] >= 1.0 for a, b in zip(dropped, dropped[1:]))
    assert len(dropped) + sum(e["suppressed"] for e in dropped) <= station.gate.dropped
    rejected = station.rejection_counters()
    assert rejected["unknown_source"] >= gate["stranger_unknown_system"]
    assert rejected["flood"] == gate["stranger_over_budget"]


def _heartbeat(system_id: int) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=1)
    return bytes(mav.heartbeat_encode(2, 3, 0x81, 4, 4, 3).pack(mav))


def _positions(system_id: int, n: int) -> list[bytes]:
    mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=1)
    return [bytes(mav.global_position_int_encode(i, 473977000, 85456000, 0, 0, 0, 0, 0, 0).pack(mav))
            for i in range(n)]


def _spoofer() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setblocking(False)
    sock.bind(("127.0.0.1", 0))
    return sock


def test_a_first_speaker_for_system_id_1_does_not_win_the_slot(tmp_path: Path) -> None:
    cfg = _cfg()
    spoofers: list[tuple[str, int]] = []

    async def speak_first(port: int) -> None:
        """HEARTBEATs for system id 1 from a stranger, before and while the real vehicle speaks."""
        sock = _spoofer()
        spoofers.append(sock.getsockname()[:2])
        try:
            for _ in range(20):
                sock.sendto(_heartbeat(1), ("127.0.0.1", port))
                await asyncio.sleep(0.5)
        finally:
            sock.close()

    station, fleet = run_in_virtual_time(_serve(cfg, tmp_path, sim_setups(cfg), speak_first, duration_s=20.0))
    source = station.route(1)
    assert source is not None and source[1] != spoofers[0]  # type: ignore[index]
    assert station.fleet.counters["source_rebound"] == 0
    assert station.fleet.binder.counters["candidates"] >= 4  # the spoofer and the three vehicles
    assert fleet.vehicles[1].armed or not fleet.vehicles[1].landed  # vehicle 1 was launched


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def test_a_pinned_address_is_the_only_one_its_slot_listens_to(tmp_path: Path) -> None:
    port = _free_port()
    base = _cfg()
    vehicles = (dataclasses.replace(base.vehicles[0], address=("127.0.0.1", port)),) + base.vehicles[1:]
    cfg = dataclasses.replace(base, vehicles=vehicles)
    setups = [dataclasses.replace(s, port=port) if s.system_id == 1 else s for s in sim_setups(cfg)]

    async def impostor(gcs_port: int) -> None:
        """A consistent stream for system id 1 (heartbeats and positions) from another address."""
        sock = _spoofer()
        try:
            for _ in range(20):
                for datagram in [_heartbeat(1)] + _positions(1, 5):
                    sock.sendto(datagram, ("127.0.0.1", gcs_port))
                await asyncio.sleep(0.5)
        finally:
            sock.close()

    station, _ = run_in_virtual_time(_serve(cfg, tmp_path, setups, impostor, duration_s=15.0))
    assert station.route(1) == (0, ("127.0.0.1", port))
    assert station.fleet.counters["roaming_rejected_messages"] >= 100
    connected = {e["system_id"]: e["t_s"] for e in read_jsonl(tmp_path / "events.jsonl")
                 if e["event"] == "link_connected"}
    assert connected[1] < 0.5 < min(connected[2], connected[3])  # pinned: its first heartbeat binds


def test_resume_keeps_the_journaled_addresses(tmp_path: Path) -> None:
    cfg = _cfg()
    station = GroundStation(cfg)
    home, stranger = (0, ("127.0.0.1", 5001)), (0, ("127.0.0.1", 6001))
    station.handle_bytes(_heartbeat(1), home, 0.0)
    for i, datagram in enumerate(_positions(1, 5)):
        station.handle_bytes(datagram, home, 0.1 * (i + 1))
    station.handle_bytes(_heartbeat(1), home, 1.0)
    assert station.route(1) == home
    MissionJournal(tmp_path / "journal.json").write(station, 1.0, 0.0, 1)

    resumed = GroundStation(cfg)
    resume_station(resumed, load_journal(tmp_path / "journal.json", cfg), 50.0)
    assert resumed.route(1) == home and resumed.route(2) is None
    resumed.handle_bytes(_heartbeat(1), stranger, 50.1)  # a stranger speaks first after the restart
    assert resumed.route(1) == home and resumed.fleet.records[1].heartbeat is None
    resumed.handle_bytes(_heartbeat(1), home, 50.2)  # the vehicle, from its address: taken at once
    assert resumed.fleet.records[1].heartbeat is not None and resumed.fleet.records[1].heartbeat_rx_s == 50.2


def _doc(**vehicle: Any) -> dict[str, Any]:
    import yaml

    doc = yaml.safe_load((CONFIG_DIR / "demo-3.yaml").read_text())
    doc["vehicles"][0].update(vehicle)
    return doc  # type: ignore[no-any-return]


def test_the_address_is_parsed_and_validated() -> None:
    assert parse_config(_doc(), CONFIG_DIR).vehicles[0].address is None
    assert parse_config(_doc(address="127.0.0.1:14555"), CONFIG_DIR).vehicles[0].address == ("127.0.0.1", 14555)
    for bad in ("localhost:14555", "127.0.0.1", "127.0.0.1:0", "127.0.0.1:70000", "1.2.3:5", 14555, ["a"]):
        with pytest.raises(ConfigError, match=r"^vehicles\[0\]\.address: expected an address 'IPV4:PORT'"):
            parse_config(_doc(address=bad), CONFIG_DIR)
    with pytest.raises(ConfigError, match=r"^vehicles\[0\]\.address: pins a source on a udpin connection"):
        parse_config(_doc(address="127.0.0.1:14555", connection="udpout:127.0.0.1:14551"), CONFIG_DIR)
