"""Files written whole or not at all, so that a full or failing disk never tears a record.

``open_append(path)`` / ``open_truncate(path)`` give a :class:`ByteFile` over a raw file
descriptor (no userspace buffer: what ``write`` returns is what the kernel took). A
:class:`WholeRecordFile` writes batches of whole records (JSON lines, .tlog records) to one:
either the whole batch lands, or the file is cut back (``ftruncate``) to the end of the last
batch that did, and the file is marked failed with the ``OSError`` (ENOSPC, EIO, EROFS, ...).
A failed file takes no more writes: a disk that filled once is not retried in flight (what was
refused is counted by the caller). Nothing here raises an ``OSError`` after opening.

``Opener`` is the seam tests use to put a file that fails after N bytes under the outputs.
"""

from __future__ import annotations

import errno
import os
from collections.abc import Callable
from pathlib import Path
from typing import Protocol


class ByteFile(Protocol):
    """The file operations the outputs use: unbuffered ``write`` (may be short), ``truncate``."""

    def write(self, data: bytes | memoryview) -> int: ...
    def truncate(self, size: int) -> None: ...
    def size(self) -> int: ...
    def close(self) -> None: ...


class FdFile:
    """A raw file descriptor opened for appending (``O_APPEND``) or truncated on open."""

    def __init__(self, path: str | Path, append: bool) -> None:
        flags = os.O_WRONLY | os.O_CREAT | getattr(os, "O_CLOEXEC", 0)
        flags |= os.O_APPEND if append else os.O_TRUNC
        self._fd = os.open(path, flags, 0o644)

    def write(self, data: bytes | memoryview) -> int:
        return os.write(self._fd, data)

    def truncate(self, size: int) -> None:
        os.ftruncate(self._fd, size)
        os.lseek(self._fd, size, os.SEEK_SET)

    def size(self) -> int:
        return os.fstat(self._fd).st_size

    def close(self) -> None:
        if self._fd >= 0:
            fd, self._fd = self._fd, -1
            os.close(fd)


Opener = Callable[[Path, bool], ByteFile]
"""``opener(path, append) -> ByteFile`` (default :class:`FdFile`)."""


def errno_name(exc: OSError) -> str:
    """``ENOSPC`` for an ``OSError`` with errno 28, ``OSError`` when it has none."""
    return errno.errorcode.get(exc.errno or 0, type(exc).__name__)


class WholeRecordFile:
    """One output file that only ever holds whole batches; see the module docstring."""

    def __init__(self, name: str, file: ByteFile) -> None:
        self.name = name
        self._file: ByteFile | None = file
        self.committed_bytes = file.size()
        """End of the last whole batch (the file's size, unless it could not be cut back)."""
        self.failed: OSError | None = None
        self.torn = False
        """True if a failed batch's bytes could not be cut back off (the disk refused even that)."""

    def write_batch(self, data: bytes) -> bool:
        """Write ``data`` whole; False (and ``failed`` set) if it did not all land."""
        if self.failed is not None or self._file is None:
            return False
        view, done = memoryview(data), 0
        try:
            while done < len(data):
                n = self._file.write(view[done:])
                if n <= 0:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                done += n
        except OSError as exc:
            self.failed = exc
            if done:
                self._cut_back()
            return False
        self.committed_bytes += len(data)
        return True

    def _cut_back(self) -> None:
        assert self._file is not None
        try:
            self._file.truncate(self.committed_bytes)
        except OSError:
            self.torn = True

    def close(self) -> None:
        """Close the file; never raises."""
        file, self._file = self._file, None
        if file is None:
            return
        try:
            file.close()
        except OSError as exc:
            if self.failed is None:
                self.failed = exc
