"""The vehicle's dispatch tables, as assembled from the autopilot's, the telemetry's and its own."""

from __future__ import annotations

from vehicle_sim import gcs_services, telemetry, vehicle
from vehicle_sim.autopilot import commands, mission_protocol
from vehicle_sim.mavframe import mavlink as M
from vehicle_sim.protocol import ON_REQUEST_ONLY, STREAMABLE_MESSAGES

OWN_MESSAGES = {M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT}


def test_no_table_shadows_another() -> None:
    """Merged with ** a duplicate id would silently replace a handler: every id has one owner."""
    messages = [OWN_MESSAGES, set(commands.MESSAGES), set(telemetry.MESSAGES), set(mission_protocol.MESSAGES),
                set(gcs_services.MESSAGES)]
    assert sum(map(len, messages)) == len(set().union(*messages)) == len(vehicle._HANDLERS)
    cmds = [set(commands.COMMANDS), set(telemetry.COMMANDS), set(gcs_services.COMMANDS)]
    assert sum(map(len, cmds)) == len(set().union(*cmds)) == len(vehicle._COMMANDS)


def test_what_follows_an_ack_belongs_to_a_command() -> None:
    assert set(vehicle._AFTER_ACK) <= set(vehicle._COMMANDS)
    assert set(telemetry.AFTER_ACK) <= set(telemetry.COMMANDS)
    assert set(gcs_services.AFTER_ACK) <= set(gcs_services.COMMANDS)


def test_every_streamable_or_requestable_message_has_a_builder() -> None:
    assert set(telemetry._BUILDERS) == set(STREAMABLE_MESSAGES) | set(ON_REQUEST_ONLY)
