"""A full or failing output disk never blinds the station (issue 12, item 1).

The run's files sit behind ``RunOutputs``' queues and writer task: a disk that refuses a write
(ENOSPC after N bytes, from a fault-injecting file, or a real 300 kB tmpfs where root can mount
one) costs that file only. Over real UDP with the bundled fleet on the virtual clock: no vehicle
is lost, the mission ends with everyone home, every JSON line on disk is whole, the failure is
one ``outputs_failed`` event kept in memory with drop counters, and ``close`` does not raise."""

from __future__ import annotations

import asyncio
import dataclasses
import errno
import json
import os
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from virtual_time import loop_clocks, run_in_virtual_time

from gcs.config.schema import MissionConfig, OutputsConfig
from gcs.edge.journal import MissionJournal
from gcs.edge.outputs import RunOutputs
from gcs.edge.service import ServiceResult, run_service
from gcs.edge.writer import FdFile, WholeRecordFile
from gcs.lab.harness import sim_config, sim_setups
from gcs.station.ground_station import GroundStation
from vehicle_sim.runner import SimFleet


class Disk:
    """A disk of ``capacity_bytes`` shared by the files opened on it (as one small filesystem)."""

    def __init__(self, capacity_bytes: int, code: int = errno.ENOSPC) -> None:
        self.free_bytes = capacity_bytes
        self.code = code

    def opener(self, path: Path, append: bool) -> DiskFile:
        return DiskFile(self, path, append)


class DiskFile(FdFile):
    """A real file that takes what fits on its ``Disk`` (a short write), then raises ``OSError``."""

    def __init__(self, disk: Disk, path: Path, append: bool) -> None:
        super().__init__(path, append)
        self.disk = disk

    def write(self, data: bytes | memoryview) -> int:
        if self.disk.free_bytes <= 0:
            raise OSError(self.disk.code, os.strerror(self.disk.code))
        n = super().write(memoryview(data)[:self.disk.free_bytes])
        self.disk.free_bytes -= n
        return n

    def truncate(self, size: int) -> None:
        self.disk.free_bytes += self.size() - size
        super().truncate(size)


def whole_lines(path: Path) -> list[dict[str, Any]]:
    """Every line of a JSON-lines file, asserting each one is whole (ends in a newline, parses)."""
    data = path.read_bytes()
    assert not data or data.endswith(b"\n"), f"{path.name} ends in a torn line: {data[-80:]!r}"
    return [json.loads(line) for line in data.splitlines()]


def tlog_records(path: Path) -> int:
    """How many whole .tlog records (8-byte time, one MAVLink frame) the file holds; asserts that
    the last one ends the file."""
    data, at, n = path.read_bytes(), 0, 0
    while at < len(data):
        magic, length = data[at + 8], data[at + 9]
        if magic == 0xFD:
            size = 12 + length + (13 if data[at + 10] & 1 else 0)
        else:
            assert magic == 0xFE, f"record {n} at byte {at} is not a MAVLink frame"
            size = 8 + length
        at += 8 + size
        n += 1
    assert at == len(data), f"{path.name} ends in a torn record"
    return n


# ------------------------------------------------------------------ the pieces


def test_a_batch_lands_whole_or_is_cut_back(tmp_path: Path) -> None:
    disk = Disk(100)
    f = WholeRecordFile("x.jsonl", disk.opener(tmp_path / "x.jsonl", True))
    assert f.write_batch(b'{"a":1}\n' * 10)  # 80 bytes
    assert not f.write_batch(b'{"b":2}\n' * 5)  # 40 more: 20 land, then ENOSPC; cut back to 80
    assert f.failed is not None and f.failed.errno == errno.ENOSPC and not f.torn
    assert (tmp_path / "x.jsonl").read_bytes() == b'{"a":1}\n' * 10
    assert not f.write_batch(b"{}\n")  # a failed file takes no more
    f.close()
    f.close()


def test_sync_outputs_on_a_full_disk_keep_whole_lines_and_never_raise(tmp_path: Path) -> None:
    disk = Disk(4000)
    outputs = RunOutputs(tmp_path, opener=disk.opener)
    for i in range(200):
        outputs.write_events([{"t_s": float(i), "event": "phase", "n": i}])
        outputs.write_metrics([{"t_s": float(i), "coverage": 0.5}] * 5)
    outputs.close()
    events = whole_lines(tmp_path / "events.jsonl")
    metrics = whole_lines(tmp_path / "metrics.jsonl")
    # Every queued record is written or counted: nothing silently lost, nothing out of order.
    phases = [e["n"] for e in events if e["event"] == "phase"]
    assert phases == list(range(len(phases))) and len(phases) < 200
    assert len(phases) + outputs.dropped["events"] >= 200
    assert len(metrics) + outputs.dropped["metrics"] == 1000
    assert {f["file"] for f in outputs.failures} <= {"events.jsonl", "metrics.jsonl"}
    assert all(f["errno"] == "ENOSPC" for f in outputs.failures) and outputs.failures
    assert "OUTPUTS FAILED" in (outputs.warning() or "")


def test_a_journal_that_cannot_be_written_is_a_failure_not_a_crash(tmp_path: Path, demo_cfg: MissionConfig) -> None:
    outputs = RunOutputs(tmp_path, tlog=False)
    (tmp_path / "ro").mkdir()
    journal = MissionJournal(tmp_path / "ro" / "journal.json")
    os.chmod(tmp_path / "ro", 0o500)
    try:
        station = GroundStation(sim_config(demo_cfg, 0))
        outputs.queue_journal(journal, journal.snapshot(station, 1.0, 0.0, 1))
        if os.geteuid() == 0:  # root writes anywhere: make the commit itself fail
            journal.path = tmp_path / "missing-dir" / "journal.json"
            outputs.queue_journal(journal, journal.snapshot(station, 2.0, 0.0, 1))
    finally:
        os.chmod(tmp_path / "ro", 0o700)
    outputs.close()
    assert [f["file"] for f in outputs.failures] == ["journal.json"]
    assert outputs.dropped["journal"] >= 1
    assert [e["event"] for e in whole_lines(tmp_path / "events.jsonl")] == ["outputs_failed"]


# ------------------------------------------------------------------ over UDP with the fleet


async def _fly(cfg: MissionConfig, outputs: RunOutputs, duration_s: float) -> tuple[ServiceResult, GroundStation,
                                                                                       SimFleet, list[dict[str, Any]]]:
    """Fly ``duration_s`` mission seconds (then everyone home) with every event also kept here."""
    clock, fleet_clock = loop_clocks()
    fleets: list[SimFleet] = []
    tasks: list[asyncio.Task[None]] = []
    seen: list[dict[str, Any]] = []

    async def start_fleet(port: int) -> None:
        fleet = SimFleet(sim_setups(cfg), gcs=("127.0.0.1", port), clock=fleet_clock, seed=cfg.sim.seed)
        fleets.append(fleet)
        await fleet.start()

    def on_endpoints(endpoints: list[Any]) -> None:
        tasks.append(asyncio.get_running_loop().create_task(start_fleet(endpoints[0].local_address[1])))

    write_events = outputs.write_events

    def keep_events(events: list[dict[str, Any]]) -> None:
        seen.extend(events)
        write_events(events)

    outputs.write_events = keep_events  # type: ignore[method-assign]
    station = GroundStation(cfg, tlog=outputs.tlog)
    try:
        result = await asyncio.wait_for(run_service(station, clock, duration_s=duration_s, outputs=outputs,
                                                    install_signal_handlers=False, on_endpoints=on_endpoints,
                                                    journal=MissionJournal(outputs.folder / "journal.json")), 900.0)
    finally:
        for task in tasks:
            await task
        for fleet in fleets:
            await fleet.stop()
    return result, station, fleets[0], seen


def _mission(demo_cfg: MissionConfig, on_error: str = "continue") -> MissionConfig:
    return sim_config(dataclasses.replace(demo_cfg, outputs=OutputsConfig(on_error=on_error)), 0)


def _assert_flew_blind_free(result: ServiceResult, station: GroundStation, fleet: SimFleet,
                            seen: list[dict[str, Any]], reason: str) -> None:
    assert result.reason == reason and station.finished, result
    assert not [e for e in seen if e["event"] == "link_lost"], "a vehicle was lost while the disk was full"
    assert station.counters["handler_errors"] == 0
    assert all(not v.armed for v in fleet.vehicles.values())
    assert station.planner.counters()["failsafe_activations"] == 0


def test_full_disk_in_flight_over_udp_the_mission_goes_on(demo_cfg: MissionConfig, tmp_path: Path) -> None:
    disk = Disk(60_000)  # fills within the first minute of telemetry
    with RunOutputs(tmp_path, opener=disk.opener) as outputs:
        result, station, fleet, seen = run_in_virtual_time(_fly(_mission(demo_cfg), outputs, 150.0))
    _assert_flew_blind_free(result, station, fleet, seen, "duration")
    assert any(e["event"] == "phase" and e["to"] == "cover" for e in seen)
    failed = [f["file"] for f in outputs.failures]
    assert "telemetry.tlog" in failed and len(failed) == len(set(failed))
    assert outputs.dropped["tlog"] > 1000
    assert all(f["t_s"] is not None and f["t_s"] < 150.0 for f in outputs.failures)
    whole_lines(tmp_path / "events.jsonl")
    whole_lines(tmp_path / "metrics.jsonl")
    assert tlog_records(tmp_path / "telemetry.tlog") == outputs.written["tlog"] > 0


def test_full_disk_with_on_error_return_sends_every_vehicle_home(demo_cfg: MissionConfig, tmp_path: Path) -> None:
    disk = Disk(60_000)
    with RunOutputs(tmp_path, opener=disk.opener) as outputs:
        result, station, fleet, seen = run_in_virtual_time(_fly(_mission(demo_cfg, "return"), outputs, 600.0))
    _assert_flew_blind_free(result, station, fleet, seen, "outputs failed")
    assert result.mission_s < 300.0
    assert any(e["event"] == "mission_end" for e in seen)


@pytest.fixture
def small_tmpfs(tmp_path: Path) -> Iterator[Path]:
    """A 300 kB tmpfs (skipped unless this process may mount one: root in a privileged container)."""
    mount = tmp_path / "tmpfs"
    mount.mkdir()
    try:
        subprocess.run(["mount", "-t", "tmpfs", "-o", "size=300k", "tmpfs", str(mount)], check=True,
                       capture_output=True, timeout=10)
    except (OSError, subprocess.SubprocessError) as exc:
        pytest.skip(f"cannot mount a tmpfs here: {exc}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", str(mount)], check=True, capture_output=True, timeout=10)


def test_a_real_full_tmpfs_over_udp(demo_cfg: MissionConfig, small_tmpfs: Path) -> None:
    out = small_tmpfs / "run"
    with RunOutputs(out) as outputs:
        result, station, fleet, seen = run_in_virtual_time(_fly(_mission(demo_cfg), outputs, 250.0))
    _assert_flew_blind_free(result, station, fleet, seen, "duration")
    assert any(f["errno"] == "ENOSPC" for f in outputs.failures), outputs.failures
    whole_lines(out / "events.jsonl")
    whole_lines(out / "metrics.jsonl")
    assert tlog_records(out / "telemetry.tlog") == outputs.written["tlog"]
