"""A fleet system id spoken from another address: ignored and logged unless link.allow_roaming."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest
import yaml
from fault_helpers import CONFIG_DIR, demo_cfg
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.common.errors import ConfigError
from gcs.config.loader import parse_config
from gcs.station.ground_station import GroundStation


def _heartbeat(system_id: int) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=1)
    return mav.heartbeat_encode(2, 3, 0, 4, 3, 3).pack(mav)


def _bind(station: GroundStation, source: tuple[str, int], t_s: float = 0.0) -> None:
    """A consistent stream from ``source`` (2 heartbeats, positions between): it earns slot 1."""
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    station.handle_bytes(_heartbeat(1), source, t_s)
    for i in range(5):
        position = mav.global_position_int_encode(i, 473977000, 85456000, 0, 0, 0, 0, 0, 0).pack(mav)
        station.handle_bytes(position, source, t_s + 0.1 * (i + 1))
    station.handle_bytes(_heartbeat(1), source, t_s + 1.0)
    assert station.route(1) == source


def _station(allow_roaming: bool) -> GroundStation:
    cfg = demo_cfg()
    return GroundStation(dataclasses.replace(cfg, link=dataclasses.replace(cfg.link, allow_roaming=allow_roaming)))


def test_a_spoofed_source_is_ignored_and_logged_once_a_second() -> None:
    station = _station(False)
    home, spoofer = ("127.0.0.1", 5001), ("10.0.0.9", 6000)
    _bind(station, home)
    station.take_events()
    for i in range(500):  # a flood from the spoofer
        station.handle_bytes(_heartbeat(1), spoofer, 1.5 + i * 0.001)
    station.tick(2.0)
    events = [e for e in station.take_events() if e["event"] == "link_roaming_rejected"]
    assert len(events) == 1 and events[0]["system_id"] == 1 and "10.0.0.9" in events[0]["detail"]
    # every one counted: rejected on its source, or dropped on its header once over the budget
    over_budget = station.gate.counters["stranger_over_budget"]
    assert station.fleet.counters["roaming_rejected_messages"] + over_budget == 500
    assert over_budget < 50
    assert station.route(1) == home
    station.handle_bytes(_heartbeat(1), spoofer, 3.0)
    station.tick(3.1)
    assert len([e for e in station.take_events() if e["event"] == "link_roaming_rejected"]) == 1


def test_allow_roaming_rebinds_the_vehicle_to_its_new_address() -> None:
    station = _station(True)
    station.handle_bytes(_heartbeat(1), ("127.0.0.1", 5001), 0.0)
    station.handle_bytes(_heartbeat(1), ("127.0.0.1", 5002), 0.5)
    assert station.route(1) == ("127.0.0.1", 5002)
    assert station.fleet.counters["roaming_rejected_messages"] == 0


def _doc(**link: Any) -> dict[str, Any]:
    doc = yaml.safe_load((CONFIG_DIR / "demo-3.yaml").read_text())
    doc["link"].update(link)
    return doc


def test_allow_roaming_is_parsed_and_validated() -> None:
    assert parse_config(_doc(), CONFIG_DIR).link.allow_roaming is False
    assert parse_config(_doc(allow_roaming=True), CONFIG_DIR).link.allow_roaming is True
    for bad in ("yes", 1, None, [True]):
        with pytest.raises(ConfigError, match=r"^link\.allow_roaming: expected true or false"):
            parse_config(_doc(allow_roaming=bad), Path(CONFIG_DIR))
