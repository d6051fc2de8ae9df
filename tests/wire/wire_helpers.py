"""The generator of ``mavwire/_dialect_data.py`` from pymavlink's ardupilotmega dialect, and
pymavlink-built frames for the wire tests.

Run ``python tests/wire/wire_helpers.py`` (with the project's venv) after a pymavlink upgrade to
rewrite the table; ``test_wire_dialect`` fails until the committed table is the rendered one.
"""

from __future__ import annotations

import re
import struct
import sys
from pathlib import Path
from typing import Any

import pymavlink
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

ROOT = Path(__file__).resolve().parents[2]
TABLE_PATH = ROOT / "mavwire" / "_dialect_data.py"


def field_offset(cls: Any, name: str) -> int:
    """Byte offset of field ``name`` in ``cls``'s wire payload (-1: no such field), from its format."""
    if name not in cls.ordered_fieldnames:
        return -1
    tokens = re.findall(r"\d*[a-zA-Z?]", cls.unpacker.format.lstrip("<"))
    assert len(tokens) == len(cls.ordered_fieldnames), cls.msgname
    return struct.calcsize("<" + "".join(tokens[:cls.ordered_fieldnames.index(name)]))


def render() -> str:
    """The text of ``mavwire/_dialect_data.py`` for the installed pymavlink."""
    version = getattr(pymavlink, "__version__", None)
    if version is None:
        from importlib.metadata import version as dist_version
        version = dist_version("pymavlink")
    lines = [
        '"""Per-message wire facts of the MAVLink 2 ``ardupilotmega`` dialect (a superset of ``common``),',
        f"generated from pymavlink {version} by ``tests/wire/wire_helpers.py``: do not edit by hand; the",
        'tests check every entry against pymavlink."""',
        "",
        "DIALECT = \"ardupilotmega\"",
        f"GENERATED_FROM = \"pymavlink {version}\"",
        "",
        "MESSAGES: dict[int, tuple[int, int, int, int]] = {",
        "    # msg_id: (crc_extra, payload_len, target_system_ofs, target_component_ofs),  name",
        "    # payload_len: the whole payload with extensions; an offset of -1: the field is absent",
    ]
    for msg_id, cls in sorted(mavlink2.mavlink_map.items()):
        entry = (cls.crc_extra, cls.unpacker.size, field_offset(cls, "target_system"),
                 field_offset(cls, "target_component"))
        lines.append(f"    {msg_id}: ({entry[0]}, {entry[1]}, {entry[2]}, {entry[3]}),  # {cls.msgname}")
    lines.append("}")
    return "\n".join(lines) + "\n"


def default_message(cls: Any, **values: Any) -> Any:
    """A message of class ``cls`` with every field zero (empty strings, zero arrays) but ``values``."""
    args = []
    for name, ftype, length in zip(cls.fieldnames, cls.fieldtypes,
                                   [dict(zip(cls.ordered_fieldnames, cls.array_lengths))[n] for n in cls.fieldnames]):
        if name in values:
            args.append(values[name])
        elif ftype == "char":
            args.append(b"")
        elif length:
            args.append([0] * length)
        else:
            args.append(0)
    return cls(*args)


def pack(msg: Any, system_id: int = 1, component_id: int = 1, mavlink1: bool = False) -> bytes:
    """The frame pymavlink builds for ``msg`` from (system_id, component_id), sequence 0."""
    mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    return bytes(msg.pack(mav, force_mavlink1=mavlink1))


if __name__ == "__main__":
    TABLE_PATH.write_text(render())
    print(f"wrote {TABLE_PATH.relative_to(ROOT)} ({len(mavlink2.mavlink_map)} messages)", file=sys.stderr)
