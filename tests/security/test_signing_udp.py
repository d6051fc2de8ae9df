"""Signing over real UDP on 127.0.0.1 (port 0): the simulator (``SimFleet``) and the service
(``run_service``) each reject unsigned, wrongly signed and replayed frames, count them, and log
them (in virtual time, ``virtual_time``: deadlines are mission seconds); with both sides holding
the key a mission flies from launch to cover (on the real clock at a speedup: signing timestamps
follow the wall clock's date and pace)."""

from __future__ import annotations

import asyncio
import dataclasses
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from virtual_time import loop_clocks, run_in_virtual_time

from gcs.config.files import read_signing_key
from gcs.config.loader import load_config
from gcs.config.schema import MissionConfig, SigningConfig
from gcs.edge.clock import ScaledClock
from gcs.edge.outputs import RunOutputs, read_jsonl
from gcs.edge.service import ServiceResult, run_service
from gcs.lab.harness import sim_config, sim_setups
from gcs.mavlink.signing import (
    SigningKey,
    sign_frame,
    signature_fields,
    timestamp_from_unix_s,
    verify_frame,
)
from gcs.mission.types import Phase
from gcs.station.ground_station import GroundStation
from vehicle_sim.__main__ import status_line
from vehicle_sim.fleet import VehicleSetup
from vehicle_sim.params import SigningParams, VehicleParams
from vehicle_sim.runner import SimFleet

CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"
KEY = SigningKey.from_passphrase("the fleet's passphrase")
OTHER = SigningKey.from_passphrase("an attacker's guess")
MAV_CMD_COMPONENT_ARM_DISARM = 400
GUIDED, LOITER = 4, 5
SPEEDUP = 2.0  # of the real-time flight (~0.08 CPU s per mission s: 2x keeps up on a loaded machine)
VEHICLE_DEADLINE_S = 300.0
"""Vehicle seconds the real-time flight may take to reach cover (about 40 when the CPU keeps up)."""


async def wait_for(condition: Callable[[], bool], timeout_s: float = 10.0) -> None:
    """Poll ``condition`` every 0.01 s of loop time until it holds, for at most ``timeout_s``."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not condition():
        if loop.time() > deadline:
            raise AssertionError("condition not met in time")
        await asyncio.sleep(0.01)


class RawGcs(asyncio.DatagramProtocol):
    """A bare UDP peer: keeps every datagram it receives, sends whatever bytes it is given."""

    def __init__(self) -> None:
        self.received: list[bytes] = []
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.received.append(data)

    @property
    def address(self) -> tuple[str, int]:
        assert self.transport is not None
        return self.transport.get_extra_info("sockname")[:2]  # type: ignore[no-any-return]


def encoder() -> mavlink2.MAVLink:
    return mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)


def commands(mav: mavlink2.MAVLink, mode: int = GUIDED) -> list[bytes]:
    """Arm, a mode change and a velocity setpoint for vehicle 1, unsigned."""
    return [bytes(m.pack(mav)) for m in (
        mav.command_long_encode(1, 1, MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
        mav.set_mode_encode(1, 1, mode),
        mav.set_position_target_local_ned_encode(0, 1, 1, 1, 0x0DC7, 0, 0, 0, 1.0, 0.0, -0.5, 0, 0, 0, 0, 0),
    )]


def signed(frame: bytes, key: SigningKey, offset: int = 0, unix_s: float | None = None) -> bytes:
    """``frame`` signed at ``unix_s`` (default: now) plus ``offset`` timestamp units."""
    return sign_frame(frame, key, 0, timestamp_from_unix_s(time.time() if unix_s is None else unix_s) + offset)


def test_simulator_requiring_signing_rejects_unsigned_forged_and_replayed_commands() -> None:
    async def main() -> None:
        loop = asyncio.get_running_loop()
        _, gcs = await loop.create_datagram_endpoint(RawGcs, local_addr=("127.0.0.1", 0))
        params = VehicleParams(system_id=1, signing=SigningParams(key=KEY.secret, require=True))
        fleet = SimFleet([VehicleSetup(params)], gcs=gcs.address, clock=loop_clocks()[1])
        await fleet.start()
        try:
            vehicle = fleet.vehicles[1]
            target = fleet.addresses[1]
            assert gcs.transport is not None
            send = lambda data: gcs.transport.sendto(data, target)  # type: ignore[union-attr]  # noqa: E731
            await wait_for(lambda: len(gcs.received) > 0)
            # The vehicle signs its telemetry with the fleet key.
            assert all(verify_frame(d, KEY) == (True, "ok") for d in gcs.received)

            mav = encoder()
            for frame in commands(mav):
                send(frame)
            await wait_for(lambda: vehicle.signer.counters["unsigned"] >= 3)  # type: ignore[union-attr]
            for frame in commands(mav):
                send(signed(frame, OTHER))
            await wait_for(lambda: vehicle.signer.counters["bad_signature"] >= 3)  # type: ignore[union-attr]
            await asyncio.sleep(0)
            assert not vehicle.armed and vehicle.mode_name != "GUIDED"
            assert vehicle.counters.signing_rejected == 6
            assert [e.text for e in vehicle.events if e.kind == "signing_rejected"] == ["unsigned"] * 3 + ["bad_signature"] * 3

            # Genuine signed commands work (the rejections above were the signing's doing) ...
            guided = signed(commands(mav, GUIDED)[1], KEY)
            send(guided)
            await wait_for(lambda: vehicle.mode_name == "GUIDED")
            send(signed(commands(mav, LOITER)[1], KEY, offset=10))
            await wait_for(lambda: vehicle.mode_name == "LOITER")
            # ... and a captured one replayed is not: the vehicle stays in LOITER.
            send(guided)
            await wait_for(lambda: vehicle.signer.counters["replay"] >= 1)  # type: ignore[union-attr]
            assert vehicle.mode_name == "LOITER" and not vehicle.armed
            assert vehicle.counters.signing_rejected == 7
            assert "sig-rejected 7" in status_line(fleet)
        finally:
            await fleet.stop()
            gcs.transport.close()  # type: ignore[union-attr]

    run_in_virtual_time(main())


def write_key(path: Path, text: str) -> Path:
    path.write_text(text + "\n")
    os.chmod(path, 0o600)
    return path


def signed_cfg(tmp_path: Path, require: bool = True) -> MissionConfig:
    cfg = load_config(CONFIG_DIR / "demo-3.yaml")
    key_file = write_key(tmp_path / "mission.key", "the fleet's passphrase")
    signing = SigningConfig(key_file=key_file, key=read_signing_key(key_file), require=require)
    assert signing.key == KEY
    return sim_config(dataclasses.replace(cfg, link=dataclasses.replace(cfg.link, signing=signing)), 0)


async def serve(cfg: MissionConfig, out: Path, on_port: Callable[[int], Any], done: Callable[[GroundStation], bool],
                clock: ScaledClock, duration_s: float = 60.0) -> tuple[GroundStation, ServiceResult]:
    """run_service on ``clock`` until ``done(station)`` (result reason "stopped"), for at most
    ``duration_s`` mission seconds; ``on_port(port)`` starts the vehicles' side."""
    stop = asyncio.Event()
    tasks: list[asyncio.Task[Any]] = []
    with RunOutputs(out) as outputs:
        station = GroundStation(cfg, tlog=outputs.tlog)

        def on_endpoints(endpoints: list[Any]) -> None:
            tasks.append(asyncio.get_running_loop().create_task(on_port(endpoints[0].local_address[1])))

        def watch(now_s: float) -> None:
            if done(station):
                stop.set()

        result = await run_service(station, clock, duration_s=duration_s, outputs=outputs, stop=stop, status=watch,
                          status_period_s=0.2, shutdown_grace_s=5.0, install_signal_handlers=False,
                          on_endpoints=on_endpoints)
    for task in tasks:
        await task
    return station, result


@pytest.mark.parametrize("fleet_key", [None, OTHER], ids=["unsigned-fleet", "wrong-key-fleet"])
def test_service_requiring_signing_ignores_unsigned_or_wrongly_signed_telemetry(
        tmp_path: Path, fleet_key: SigningKey | None) -> None:
    cfg = signed_cfg(tmp_path)
    signing = None if fleet_key is None else SigningParams(key=fleet_key.secret, require=True)
    setups = [dataclasses.replace(s, params=dataclasses.replace(s.params, signing=signing)) for s in sim_setups(cfg)]
    fleets: list[SimFleet] = []

    async def main() -> tuple[GroundStation, ServiceResult]:
        clock, fleet_clock = loop_clocks()

        async def start_fleet(port: int) -> None:
            fleet = SimFleet(setups, gcs=("127.0.0.1", port), clock=fleet_clock, seed=cfg.sim.seed)
            fleets.append(fleet)
            await fleet.start()

        try:
            return await serve(cfg, tmp_path, start_fleet, lambda st: st.counters["signing_rejected"] >= 60, clock)
        finally:
            for fleet in fleets:
                await fleet.stop()

    station, result = run_in_virtual_time(main())
    assert result.reason == "stopped", result
    reason = "unsigned" if fleet_key is None else "bad_signature"
    rejected = station.counters[f"signing_{reason}"]
    assert rejected >= 60 and station.counters["signing_rejected"] == rejected
    # Nothing was taken in: no vehicle is connected, none has launched.
    assert all(r.heartbeat is None and r.source is None for r in station.fleet.records.values())
    assert all(vm.phase is Phase.STANDBY for vm in station.planner.vehicles)
    vehicles = fleets[0].vehicles
    assert all(not v.armed and v.landed for v in vehicles.values())
    # The events log records the rejections at most once a second, each with a running count per
    # reason and how many were left out before it; the counters hold them all.
    events = [e for e in read_jsonl(tmp_path / "events.jsonl") if e["event"] == "signing_rejected"]
    assert_rate_limited(events, rejected)
    assert {e["reason"] for e in events} == {reason} and {e["system_id"] for e in events} <= {1, 2, 3}
    if fleet_key is not None:  # the station answers no source all of whose frames it refused
        assert all(v.signer is not None and v.signer.counters["bad_signature"] == 0 for v in vehicles.values())


def assert_rate_limited(events: list[dict[str, Any]], rejected: int) -> None:
    """At most one rejection event a second; the events and the ones they say were left out
    account for every rejection but those after the last event."""
    assert events and all(b["t_s"] - a["t_s"] >= 1.0 for a, b in zip(events, events[1:]))
    assert events[0]["suppressed"] == 0
    logged = len(events) + sum(e["suppressed"] for e in events)
    assert logged <= rejected and events[-1]["count"] <= rejected


def test_service_rejects_replayed_signed_telemetry(tmp_path: Path) -> None:
    cfg = signed_cfg(tmp_path)
    sent: list[bytes] = []
    peers: list[RawGcs] = []
    epoch_unix_s = time.time()  # the fake vehicle's signing time: this + loop time (virtual)

    async def fake_vehicle(port: int) -> None:
        """Vehicle 1's signed heartbeats, each sent twice (a replay of the captured datagram)."""
        loop = asyncio.get_running_loop()
        _, peer = await loop.create_datagram_endpoint(RawGcs, local_addr=("127.0.0.1", 0))
        peers.append(peer)
        mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        for _ in range(40):
            frame = signed(bytes(mav.heartbeat_encode(2, 3, 81, 0, 3).pack(mav)), KEY,
                           unix_s=epoch_unix_s + loop.time())
            sent.append(frame)
            for _ in range(2):
                peer.transport.sendto(frame, ("127.0.0.1", port))  # type: ignore[union-attr]
            await asyncio.sleep(0.02)

    def done(station: GroundStation) -> bool:
        return station.counters["signing_replay"] >= 40

    async def main() -> tuple[GroundStation, ServiceResult]:
        try:
            return await serve(cfg, tmp_path, fake_vehicle, done, loop_clocks()[0], duration_s=30.0)
        finally:
            for peer in peers:
                peer.transport.close()  # type: ignore[union-attr]

    station, result = run_in_virtual_time(main())
    assert result.reason == "stopped", result
    assert station.counters["signing_replay"] == 40 and station.counters["signing_rejected"] == 40
    assert station.signing is not None and station.signing.counters["verified"] == 40
    assert station.streams.vehicles[1].last_heartbeat_s is not None  # the genuine copies were taken in
    assert [signature_fields(f)[1] for f in sent] == sorted({signature_fields(f)[1] for f in sent})  # type: ignore[index]
    events = [e for e in read_jsonl(tmp_path / "events.jsonl") if e["event"] == "signing_rejected"]
    assert_rate_limited(events, 40)
    assert all(e["reason"] == "replay" and e["system_id"] == 1 and e["msg_id"] == 0 for e in events)


@pytest.mark.realtime
def test_signed_flight_from_launch_to_cover_over_udp(tmp_path: Path) -> None:
    cfg = signed_cfg(tmp_path)
    # A generous heartbeat timeout: a loaded machine can stall this process for a second, which is
    # several mission seconds at this speedup (link loss has its own tests, in virtual time).
    cfg = dataclasses.replace(cfg, link=dataclasses.replace(cfg.link, heartbeat_timeout_s=10.0))
    fleets: list[SimFleet] = []

    async def start_fleet(port: int) -> None:
        fleet = SimFleet(sim_setups(cfg), gcs=("127.0.0.1", port), speedup=SPEEDUP, seed=cfg.sim.seed)
        fleets.append(fleet)
        await fleet.start()

    def covering(station: GroundStation) -> bool:
        return station.planner.vehicle(1).phase is Phase.COVER and station.planner.vehicle(2).phase is Phase.COVER

    covered_at_s: list[float] = []  # vehicle time when both were covering

    def done(station: GroundStation) -> bool:
        # The deadline is in vehicle time: a loaded machine slows the fleet down, it does not fail it.
        if covering(station) and fleets:
            covered_at_s.append(fleets[0].now_s())
        return bool(covered_at_s) or (bool(fleets) and fleets[0].now_s() > VEHICLE_DEADLINE_S)

    async def main() -> tuple[GroundStation, ServiceResult]:
        try:
            station, result = await serve(cfg, tmp_path, start_fleet, done, ScaledClock(SPEEDUP), duration_s=1e6)
            assert covered_at_s, f"1 and 2 not in cover after {fleets[0].now_s():.0f} vehicle s"
            return station, result
        finally:
            for fleet in fleets:
                await fleet.stop()

    station, _ = asyncio.run(main())  # pytest-timeout bounds the wall time
    events = read_jsonl(tmp_path / "events.jsonl")
    phases = [e["to"] for e in events if e["event"] == "phase" and e.get("system_id") == 1]
    assert phases[:3] == ["launch", "transit_in", "cover"], phases
    assert station.counters["signing_rejected"] == 0 and not [e for e in events if e["event"] == "signing_rejected"]
    assert station.signing is not None and station.signing.counters["verified"] > 500
    assert station.signing.counters["signed"] > 100
    for vehicle in fleets[0].vehicles.values():
        assert vehicle.signer is not None and vehicle.counters.signing_rejected == 0
        assert vehicle.signer.counters["verified"] > 0 and vehicle.signer.counters["signed"] > 0
    assert fleets[0].vehicles[1].counters.received_messages > 50  # setpoints arrived, signed and accepted
    # Both sides stamp at the wall clock's date and pace, not the 2x mission clock's (so that a
    # restarted service's timestamps still exceed those it sent before).
    wall = timestamp_from_unix_s(time.time())
    assert abs(station.signing.timestamp - wall) < 3 * 100_000
    assert all(abs(v.signer.timestamp - wall) < 3 * 100_000 for v in fleets[0].vehicles.values())  # type: ignore[union-attr]
