"""Test helpers: vehicle-side MAVLink encoders built with pymavlink (srcSystem = vehicle id)."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

ARDUPILOT, PX4 = 3, 12
MAV_TYPE_QUADROTOR = 2


class VehicleEncoder:
    """Encodes the messages a vehicle would send, as wire bytes."""

    def __init__(self, system_id: int, component_id: int = 1) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)

    def pack(self, msg: Any) -> bytes:
        return bytes(msg.pack(self.mav))

    def heartbeat(self, custom_mode: int = 4, armed: bool = False, autopilot: int = ARDUPILOT,
                  vehicle_type: int = MAV_TYPE_QUADROTOR) -> bytes:
        base_mode = 1 | (128 if armed else 0)
        return self.pack(self.mav.heartbeat_encode(vehicle_type, autopilot, base_mode, custom_mode, 4))

    def battery(self, voltages_mv: list[int], voltages_ext_mv: list[int] | None = None,
                current_ca: int = -1, remaining_pct: int = -1, battery_id: int = 0) -> bytes:
        cells = list(voltages_mv) + [65535] * (10 - len(voltages_mv))
        ext = list(voltages_ext_mv or []) + [0] * (4 - len(voltages_ext_mv or []))
        return self.pack(self.mav.battery_status_encode(
            battery_id, 0, 0, 2500, cells, current_ca, -1, -1, remaining_pct, 0, 0, ext))

    def sys_status(self, voltage_mv: int, current_ca: int = -1, remaining_pct: int = -1) -> bytes:
        return self.pack(self.mav.sys_status_encode(0, 0, 0, 0, voltage_mv, current_ca, remaining_pct,
                                                    0, 0, 0, 0, 0, 0))

    def global_position(self, time_boot_ms: int, lat_deg: float, lon_deg: float, alt_m: float = 500.0,
                        relative_alt_m: float = 2.0, vel_cm_s: tuple[int, int, int] = (0, 0, 0)) -> bytes:
        return self.pack(self.mav.global_position_int_encode(
            time_boot_ms, round(lat_deg * 1e7), round(lon_deg * 1e7), round(alt_m * 1000),
            round(relative_alt_m * 1000), *vel_cm_s, 65535))

    def local_position(self, time_boot_ms: int, pos: tuple[float, float, float],
                       vel: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> bytes:
        return self.pack(self.mav.local_position_ned_encode(time_boot_ms, *pos, *vel))

    def ack(self, command: int, result: int, target_system: int = 255, progress: int = 0) -> bytes:
        return self.pack(self.mav.command_ack_encode(command, result, progress, 0, target_system, 190))

    def extended_sys_state(self, landed_state: int) -> bytes:
        return self.pack(self.mav.extended_sys_state_encode(0, landed_state))

    def statustext(self, text: str, severity: int = 6) -> bytes:
        return self.pack(self.mav.statustext_encode(severity, text.encode()))


def ground_decoder() -> mavlink2.MAVLink:
    """A plain pymavlink parser, to read what the ground side sends."""
    return mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)


def parse(data: bytes) -> Any:
    """Parse one frame with pymavlink (independent of our codec)."""
    msgs = ground_decoder().parse_buffer(data)
    assert msgs is not None and len(msgs) == 1, msgs
    return msgs[0]
