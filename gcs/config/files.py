"""Reading the files a mission names: the one place above the pure core that opens them.

Each file is opened once, without following into anything but a regular file (a FIFO, a device
or a directory is refused before a byte is read, so ``/dev/zero`` cannot exhaust memory and a
FIFO cannot hang the loader), read up to a size limit, and turned into the pure object the core
uses: ``GridDensity`` from arrays, ``SigningKey`` from bytes. ``gcs.config.loader`` is the
caller (battery models go through ``gcs.battery.files.voltage_model_from_text``).

Grid file formats (``read_density_grid``):

* ``.npz`` with arrays ``values`` (H, W), ``origin_ned_m`` (2,) and ``cell_m`` (scalar);
* ``.npy`` holding ``values`` (H, W): ``origin_ned_m`` and ``cell_m`` must be passed;
* ``.csv``: H rows of W comma-separated values (row r = north index r, column c = east index c);
  optional leading comment lines ``# origin_ned_m: <north>, <east>`` and ``# cell_m: <size>``
  (arguments passed to ``read_density_grid`` take precedence).

Signing key files (``read_signing_key``), the formats MAVProxy, QGroundControl and Mission Planner
produce or accept (parsed by ``gcs.mavlink.signing.SigningKey.from_bytes``): exactly 32 raw bytes;
64 hexadecimal digits; anything else is a passphrase whose SHA-256 is the key. A key file readable
by group or others (``mode & 0o077``) is refused.
"""

from __future__ import annotations

import io
import os
import stat
import zipfile
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from gcs.common.errors import GcsError, GeometryError
from gcs.control.density import GridDensity
from gcs.mavlink.signing import SigningKey

MAX_CONFIG_BYTES = 1 << 20
"""Largest mission YAML or battery model file read (1 MiB; the shipped ones are ~2 kB)."""
MAX_GRID_BYTES = 256 << 20
"""Largest density grid file read (256 MiB: a 4096 x 4096 float64 grid is 128 MiB)."""
MAX_KEY_BYTES = 4096
"""Largest signing key file read (a key is 32 bytes, its hex 64, a passphrase a line)."""


class FileRefused(GcsError, ValueError):
    """A file cannot be read as asked: missing, not a regular file, too large, unreadable.
    The message says which, without the path (callers name the file and the field)."""


class SigningKeyError(GcsError, ValueError):
    """A signing key file cannot be used (missing, unreadable, too open, empty); names the path."""

    def __init__(self, path: Path | str, message: str) -> None:
        self.path = Path(path)
        super().__init__(f"signing key file {path}: {message}")


def read_regular_file(path: str | Path, max_bytes: int) -> tuple[bytes, int]:
    """``(contents, st_mode)`` of a regular file, read in one open; raises ``FileRefused``.

    Opened non-blocking (a FIFO's open returns at once) and checked with ``fstat`` on the open
    descriptor, so what is checked is what is read."""
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise FileRefused("does not exist") from None
    except OSError as exc:
        raise FileRefused(f"cannot open: {exc.strerror or exc}") from None
    st = os.fstat(fd)
    refused = None
    if not stat.S_ISREG(st.st_mode):
        refused = "is not a regular file"
    elif st.st_size > max_bytes:
        refused = f"is {st.st_size} bytes, more than the {max_bytes} a file of this kind may have"
    if refused is not None:
        os.close(fd)
        raise FileRefused(refused)
    with open(fd, "rb", closefd=True) as f:
        try:
            data = f.read(max_bytes + 1)
        except OSError as exc:
            raise FileRefused(f"cannot read: {exc.strerror or exc}") from None
    if len(data) > max_bytes:  # grew while we read
        raise FileRefused(f"is more than the {max_bytes} bytes a file of this kind may have")
    return data, st.st_mode


def read_text_file(path: str | Path, max_bytes: int = MAX_CONFIG_BYTES) -> str:
    """A regular UTF-8 text file's contents with universal newlines (as ``Path.read_text``);
    ``FileRefused`` or ``UnicodeDecodeError``."""
    data, _ = read_regular_file(path, max_bytes)
    return data.decode("utf-8").replace("\r\n", "\n").replace("\r", "\n")


def read_signing_key(path: str | Path) -> SigningKey:
    """Read a key file, refusing one that group or others may read (fix: ``chmod 600``)."""
    p = Path(path)
    try:
        data, mode = read_regular_file(p, MAX_KEY_BYTES)
    except FileRefused as exc:
        raise SigningKeyError(p, str(exc)) from None
    if mode & 0o077:
        raise SigningKeyError(p, f"is readable by group or others (mode {stat.S_IMODE(mode):04o}); "
                                 f"run 'chmod 600 {p}' so that only its owner can read it")
    try:
        return SigningKey.from_bytes(data)
    except ValueError as exc:
        raise SigningKeyError(p, str(exc)) from None


def read_density_grid(path: str | Path, origin_ned_m: ArrayLike | None = None,
                      cell_m: float | None = None) -> GridDensity:
    """Load a grid from ``.npz``, ``.npy`` or ``.csv`` (formats in the module docstring);
    raises ``GeometryError`` naming the file."""
    p = Path(path)
    suffix = p.suffix.lower()
    origin: ArrayLike | None = origin_ned_m
    cell: float | None = cell_m
    if suffix not in (".npz", ".npy", ".csv"):
        raise GeometryError(f"{p}: unknown grid file type {suffix!r} (.npz, .npy, .csv)")
    try:
        data, _ = read_regular_file(p, MAX_GRID_BYTES)
        if suffix == ".npz":
            with np.load(io.BytesIO(data)) as npz:
                values = np.array(npz["values"], dtype=np.float64)
                if origin is None and "origin_ned_m" in npz:
                    origin = np.array(npz["origin_ned_m"], dtype=np.float64)
                if cell is None and "cell_m" in npz:
                    cell = float(npz["cell_m"])
        elif suffix == ".npy":
            values = np.array(np.load(io.BytesIO(data)), dtype=np.float64)
        else:
            rows: list[list[float]] = []
            for line in data.decode("utf-8").splitlines():
                s = line.strip()
                if not s:
                    continue
                if s.startswith("#"):
                    key, _, val = s[1:].partition(":")
                    if key.strip() == "origin_ned_m" and origin is None:
                        origin = [float(x) for x in val.split(",")]
                    elif key.strip() == "cell_m" and cell is None:
                        cell = float(val)
                    continue
                rows.append([float(x) for x in s.split(",")])
            if not rows or len({len(r) for r in rows}) != 1:
                raise GeometryError(f"{p}: grid CSV rows must be non-empty and of equal length")
            values = np.array(rows)
    except (FileRefused, OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        if isinstance(exc, GeometryError):
            raise
        raise GeometryError(f"{p}: cannot read density grid: {exc}") from exc
    if origin is None or cell is None:
        raise GeometryError(f"{p}: grid origin_ned_m and cell_m are required")
    return GridDensity(origin, float(cell), values)
