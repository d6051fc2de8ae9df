"""One connection-string grammar (``gcs.config.connection``) for the config validator and the link:
what the validator accepts the link opens, what the link would refuse the validator refuses first,
with an error naming the field."""

from __future__ import annotations

import asyncio
import termios
from typing import Any

import pytest
from mission_helpers import CONFIG_DIR, demo_mapping

from gcs.common.errors import ConfigError
from gcs.config.checks import check_connection
from gcs.config.connection import BAUDS, ConnectionSpec, parse_connection
from gcs.config.loader import parse_config
from gcs.edge import link

# The three strings that passed validation and were then refused by the link (issue 10).
ONCE_ACCEPTED = [
    ("udpbcast:192.168.1.255:14550", r"unknown kind 'udpbcast'"),
    ("/dev/ttyUSB0,12345", r"unsupported baud rate 12345"),
    ("udpout:127.0.0.1:0", r"udpout needs the peer's port, not 0"),
]


@pytest.mark.parametrize(("conn", "match"), ONCE_ACCEPTED)
@pytest.mark.parametrize("where", ["link.connection", "vehicles.1.connection"])
def test_validator_refuses_what_the_link_cannot_open(conn: str, match: str, where: str) -> None:
    data = demo_mapping()
    if where == "link.connection":
        data["link"]["connection"] = conn
    else:
        data["vehicles"][1]["connection"] = conn
    with pytest.raises(ConfigError, match=match) as info:
        parse_config(data, CONFIG_DIR)
    assert info.value.field == {"link.connection": "link.connection",
                                "vehicles.1.connection": "vehicles[1].connection"}[where]


@pytest.mark.parametrize(("conn", "match"), ONCE_ACCEPTED)
def test_link_refuses_them_with_the_same_words(conn: str, match: str) -> None:
    async def scenario() -> None:
        with pytest.raises(ConfigError, match=match):
            await link.open_endpoint(0, conn, lambda d, s: None)

    asyncio.run(scenario())


ACCEPTED: list[tuple[str, ConnectionSpec]] = [
    ("udpin:0.0.0.0:14550", ConnectionSpec("udpin", "0.0.0.0", 14550)),
    ("udpin:127.0.0.1:0", ConnectionSpec("udpin", "127.0.0.1", 0)),
    ("udp:127.0.0.1:14550", ConnectionSpec("udpin", "127.0.0.1", 14550)),
    ("udpout:10.0.0.2:14555", ConnectionSpec("udpout", "10.0.0.2", 14555)),
    ("tcp:sitl-host.local:5760", ConnectionSpec("tcp", "sitl-host.local", 5760)),
    ("tcpin:0.0.0.0:0", ConnectionSpec("tcpin", "0.0.0.0", 0)),
    ("tcpin:0.0.0.0:65535", ConnectionSpec("tcpin", "0.0.0.0", 65535)),
    ("/dev/ttyAMA0", ConnectionSpec("serial", device="/dev/ttyAMA0", baud=115200)),
    ("/dev/serial/by-id/usb-3DR_0,57600", ConnectionSpec("serial", device="/dev/serial/by-id/usb-3DR_0", baud=57600)),
    ("/dev/ttyACM0:921600", ConnectionSpec("serial", device="/dev/ttyACM0", baud=921600)),
] + [(f"/dev/ttyUSB0,{b}", ConnectionSpec("serial", device="/dev/ttyUSB0", baud=b)) for b in BAUDS]


@pytest.mark.parametrize(("conn", "spec"), ACCEPTED, ids=[c for c, _ in ACCEPTED])
def test_accepted_forms_parse_the_same_for_both(conn: str, spec: ConnectionSpec) -> None:
    assert check_connection(conn, "link.connection") == conn
    assert parse_connection(conn) == spec
    assert parse_connection(str(spec)) == spec  # the canonical form reads back


def test_every_accepted_baud_has_a_termios_speed() -> None:
    """The link sets the speed with ``termios.B<baud>``: the grammar accepts no other."""
    assert all(isinstance(getattr(termios, f"B{b}", None), int) for b in BAUDS)
    assert 115200 in BAUDS


@pytest.mark.parametrize(("value", "match"), [
    ("udpin:0.0.0.0", r"expected a pymavlink connection string"),
    ("udp://127.0.0.1:14550", r"expected a pymavlink connection string"),
    (" udpin:0.0.0.0:14550", r"expected a pymavlink connection string"),
    ("udpin::14550", r"expected a pymavlink connection string"),
    ("udpin:0.0.0.0:70000", r"port 70000 is out of range 0-65535"),
    ("udpin:0.0.0.0:" + "9" * 5000, r"expected a pymavlink connection string"),
    ("tcp:127.0.0.1:0", r"tcp needs the peer's port"),
    ("serial:/dev/ttyUSB0:57600", r"expected"),
    ("/dev/ttyUSB0,0", r"unsupported baud rate 0"),
    ("COM3", r"Windows COM ports are not supported"),
    ("COM3,57600", r"Windows COM ports are not supported"),
    (14550, r"expected a pymavlink connection string .*, got an integer"),
    (None, r"got null"),
])
def test_refused_forms_name_the_field(value: Any, match: str) -> None:
    with pytest.raises(ConfigError, match=match) as info:
        check_connection(value, "vehicles[2].connection")
    assert info.value.field == "vehicles[2].connection"
    assert len(str(info.value)) < 400


def test_link_uses_the_config_grammar() -> None:
    assert link.parse_connection is parse_connection and link.ConnectionSpec is ConnectionSpec
