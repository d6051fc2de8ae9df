"""Codec + CommandTracker + StreamManager + Fleet against the bundled SimVehicle, in virtual time.

Real MAVLink bytes both ways, no sockets: the ground side's outbox goes to ``SimVehicle.receive``
and every frame ``SimVehicle.advance`` returns goes through the codec.
"""

from __future__ import annotations

import random
from collections.abc import Callable

import numpy as np
import pytest

from gcs.common.geo import GeoOrigin
from gcs.mavlink.autopilots import MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_NAV_TAKEOFF, AutopilotKind
from gcs.mavlink.codec import MavlinkCodec
from gcs.mavlink.commands import CommandHandle, CommandTracker
from gcs.mavlink.profiles import ARDUCOPTER_PROFILE, profile_for
from gcs.mavlink.streams import StreamManager, StreamMethod
from gcs.station.fleet import Fleet, FleetSnapshot
from vehicle_sim.faults import PERFECT_LINK, Direction, Faults, FaultyChannel
from vehicle_sim.params import VehicleParams
from vehicle_sim.vehicle import SimVehicle

DT_S = 0.05
RATES_HZ = {33: 10.0, 147: 2.0, 1: 1.0, 245: 1.0}
HOME = GeoOrigin(47.3977, 8.5456, 0.0)
SOURCE = ("sim", 1)


class GroundRig:
    """The ground side wired to one simulated vehicle, stepped in virtual time."""

    def __init__(self, personality: str, system_id: int = 3, seed: int = 11, faults: Faults = PERFECT_LINK,
                 garbage_prob: float = 0.0) -> None:
        self.vehicle = SimVehicle(VehicleParams(system_id=system_id, personality=personality,
                                                home_lat_deg=HOME.lat_deg, home_lon_deg=HOME.lon_deg), seed=seed)
        self.system_id = system_id
        self.codec = MavlinkCodec()
        self.tracker = CommandTracker(self.codec)
        self.streams = StreamManager(self.codec, self.tracker, rates_hz=RATES_HZ)
        self.fleet = Fleet([system_id], HOME)
        self.now_s = 0.0
        self.setpoint: tuple[float, float, float] | None = None
        self.received: dict[str, int] = {}
        self.up = FaultyChannel(faults, random.Random(seed + 1), Direction.UPLINK)
        self.down = FaultyChannel(faults, random.Random(seed + 2), Direction.DOWNLINK)
        self.garbage_prob = garbage_prob
        self.rng = random.Random(seed + 3)

    def step(self) -> None:
        self.now_s = round(self.now_s + DT_S, 6)
        for datagram in self.vehicle.advance(self.now_s):
            self.down.push(datagram, self.now_s)
        incoming = self.down.pop_ready(self.now_s)
        if self.rng.random() < self.garbage_prob:
            incoming.insert(0, self.rng.randbytes(self.rng.randrange(1, 80)))
        for datagram in incoming:
            for message in self.codec.decode(datagram):
                name = type(message).__name__
                self.received[name] = self.received.get(name, 0) + 1
                self.tracker.handle_message(message, self.now_s)
                if self.fleet.apply(message, SOURCE, self.now_s):
                    self.streams.handle_message(message, self.now_s)
        self.fleet.watchdog(self.now_s)
        self.tracker.poll(self.now_s)
        self.streams.poll(self.now_s)
        out = [data for _, data in self.tracker.take_outbox() + self.streams.take_outbox()]
        if round(self.now_s / DT_S) % 20 == 0:
            out.append(self.codec.encode_heartbeat())
        if self.setpoint is not None and round(self.now_s / DT_S) % 2 == 0:  # 10 Hz setpoints
            out.append(self.codec.encode_velocity_setpoint(self.system_id, self.setpoint, int(self.now_s * 1000)))
        for data in out:
            self.up.push(data, self.now_s)
        for data in self.up.pop_ready(self.now_s):
            self.vehicle.receive(data, self.now_s)

    def run_until(self, done: Callable[[], bool], timeout_s: float) -> None:
        end_s = self.now_s + timeout_s
        while not done():
            assert self.now_s < end_s, f"condition not met within {timeout_s} s"
            self.step()

    def command(self, command_id: int, params: tuple[float, ...], timeout_s: float = 15.0) -> CommandHandle:
        handle = self.tracker.submit(self.system_id, command_id, params, self.now_s)
        self.run_until(lambda: handle.done, timeout_s)
        handle.raise_for_error()
        return handle

    def snap(self) -> FleetSnapshot:
        return self.fleet.snapshot(self.now_s)


@pytest.mark.parametrize("personality", ["arducopter", "px4"])
def test_streams_voltage_position_then_flight(personality: str) -> None:
    rig = GroundRig(personality)
    rig.run_until(lambda: bool(rig.snap().has_position[0]) and np.isfinite(rig.snap().voltages_v[0]), 10.0)
    rig.run_until(lambda: rig.now_s > 6.0, 10.0)
    snap = rig.snap()
    kind = AutopilotKind(personality)
    assert snap.autopilot_kinds == (kind,)
    assert snap.alive[0] and not snap.armed[0] and snap.landed[0]
    assert rig.streams.method(rig.system_id) is StreamMethod.MESSAGE_INTERVAL
    assert 10.0 < snap.voltages_v[0] < 12.8
    np.testing.assert_allclose(snap.positions_ned_m[0], [0.0, 0.0], atol=0.5)  # boots at home
    assert snap.position_age_s[0] < 0.5 and snap.voltage_age_s[0] < 1.5
    assert snap.vehicle_time_s[0] == pytest.approx(rig.now_s, abs=0.3)
    n_gpi = rig.received["GlobalPosition"]
    rig.run_until(lambda: rig.now_s > 8.0, 3.0)
    assert 15 <= rig.received["GlobalPosition"] - n_gpi <= 25  # about 10 Hz as requested

    profile = profile_for(kind)
    if kind is AutopilotKind.PX4:
        # PX4: setpoints stream before the switch to OFFBOARD; climb in OFFBOARD with vz < 0.
        rig.command(MAV_CMD_COMPONENT_ARM_DISARM, profile.arm_params(True))
        rig.setpoint = (0.0, 0.0, -1.0)
        rig.run_until(lambda: rig.now_s > 9.0, 2.0)
        handle = rig.tracker.submit_set_mode(rig.system_id, profile, "OFFBOARD", rig.now_s)
        rig.run_until(lambda: handle.done, 5.0)
        handle.raise_for_error()
        rig.run_until(lambda: rig.snap().altitude_m[0] > 2.0, 10.0)
    else:
        handle = rig.tracker.submit_set_mode(rig.system_id, profile, "GUIDED", rig.now_s)
        rig.run_until(lambda: handle.done, 5.0)
        handle.raise_for_error()
        rig.command(MAV_CMD_COMPONENT_ARM_DISARM, profile.arm_params(True))
        takeoff = rig.command(MAV_CMD_NAV_TAKEOFF, profile.takeoff_params(2.5))
        assert takeoff.accepted
        rig.run_until(lambda: rig.snap().altitude_m[0] > 2.3, 15.0)
    rig.setpoint = (1.0, 0.0, 0.0)
    start = rig.snap().positions_ned_m[0].copy()
    t_start = rig.now_s
    rig.run_until(lambda: rig.now_s > t_start + 4.0, 5.0)
    snap = rig.snap()
    assert snap.armed[0] and not snap.landed[0]
    assert snap.mode_names[0] == profile.guided_mode
    moved = snap.positions_ned_m[0] - start
    assert 2.5 < moved[0] < 4.5 and abs(moved[1]) < 0.5  # about 1 m/s north for 4 s
    assert snap.vel_ned_m_s[0, 0] == pytest.approx(1.0, abs=0.2)
    assert snap.voltage_slopes_v_s[0] < 0.0  # the pack drains in flight
    assert rig.codec.counters["bad_crc"] == 0 and rig.fleet.counters["roaming_rejected"] == 0


def test_denied_command_and_lost_vehicle_back() -> None:
    rig = GroundRig("arducopter")
    rig.run_until(lambda: rig.now_s > 3.0, 5.0)
    # takeoff while disarmed is refused: a typed error naming the command and the vehicle
    handle = rig.tracker.submit(rig.system_id, MAV_CMD_NAV_TAKEOFF, ARDUCOPTER_PROFILE.takeoff_params(2.0), rig.now_s)
    rig.run_until(lambda: handle.done, 5.0)
    assert handle.error is not None and "MAV_CMD_NAV_TAKEOFF" in str(handle.error) and "vehicle 3" in str(handle.error)
    # the vehicle goes silent (its output is dropped) and comes back on its own
    silent_until = rig.now_s + 5.0
    while rig.now_s < silent_until:
        rig.now_s = round(rig.now_s + DT_S, 6)
        rig.vehicle.advance(rig.now_s)
        rig.fleet.watchdog(rig.now_s)
    assert not rig.snap().alive[0]
    rig.run_until(lambda: bool(rig.snap().alive[0]), 3.0)
    kinds = [e.kind for e in rig.fleet.take_events()]
    assert "lost" in kinds and kinds[-1] == "back"
    assert rig.streams.counters["heartbeat_returned"] == 1


def test_lossy_link_with_garbage_still_flies() -> None:
    faults = Faults(loss_prob=0.3, duplicate_prob=0.05, reorder_prob=0.05, delay_s=0.02, jitter_s=0.03)
    rig = GroundRig("arducopter", faults=faults, garbage_prob=0.2)
    rig.run_until(lambda: rig.now_s > 10.0, 12.0)
    snap = rig.snap()
    assert snap.alive[0] and snap.has_position[0] and np.isfinite(snap.voltages_v[0])
    profile = ARDUCOPTER_PROFILE
    handle = rig.tracker.submit_set_mode(rig.system_id, profile, "GUIDED", rig.now_s, retries=8)
    rig.run_until(lambda: handle.done, 15.0)
    handle.raise_for_error()
    arm = rig.tracker.submit(rig.system_id, MAV_CMD_COMPONENT_ARM_DISARM, profile.arm_params(True), rig.now_s, retries=8)
    rig.run_until(lambda: arm.done, 15.0)
    arm.raise_for_error()
    rig.run_until(lambda: bool(rig.snap().armed[0]), 3.0)  # the heartbeat confirms it
    assert rig.tracker.counters["retries"] > 0  # 30 % loss each way: some commands needed a resend
    assert rig.codec.counters["not_mavlink"] + rig.codec.counters["bad_crc"] + rig.codec.counters["truncated"] > 0
    assert rig.down.counters.dropped > 0 and rig.up.counters.dropped > 0
