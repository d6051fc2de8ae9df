"""A minimal sans-I/O ground station for driving one `SimVehicle` with bytes, in virtual time.

Used by the core tests and handy in notebooks: messages are built with a pymavlink MAVLink 2
encoder (system 255, component 190 by default) and the vehicle's output is decoded with a pymavlink
parser, so both directions are real MAVLink frames.

    d = VehicleDriver(SimVehicle(VehicleParams()))
    d.command(400, 1)                       # arm
    d.run_until(5.0)
    d.last("GLOBAL_POSITION_INT").relative_alt
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable
from typing import Any

from vehicle_sim.mavframe import mavlink, new_parser
from vehicle_sim.vehicle import SimVehicle

__all__ = ["VehicleDriver"]


class VehicleDriver:
    """Feeds a vehicle MAVLink bytes at `now_s` and collects what it sends back, by message type."""

    def __init__(self, vehicle: SimVehicle, system_id: int = 255, component_id: int = 190,
                 dt_s: float = 0.05) -> None:
        self.vehicle = vehicle
        self.now_s = vehicle.time_s
        self.dt_s = dt_s
        self.enc = new_parser(system_id, component_id)
        self.rx = new_parser()
        self.frames: list[bytes] = []
        self.messages: list[Any] = []
        self.by_type: dict[str, list[Any]] = defaultdict(list)

    @property
    def target(self) -> int:
        return self.vehicle.system_id

    def send(self, msg: Any) -> bytes:
        """Pack a pymavlink message object and hand the bytes to the vehicle now."""
        data: bytes = msg.pack(self.enc)
        self.enc.seq = (self.enc.seq + 1) % 256
        self.vehicle.receive(data, self.now_s)
        return data

    def send_bytes(self, data: bytes) -> None:
        self.vehicle.receive(data, self.now_s)

    def command(self, command: int, *params: float, target_system: int | None = None,
                target_component: int = 1) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        ts = self.target if target_system is None else target_system
        self.send(self.enc.command_long_encode(ts, target_component, command, 0, *p))

    def velocity(self, vn: float, ve: float, vd: float, frame: int = mavlink.MAV_FRAME_LOCAL_NED,
                 type_mask: int = 0x0DC7, target_system: int | None = None) -> None:
        ts = self.target if target_system is None else target_system
        self.send(self.enc.set_position_target_local_ned_encode(
            int(self.now_s * 1000) & 0xFFFFFFFF, ts, 1, frame, type_mask,
            0.0, 0.0, 0.0, vn, ve, vd, 0.0, 0.0, 0.0, 0.0, 0.0))

    def position(self, n: float, e: float, d: float, frame: int = mavlink.MAV_FRAME_LOCAL_NED,
                 type_mask: int = 0x0DF8, vel: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 yaw_rad: float = 0.0) -> None:
        self.send(self.enc.set_position_target_local_ned_encode(
            int(self.now_s * 1000) & 0xFFFFFFFF, self.target, 1, frame, type_mask,
            n, e, d, vel[0], vel[1], vel[2], 0.0, 0.0, 0.0, yaw_rad, 0.0))

    def step(self) -> list[Any]:
        """Advance the vehicle by one dt_s and decode its frames."""
        self.now_s += self.dt_s
        return self._collect(self.vehicle.advance(self.now_s))

    def run_until(self, t_s: float, each_step: Callable[[VehicleDriver], None] | None = None) -> list[Any]:
        """Step to t_s (calling each_step before every step, e.g. to stream setpoints)."""
        out: list[Any] = []
        while self.now_s < t_s - 1e-9:
            if each_step is not None:
                each_step(self)
            out.extend(self.step())
        return out

    def run_for(self, duration_s: float, each_step: Callable[[VehicleDriver], None] | None = None) -> list[Any]:
        return self.run_until(self.now_s + duration_s, each_step)

    def _collect(self, frames: list[bytes]) -> list[Any]:
        out: list[Any] = []
        for f in frames:
            self.frames.append(f)
            for m in self.rx.parse_buffer(f) or []:
                out.append(m)
                self.messages.append(m)
                self.by_type[m.get_type()].append(m)
        return out

    def last(self, msg_type: str) -> Any:
        msgs = self.by_type.get(msg_type)
        if not msgs:
            raise LookupError(f"no {msg_type} received")
        return msgs[-1]

    def acks(self, command: int | None = None) -> list[tuple[int, int]]:
        """(command, result) of every COMMAND_ACK so far, optionally for one command."""
        return [(m.command, m.result) for m in self.by_type.get("COMMAND_ACK", [])
                if command is None or m.command == command]

    def texts(self) -> list[str]:
        return [m.text for m in self.by_type.get("STATUSTEXT", [])]
