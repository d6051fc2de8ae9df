"""A bench's second MAVLink link to one SITL instance (blocking, pymavlink): what a person at the
bench does by hand while the station flies, such as forcing the pack voltage (``SIM_BATT_VOLTAGE``)
or switching a mode from another ground station.

It sends as system ``BENCH_SYSTEM_ID`` and never a HEARTBEAT (a TIMESYNC request while it waits for
the first HEARTBEAT, so that a UDP autopilot hears it), so the autopilot's GCS-loss failsafe
(which counts heartbeats from ``SYSID_MYGCS`` only) keeps watching the station alone.
"""

from __future__ import annotations

import time
from typing import Any

from pymavlink import mavutil

from gcs.common.errors import LinkError
from gcs.config.connection import parse_connection

BENCH_SYSTEM_ID = 250
BENCH_COMPONENT_ID = 190
MAV_CMD_DO_SET_MODE = 176
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
RESEND_S = 1.0


class BenchLink:
    """The link to the autopilot with system id ``system_id`` at ``connection`` (a ``tcp:`` or
    ``udpout:`` string): connect (retrying until ``connect_timeout_s``), then wait for its HEARTBEAT."""

    def __init__(self, connection: str, system_id: int, connect_timeout_s: float = 60.0) -> None:
        spec = parse_connection(connection, "bench connection")
        if spec.kind not in ("tcp", "udpout"):
            raise LinkError(f"bench connection {connection}: tcp: or udpout: only")
        device = f"{spec.host}:{spec.port}" if spec.kind == "tcp" else f"udpout:{spec.host}:{spec.port}"
        self.system_id = system_id
        deadline = time.monotonic() + connect_timeout_s
        self.conn: Any = None
        while self.conn is None:
            try:
                self.conn = (mavutil.mavlink_connection(f"tcp:{device}", source_system=BENCH_SYSTEM_ID,
                                                        source_component=BENCH_COMPONENT_ID, retries=0)
                             if spec.kind == "tcp" else
                             mavutil.mavlink_connection(device, source_system=BENCH_SYSTEM_ID,
                                                        source_component=BENCH_COMPONENT_ID))
            except OSError as exc:
                if time.monotonic() > deadline:
                    raise LinkError(f"bench link {connection}: no connection in {connect_timeout_s:g} s: {exc}") from None
                time.sleep(0.5)  # the instance is still booting
        while self.recv(("HEARTBEAT",), RESEND_S) is None:
            if time.monotonic() > deadline:
                self.close()
                raise LinkError(f"bench link {connection}: no HEARTBEAT from system {system_id}")
            # a UDP autopilot answers only peers it has heard: a TIMESYNC request (both firmwares answer it)
            self.conn.mav.timesync_send(0, time.monotonic_ns())

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()
            self.conn = None

    def __enter__(self) -> BenchLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def recv(self, types: tuple[str, ...], timeout_s: float) -> Any:
        """The next message of one of ``types`` from the autopilot, or None after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            msg = self.conn.recv_match(type=list(types), blocking=True, timeout=min(left, 0.5))
            if msg is not None and msg.get_srcSystem() == self.system_id:
                return msg
        return None

    def drain(self) -> int:
        """Drop what has queued up on the link (a bench that looks now wants now); how many."""
        n = 0
        while self.conn.recv_match(blocking=False) is not None:
            n += 1
        return n

    def set_param(self, name: str, value: float, timeout_s: float = 10.0) -> float:
        """PARAM_SET until the autopilot's PARAM_VALUE of ``name`` says ``value``; the value it says."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.conn.mav.param_set_send(self.system_id, 1, name.encode(), float(value),
                                         mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
            resend = time.monotonic() + RESEND_S
            while (msg := self.recv(("PARAM_VALUE",), resend - time.monotonic())) is not None:
                if msg.param_id == name and abs(msg.param_value - value) <= 1e-4 * max(1.0, abs(value)):
                    return float(msg.param_value)
        raise LinkError(f"vehicle {self.system_id}: {name} = {value:g} not confirmed in {timeout_s:g} s")

    def get_param(self, name: str, timeout_s: float = 10.0) -> float:
        """PARAM_REQUEST_READ until its PARAM_VALUE arrives."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.conn.mav.param_request_read_send(self.system_id, 1, name.encode(), -1)
            resend = time.monotonic() + RESEND_S
            while (msg := self.recv(("PARAM_VALUE",), resend - time.monotonic())) is not None:
                if msg.param_id == name:
                    return float(msg.param_value)
        raise LinkError(f"vehicle {self.system_id}: no PARAM_VALUE of {name} in {timeout_s:g} s")

    def command(self, command: int, params: tuple[float, ...], timeout_s: float = 10.0) -> int:
        """COMMAND_LONG (resent with a growing confirmation) until its COMMAND_ACK; the ack's result."""
        p = (tuple(params) + (0.0,) * 7)[:7]
        deadline, confirmation = time.monotonic() + timeout_s, 0
        while time.monotonic() < deadline:
            self.conn.mav.command_long_send(self.system_id, 1, command, confirmation, *p)
            confirmation = min(confirmation + 1, 255)
            resend = time.monotonic() + RESEND_S
            while (msg := self.recv(("COMMAND_ACK",), resend - time.monotonic())) is not None:
                if msg.command == command:
                    return int(msg.result)
        raise LinkError(f"vehicle {self.system_id}: no COMMAND_ACK of command {command} in {timeout_s:g} s")

    def set_mode(self, custom_mode: int, timeout_s: float = 10.0) -> int:
        """MAV_CMD_DO_SET_MODE to the firmware's ``custom_mode``; the ack's result (0 accepted)."""
        return self.command(MAV_CMD_DO_SET_MODE, (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode), timeout_s)
