"""MAVLink fuzzing over real UDP on 127.0.0.1: 10^5 seeded bad datagrams at the service's port and
at the simulator's port. No crash, no stalled reader (a valid message is still handled after the
flood), no change of state, drops counted (and, for the service, shown in the status line).

On the real clock (``realtime``): the service ticks and the vehicle steps while the flood goes on,
as they would in the field; every verdict is a count, the wall limits only catch a hang (the
flood is CPU-bound: ~20 s of CPU each, several times that on a loaded machine)."""

from __future__ import annotations

import asyncio
import logging
import re

import pytest
from fault_helpers import demo_cfg

from gcs.edge.status import summary_line
from gcs.lab.fuzzrun import fuzz_service, fuzz_sim
from gcs.mavlink.fuzz import MavlinkFuzzer

DATAGRAMS = 100_000
WALL_LIMIT_S = 240.0
pytestmark = pytest.mark.realtime


def test_fuzzing_the_service_port_changes_nothing_and_is_counted(caplog: pytest.LogCaptureFixture) -> None:
    fuzzer = MavlinkFuzzer(seed=6, fleet_system_ids=(1, 2, 3))
    with caplog.at_level(logging.ERROR):
        out = asyncio.run(asyncio.wait_for(fuzz_service(demo_cfg(), fuzzer, DATAGRAMS), WALL_LIMIT_S))
    station = out["station"]
    assert out["heard"]
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]  # no handler blew up
    assert out["received"] > 0.5 * DATAGRAMS
    # A stranger's datagrams past its budget are dropped on their header (gcs.station.intake); the
    # ones admitted are decoded, and the codec counts what it drops of them.
    gate = station.gate.counters
    assert station.gate.dropped > 0.5 * out["received"] and gate["stranger_over_budget"] > 0 and gate["stranger_admitted"] > 1000
    drops = station.codec.counters
    assert drops["bad_crc"] > 100 and drops["truncated"] > 100 and drops["unknown_msg_id"] > 10
    shown = int(re.search(r"dropped=(\d+)", summary_line(station, 0.0)).group(1))  # type: ignore[union-attr]
    assert shown > out["received"] * 0.5
    # No state changed: nobody heard but vehicle 1, nothing launched, every phase still standby.
    assert station.rejection_counters()["unknown_source"] > 0  # the gate drops them on their header
    assert all(station.fleet.records[s].heartbeat is None for s in (2, 3))
    assert station.planner.counters()["launches"] == 0
    assert {vm.phase.value for vm in station.planner.vehicles} == {"standby"}


def test_fuzzing_the_simulator_port_changes_nothing_and_the_vehicle_still_answers() -> None:
    cfg = demo_cfg()
    fuzzer = MavlinkFuzzer(seed=9, fleet_system_ids=(1,), gcs_system_id=cfg.link.gcs_system_id)
    out = asyncio.run(asyncio.wait_for(fuzz_sim(cfg, fuzzer, DATAGRAMS), WALL_LIMIT_S))
    assert out["acked"]
    assert out["errors"] == 0  # the vehicle never raised on a datagram
    assert out["garbage"] > 10 * DATAGRAMS  # bytes skipped and counted
    assert not out["armed"] and out["mode"] == out["mode_before"]
    assert out["rejected"] == 0  # no fuzz frame even reached the command handler
