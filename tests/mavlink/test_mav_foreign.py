"""Messages the firmwares send that pymavlink's dialect lacks (``mavwire.foreign``): their wire
facts against pymavlink's own generator, a valid frame kept as a frame of an unknown id (not a
drop), a broken one still counted as garbage, and PX4's EVENT decoded."""

from __future__ import annotations

from pathlib import Path

import pytest
from pymavlink.generator import mavparse

from gcs.mavlink.codec import MavlinkCodec
from gcs.mavlink.messages import AutopilotEvent, OtherMessage
from mavwire import foreign
from vehicle_sim.mavframe import FrameEncoder

_FIELDS = {  # mavlink/mavlink common.xml / development.xml, in declaration order
    8: ("LINK_NODE_STATUS", [("uint64_t", "timestamp"), ("uint8_t", "tx_buf"), ("uint8_t", "rx_buf"),
                             ("uint32_t", "tx_rate"), ("uint32_t", "rx_rate"), ("uint16_t", "rx_parse_err"),
                             ("uint16_t", "tx_overflows"), ("uint16_t", "rx_overflows"),
                             ("uint32_t", "messages_sent"), ("uint32_t", "messages_received"),
                             ("uint32_t", "messages_lost")]),
    300: ("PROTOCOL_VERSION", [("uint16_t", "version"), ("uint16_t", "min_version"), ("uint16_t", "max_version"),
                               ("uint8_t[8]", "spec_version_hash"), ("uint8_t[8]", "library_version_hash")]),
    380: ("TIME_ESTIMATE_TO_TARGET", [("int32_t", n) for n in ("safe_return", "land", "mission_next_item",
                                                                "mission_end", "commanded_action")]),
    410: ("EVENT", [("uint8_t", "destination_component"), ("uint8_t", "destination_system"), ("uint32_t", "id"),
                    ("uint32_t", "event_time_boot_ms"), ("uint16_t", "sequence"), ("uint8_t", "log_levels"),
                    ("uint8_t[40]", "arguments")]),
    411: ("CURRENT_EVENT_SEQUENCE", [("uint16_t", "sequence"), ("uint8_t", "flags")]),
    412: ("REQUEST_EVENT", [("uint8_t", "target_system"), ("uint8_t", "target_component"),
                            ("uint16_t", "first_sequence"), ("uint16_t", "last_sequence")]),
    413: ("RESPONSE_EVENT_ERROR", [("uint8_t", "target_system"), ("uint8_t", "target_component"),
                                   ("uint16_t", "sequence"), ("uint16_t", "sequence_oldest_available"),
                                   ("uint8_t", "reason")]),
}


def test_crc_extra_and_lengths_match_pymavlinks_generator(tmp_path: Path) -> None:
    body = "".join(
        f'<message id="{mid}" name="{name}"><description>x</description>'
        + "".join(f'<field type="{t}" name="{n}">x</field>' for t, n in fields) + "</message>"
        for mid, (name, fields) in _FIELDS.items())
    xml = tmp_path / "foreign.xml"
    xml.write_text(f'<?xml version="1.0"?><mavlink><version>3</version><messages>{body}</messages></mavlink>')
    parsed = {m.id: (m.crc_extra, m.wire_length, m.name) for m in mavparse.MAVXML(str(xml), "2.0").message}
    assert parsed == foreign.FOREIGN_MESSAGES
    assert foreign.FOREIGN_MESSAGES[410][:2] == (160, 53)   # MAVLINK_MSG_ID_EVENT_CRC / _LEN of the C headers


def _event_frame(seq: int = 1) -> bytes:
    payload = foreign.encode_event_payload(0x01ABCDEF, 1234, seq, 0x33, b"\x07\x00")
    return FrameEncoder(3, 1).encode_payload(410, payload, foreign.FOREIGN_CRC_EXTRA_BYTE[410])


def test_a_valid_event_is_decoded_and_counted_as_an_unknown_id_not_a_drop() -> None:
    codec = MavlinkCodec()
    link_node = FrameEncoder(3, 1).encode_payload(8, bytes(36), foreign.FOREIGN_CRC_EXTRA_BYTE[8])
    (event,) = codec.decode(_event_frame())
    assert event == AutopilotEvent(3, 1, 0x01ABCDEF, 1234, 1, 3, b"\x07" + bytes(39))
    (other,) = codec.decode(link_node)
    assert other == OtherMessage(3, 1, 8, "LINK_NODE_STATUS")
    assert codec.unknown_ids == {410: 1, 8: 1} and set(codec.counters) == {"frames"}


@pytest.mark.parametrize("damage", ["crc", "length"])
def test_a_broken_foreign_frame_is_still_garbage(damage: str) -> None:
    codec = MavlinkCodec()
    raw = bytearray(_event_frame())
    if damage == "crc":
        raw[-1] ^= 0xFF
    else:   # a payload longer than EVENT's 53 bytes, with a checksum that matches it
        long_payload = foreign.encode_event_payload(1, 2, 3, 4) + b"\x01\x02"
        raw = bytearray(FrameEncoder(3, 1).encode_payload(410, long_payload, foreign.FOREIGN_CRC_EXTRA_BYTE[410]))
    assert codec.decode(bytes(raw)) == []
    assert codec.counters[{"crc": "bad_crc", "length": "bad_length"}[damage]] == 1 and not codec.unknown_ids
