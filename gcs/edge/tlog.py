"""Telemetry log in the .tlog format that pymavlink (``mavutil``, ``mavlogdump.py``) reads.

A .tlog is a plain concatenation of records: an 8-byte big-endian unsigned timestamp in
microseconds (Unix time for wall-clock logs), then one raw MAVLink frame. The writer is handed
the time of each frame (wall clock or mission time); it never reads a clock. It writes frames,
not datagrams: a datagram may hold several frames, and the reader expects a timestamp before
each one, so datagrams are split with the codec first.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable
from pathlib import Path
from types import TracebackType
from typing import BinaryIO

from gcs.mavlink.codec import Frame, MavlinkCodec

_TIMESTAMP = struct.Struct(">Q")


def encode_tlog_record(frame: bytes, timestamp_s: float) -> bytes:
    """One .tlog record: ``>Q`` microseconds followed by the frame bytes."""
    if timestamp_s < 0:
        raise ValueError(f"tlog timestamps must be >= 0 s, got {timestamp_s}")
    return _TIMESTAMP.pack(int(round(timestamp_s * 1e6))) + bytes(frame)


class TlogWriter:
    """Appends timestamped frames to a .tlog file (or any binary file object).

    ``time_offset_s`` is added to every timestamp: pass the Unix time of mission t = 0 to log
    mission time as wall-clock dates, or 0 to log the times as given.
    """

    def __init__(self, target: str | Path | BinaryIO, time_offset_s: float = 0.0) -> None:
        if isinstance(target, (str, Path)):
            self._file: BinaryIO = open(target, "wb")  # noqa: SIM115 - closed by close()
            self._owns_file = True
        else:
            self._file = target
            self._owns_file = False
        self.time_offset_s = time_offset_s
        self._splitter = MavlinkCodec()
        self.frames_written = 0
        self.bytes_written = 0

    def write_frame(self, frame: bytes, timestamp_s: float) -> None:
        """Write one MAVLink frame (exact wire bytes) stamped ``timestamp_s``."""
        record = encode_tlog_record(frame, timestamp_s + self.time_offset_s)
        self._file.write(record)
        self.frames_written += 1
        self.bytes_written += len(record)

    def write_frames(self, frames: Iterable[Frame | bytes], timestamp_s: float) -> None:
        """Write decoded frames (or raw frame bytes), all stamped ``timestamp_s``."""
        for frame in frames:
            self.write_frame(frame.raw if isinstance(frame, Frame) else frame, timestamp_s)

    def write_datagram(self, datagram: bytes, timestamp_s: float) -> None:
        """Split a datagram (e.g. one we send) into its valid frames and write each one.

        For received traffic, :meth:`write_frames` with the frames already decoded saves the
        second parse. Bytes that are not valid frames are left out (counted in
        ``splitter_counters``).
        """
        self.write_frames(self._splitter.decode_frames(datagram), timestamp_s)

    @property
    def splitter_counters(self) -> dict[str, int]:
        return dict(self._splitter.counters)

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        """Flush, and close the file if this writer opened it."""
        if self._file.closed:
            return
        self._file.flush()
        if self._owns_file:
            self._file.close()

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
