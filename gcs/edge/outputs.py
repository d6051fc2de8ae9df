"""The files a mission run writes: events (JSON lines), metrics (JSON lines) and a .tlog.

``RunOutputs(folder)`` creates ``events.jsonl`` (one line per mission event), ``metrics.jsonl``
(one row per metrics period: coverage quality, E_C, and per vehicle phase, voltage, v_crit,
alpha, position) and ``telemetry.tlog`` (every frame received, as pymavlink's mavlogdump reads it).

Nothing here is on the flight path. ``write_events``, ``write_metrics``, ``tlog.write_datagram``
and ``queue_journal`` only append to bounded in-memory queues; inside the service, a writer task
(``start``/``stop``, the same asyncio loop) drains them between ticks, batch by batch, so that a
slow or failing disk never delays a datagram handler or a tick. Outside a loop (the lab's virtual
missions), the queues are drained at once: events at every call, the rest by the 64 kB.

The mission journal (``gcs.edge.journal``: a temporary file, fsync, rename, directory fsync,
~12 ms p50 and ~25 ms p99 on this machine's ext4) is the one blocking write: it runs on one
worker thread, after the events it counts have been written, and only the newest pending journal
is kept (a journal is a snapshot: an older one is of no use once a newer one exists).

A write that fails (ENOSPC, EIO, EROFS, ...) costs nothing but that file: each batch lands whole
or is cut back off (``gcs.edge.writer``), so every JSON line is whole or absent; the file is then
off for the rest of the run and what it would have held is counted in ``dropped``. The first
failure becomes one ``outputs_failed`` event, kept in ``failures`` (in memory, for the status view
and the final report) and logged in the events file if that one still works. A full queue (a disk
slower than the traffic) drops the newest records and counts them. ``close`` never raises.
"""

from __future__ import annotations

import asyncio
import json
import math
from collections import Counter, deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from types import TracebackType
from typing import Any

from gcs.edge.journal import MissionJournal
from gcs.edge.tlog import encode_tlog_record
from gcs.edge.writer import FdFile, Opener, WholeRecordFile, errno_name
from gcs.mavlink.codec import MavlinkCodec

MAX_QUEUED_RECORDS = 20_000
"""Most events, or metrics rows, waiting for the writer (~2 000 s of metrics at 10 Hz)."""
MAX_QUEUED_TLOG_BYTES = 16 << 20
"""Most .tlog bytes waiting for the writer (~50 s of a 30-vehicle fleet's telemetry)."""
BATCH_BYTES = 256 << 10
"""The writer writes at most this much per file per pass, then lets the loop run."""
SYNC_BATCH_BYTES = 64 << 10
"""Outside a loop: metrics and tlog bytes gathered before a write."""
WRITER_PERIOD_S = 0.05
"""Loop seconds the writer waits after being woken, to gather a batch (events reach the disk
within this of being logged)."""


def json_safe(value: Any) -> Any:
    """JSON has no NaN/inf: write null instead."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def json_line(record: dict[str, Any]) -> bytes:
    """One compact JSON line, NaN/inf as null."""
    return (json.dumps(json_safe(record), separators=(",", ":")) + "\n").encode("utf-8")


class QueuedTlog:
    """The station's tlog sink: ``write_datagram`` only queues the bytes and their time."""

    def __init__(self, outputs: RunOutputs, time_offset_s: float) -> None:
        self._outputs = outputs
        self.time_offset_s = time_offset_s
        self._splitter = MavlinkCodec()
        self.frames_written = 0
        self.bytes_written = 0

    def write_datagram(self, datagram: bytes, timestamp_s: float) -> None:
        """Queue a datagram (or one frame) received at ``timestamp_s``; its valid frames are logged."""
        self._outputs.queue_tlog(datagram, timestamp_s + self.time_offset_s)

    def encode(self, datagram: bytes, timestamp_s: float) -> bytes:
        """The .tlog records of a datagram's valid frames (each stamped ``timestamp_s``)."""
        return b"".join(encode_tlog_record(f.raw, timestamp_s) for f in self._splitter.decode_frames(datagram))


class RunOutputs:
    """Open sinks for one run's folder; ``close()`` (or use as a context manager) when done.

    ``opener(path, append)`` opens each file (tests pass one that fails); the tlog is truncated on
    open, the JSON-lines files are appended to (a resumed run goes on in the same folder)."""

    def __init__(self, folder: str | Path, tlog: bool = True, tlog_offset_s: float = 0.0,
                 opener: Opener = FdFile) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.events_path = self.folder / "events.jsonl"
        self.metrics_path = self.folder / "metrics.jsonl"
        self.tlog_path = self.folder / "telemetry.tlog"
        self._files = {"events": WholeRecordFile("events.jsonl", opener(self.events_path, True)),
                       "metrics": WholeRecordFile("metrics.jsonl", opener(self.metrics_path, True))}
        if tlog:
            self._files["tlog"] = WholeRecordFile("telemetry.tlog", opener(self.tlog_path, False))
        self.tlog = QueuedTlog(self, tlog_offset_s) if tlog else None
        self._queues: dict[str, deque[Any]] = {name: deque() for name in self._files}
        self._tlog_queued_bytes = 0
        self._sync_bytes = 0
        self.events_written = 0
        self.written: Counter[str] = Counter()
        """Records written per file: ``events``, ``metrics``, ``tlog`` (datagrams)."""
        self.dropped: Counter[str] = Counter()
        """Records not written per file (and ``journal`` writes), for a failure or a full queue."""
        self.failures: list[dict[str, Any]] = []
        """The ``outputs_failed`` events (one per file that failed), in the order they happened."""
        self.mission_time: Callable[[], float] | None = None
        """Mission time for the ``outputs_failed`` events (the service sets it)."""
        self._journal: tuple[MissionJournal, str] | None = None
        self._journal_future: Future[None] | None = None
        self._executor: ThreadPoolExecutor | None = None
        self._task: asyncio.Task[None] | None = None
        self._wake: asyncio.Event | None = None

    # ----------------------------------------------------------------- queueing (no I/O)
    def write_events(self, events: list[dict[str, Any]]) -> None:
        """Queue mission events (written at once outside a loop)."""
        self._queue("events", events)
        if self._task is None and events:
            self.drain()

    def write_metrics(self, rows: list[dict[str, Any]]) -> None:
        """Queue metrics rows."""
        self._queue("metrics", rows)
        self._sync_bytes += 512 * len(rows)
        self._maybe_drain()

    def queue_tlog(self, datagram: bytes, timestamp_s: float) -> None:
        """Queue a received datagram for the .tlog (``tlog.write_datagram`` calls this)."""
        if "tlog" not in self._queues:
            return
        if self._files["tlog"].failed is not None or self._tlog_queued_bytes + len(datagram) > MAX_QUEUED_TLOG_BYTES:
            self.dropped["tlog"] += 1
            return
        self._queues["tlog"].append((datagram, timestamp_s))
        self._tlog_queued_bytes += len(datagram)
        self._sync_bytes += len(datagram)
        self._maybe_drain()

    def queue_journal(self, journal: MissionJournal, data: dict[str, Any]) -> None:
        """Queue a journal snapshot (``MissionJournal.snapshot``); it is written after every event
        queued before it, replacing any older snapshot still waiting. It is made JSON here, in
        the loop: the worker thread only writes text."""
        self._journal = (journal, json.dumps(data, separators=(",", ":")))
        if self._task is None:
            self.drain()
        elif self._wake is not None:
            self._wake.set()

    def _queue(self, name: str, records: list[dict[str, Any]]) -> None:
        queue = self._queues[name]
        if self._files[name].failed is not None:
            self.dropped[name] += len(records)
            return
        room = MAX_QUEUED_RECORDS - len(queue)
        if len(records) > room:
            self.dropped[name] += len(records) - max(room, 0)
            records = records[:max(room, 0)]
        queue.extend(records)
        if records and self._wake is not None:
            self._wake.set()

    def _maybe_drain(self) -> None:
        if self._task is None:
            if self._sync_bytes >= SYNC_BATCH_BYTES:
                self.drain()
        elif self._wake is not None and not self._wake.is_set():
            self._wake.set()

    # ----------------------------------------------------------------- writing
    def drain(self, max_bytes: int | None = None) -> bool:
        """Write what is queued (at most ``max_bytes`` per file); True if something is left.
        Never raises for a failing disk."""
        self._sync_bytes = 0
        left = False
        for name in ("events", "metrics", "tlog"):
            if name in self._queues:
                left |= self._drain_file(name, max_bytes)
        if self._journal is not None and not self._queues["events"] and self._journal_idle():
            journal, data = self._journal
            self._journal = None
            self._write_journal(journal, data)
        return left or self._journal is not None

    def _drain_file(self, name: str, max_bytes: int | None) -> bool:
        queue, file = self._queues[name], self._files[name]
        parts: list[bytes] = []
        size = count = 0
        while queue and (max_bytes is None or size < max_bytes):
            item = queue.popleft()
            if name == "tlog":
                assert self.tlog is not None
                self._tlog_queued_bytes -= len(item[0])
                data = self.tlog.encode(*item)
            else:
                data = json_line(item)
            parts.append(data)
            size += len(data)
            count += 1
        if not parts:
            return False
        if file.write_batch(b"".join(parts)):
            self.written[name] += count
            if name == "events":
                self.events_written += count
            elif name == "tlog":
                assert self.tlog is not None
                self.tlog.frames_written += count
                self.tlog.bytes_written += size
        else:
            self.dropped[name] += count + len(queue)
            queue.clear()
            if name == "tlog":
                self._tlog_queued_bytes = 0
            self._failed(file.name, file.failed, torn=file.torn)
        return bool(queue)

    def _journal_idle(self) -> bool:
        future = self._journal_future
        if future is None or not future.done():
            return future is None
        self._journal_future = None
        exc = future.exception()
        if exc is not None:
            self.dropped["journal"] += 1
            self._failed("journal.json", exc)
        return True

    def _write_journal(self, journal: MissionJournal, data: str) -> None:
        if self._task is None:  # outside a loop: write it here
            try:
                journal.commit(data)
            except Exception as exc:  # noqa: BLE001 - a journal that cannot be written is reported, never raised
                self.dropped["journal"] += 1
                self._failed("journal.json", exc)
            return
        if self._executor is None:
            self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="gcs-journal")
        self._journal_future = self._executor.submit(journal.commit, data)

    def _failed(self, file_name: str, exc: BaseException | None, torn: bool = False) -> None:
        if any(f["file"] == file_name for f in self.failures):
            return
        error = exc if isinstance(exc, OSError) else OSError(str(exc))
        event: dict[str, Any] = {"t_s": None if self.mission_time is None else self.mission_time(),
                                 "event": "outputs_failed", "file": file_name, "errno": errno_name(error),
                                 "error": str(error), "torn": torn}
        self.failures.append(event)
        if file_name != "events.jsonl" and self._files["events"].failed is None:
            self._queues["events"].append(event)

    @property
    def failed(self) -> bool:
        """True once any file (or the journal) failed to write."""
        return bool(self.failures)

    def warning(self) -> str | None:
        """One line for the status view: what failed and what was dropped (None: all is well)."""
        if not self.failures:
            return None
        files = ", ".join(f"{f['file']} ({f['errno']})" for f in self.failures)
        dropped = ", ".join(f"{k} {v}" for k, v in sorted(self.dropped.items()) if v) or "nothing yet"
        return f"OUTPUTS FAILED: {files}; the mission goes on; dropped: {dropped}"

    # ----------------------------------------------------------------- the writer task
    def start(self) -> None:
        """Start the writer task on the running loop (``run_service`` calls it)."""
        if self._task is None:
            self._wake = asyncio.Event()
            self._task = asyncio.get_running_loop().create_task(self._run(), name="gcs-outputs-writer")

    async def _run(self) -> None:
        assert self._wake is not None
        while True:
            await self._wake.wait()
            await asyncio.sleep(WRITER_PERIOD_S)
            self._wake.clear()
            if self.drain(BATCH_BYTES):
                self._wake.set()

    async def stop(self) -> None:
        """Stop the writer task, write what is queued and wait for the journal; never raises."""
        task, self._task, self._wake = self._task, None, None
        if task is not None:
            task.cancel()
            try:
                await task
            except asyncio.CancelledError:
                pass
        if self._journal_future is not None:  # its error, if any, stays in the future for drain()
            await asyncio.wait([asyncio.wrap_future(self._journal_future)])
        self.drain()

    def close(self) -> None:
        """Write what is queued and close every file; never raises for a failing disk."""
        self._task = None
        if self._journal_future is not None:
            self._journal_future.exception()  # waits for the running write
        self.drain()
        for file in self._files.values():
            file.close()
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None

    def __enter__(self) -> RunOutputs:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def read_jsonl(path: str | Path) -> list[dict[str, Any]]:
    """Rows of a JSON-lines file."""
    with open(path, encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.strip()]
