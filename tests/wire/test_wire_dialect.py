"""mavwire's per-message table against pymavlink's ardupilotmega definitions: the committed table is
the one the generator renders, every message pymavlink packs (MAVLink 2, and 1 where the id fits)
is a valid frame for ``check_v2``/``check_v1``, and the target_system / target_component offsets
are where pymavlink's own packing puts those fields, for every message that has them."""

from __future__ import annotations

from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from wire_helpers import TABLE_PATH, default_message, pack, render

import mavwire
from mavwire import (
    CRC_EXTRA,
    HEADER_LEN_V2,
    PAYLOAD_LEN,
    TARGET_COMPONENT_OFFSET,
    TARGET_SYSTEM_OFFSET,
    check_v1,
    check_v2,
)

CLASSES: list[Any] = [cls for _, cls in sorted(mavlink2.mavlink_map.items())]
TARGET_SYSTEM, TARGET_COMPONENT = 0x5A, 0xA5
"""Marker values: every other field is zero, so each is the only such byte of the payload."""


def test_committed_table_is_the_generated_one() -> None:
    assert TABLE_PATH.read_text() == render(), "run: python tests/wire/wire_helpers.py"


def test_table_has_every_message_with_its_crc_extra_and_length() -> None:
    assert set(CRC_EXTRA) == set(mavlink2.mavlink_map) == set(PAYLOAD_LEN)
    for cls in CLASSES:
        assert (CRC_EXTRA[cls.id], PAYLOAD_LEN[cls.id]) == (cls.crc_extra, cls.unpacker.size), cls.msgname
    assert mavwire.DIALECT == "ardupilotmega"


def test_every_message_pymavlink_packs_is_a_valid_frame() -> None:
    for cls in CLASSES:
        frame = pack(default_message(cls), system_id=9, component_id=3)
        assert check_v2(frame, 0) == (len(frame), None), cls.msgname
        assert check_v2(frame[:-1] + bytes((frame[-1] ^ 0x01,)), 0) == (len(frame), "bad_crc"), cls.msgname
        if cls.id < 256:
            v1 = pack(default_message(cls), mavlink1=True)
            assert check_v1(v1, 0) == (len(v1), None), cls.msgname


@pytest.mark.parametrize("cls", [c for c in CLASSES if "target_system" in c.fieldnames], ids=lambda c: c.msgname)
def test_target_offsets_are_where_pymavlink_packs_the_targets(cls: Any) -> None:
    values = {"target_system": TARGET_SYSTEM}
    if "target_component" in cls.fieldnames:
        values["target_component"] = TARGET_COMPONENT
    payload = pack(default_message(cls, **values))[HEADER_LEN_V2:-2]
    assert payload.count(TARGET_SYSTEM) == 1
    assert TARGET_SYSTEM_OFFSET[cls.id] == payload.index(TARGET_SYSTEM)
    if "target_component" in cls.fieldnames:
        assert payload.count(TARGET_COMPONENT) == 1
        assert TARGET_COMPONENT_OFFSET[cls.id] == payload.index(TARGET_COMPONENT)


def test_messages_without_targets_have_no_offsets() -> None:
    assert set(TARGET_SYSTEM_OFFSET) == {c.id for c in CLASSES if "target_system" in c.fieldnames}
    assert set(TARGET_COMPONENT_OFFSET) == {c.id for c in CLASSES if "target_component" in c.fieldnames}
