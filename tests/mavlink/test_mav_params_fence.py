"""The parameter client and the fence upload client, pure: encodings against the simulator's own
firmware tables, the state machines byte by byte against a SimVehicle, the polygon in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import Polygon

from gcs.mavlink.codec import MavlinkCodec
from gcs.mavlink.fence import FenceUploader, UploadState, fence_polygon_ned_m
from gcs.mavlink.params import ParamClient, ParamOutcome
from gcs.mavlink.profiles import ARDUCOPTER_PROFILE, PX4_PROFILE, AutopilotProfile
from vehicle_sim.autopilot.personality import ARDUCOPTER, PX4, Personality
from vehicle_sim.params import VehicleParams
from vehicle_sim.vehicle import SimVehicle

CASES = [(ARDUCOPTER_PROFILE, ARDUCOPTER, "arducopter"), (PX4_PROFILE, PX4, "px4")]


@pytest.mark.parametrize(("profile", "personality", "_name"), CASES)
def test_encodings_match_the_firmware_tables(profile: AutopilotProfile, personality: Personality, _name: str) -> None:
    enc = profile.param_encoding
    for name, mav_type in enc.types.items():
        spec = personality.spec(name)
        assert spec is not None and spec.mav_type == mav_type, name
        for value in (0.0, 1.0, 2.0, 5.0, 9.9, 100.0):
            if spec.integer and value != round(value):
                continue
            wire = enc.encode(name, value)
            assert personality.decode_param(spec, wire) * spec.scale == pytest.approx(value, rel=1e-6)
            theirs = personality.encode_param(spec, value / spec.scale)
            assert enc.decode(name, theirs) == pytest.approx(value, rel=1e-6)
    assert enc.bytewise_ints == personality.bytewise_int_params


def _pump(client: ParamClient | FenceUploader, codec: MavlinkCodec, vehicle: SimVehicle, t0: float, t1: float,
          drop_up: int = 0) -> None:
    """Move bytes both ways between a client and one vehicle from t0 to t1 (0.05 s steps)."""
    t = t0
    dropped = 0
    while t < t1 - 1e-9:
        t += 0.05
        for _, data in client.take_outbox():
            if dropped < drop_up:
                dropped += 1
                continue
            vehicle.receive(data, t)
        for datagram in vehicle.advance(t):
            for msg in codec.decode(datagram):
                client.handle_message(msg, t)
        client.poll(t)


@pytest.mark.parametrize(("profile", "_personality", "name"), CASES)
def test_ensure_sets_and_verifies_and_survives_lost_requests(profile: AutopilotProfile, _personality: Personality,
                                                             name: str) -> None:
    vehicle = SimVehicle(VehicleParams(system_id=7, personality=name))
    codec = MavlinkCodec()
    client = ParamClient(codec, {7: profile.param_encoding}, timeout_s=0.5, retries=3)
    param = "FS_GCS_ENABLE" if name == "arducopter" else "NAV_DLL_ACT"
    job = client.ensure(7, param, 5.0 if name == "arducopter" else 3.0, 0.0)
    _pump(client, codec, vehicle, 0.0, 4.0, drop_up=2)
    assert job.outcome is ParamOutcome.VERIFIED and job.initial_value == 0.0 and job.attempts == 1
    assert vehicle.autopilot.settings["gcs_failsafe"] == (5.0 if name == "arducopter" else 3.0)


def test_ensure_reports_a_mismatch_and_a_timeout() -> None:
    vehicle = SimVehicle(VehicleParams(system_id=7, personality="px4"))
    vehicle.autopilot.fixed_settings.update(vehicle.autopilot.settings)  # keeps every value
    codec = MavlinkCodec()
    client = ParamClient(codec, {7: PX4_PROFILE.param_encoding, 8: PX4_PROFILE.param_encoding},
                         timeout_s=0.5, retries=2)
    job = client.ensure(7, "COM_DL_LOSS_T", 5.0, 0.0)
    lost = client.read(8, "GF_ACTION", 0.0)  # nobody answers for system 8
    _pump(client, codec, vehicle, 0.0, 3.0)
    assert (job.outcome, job.wanted, job.read_value) == (ParamOutcome.MISMATCH, 5.0, 10.0)  # PX4's default
    assert lost.outcome is ParamOutcome.TIMEOUT and lost.attempts == 3
    with pytest.raises(KeyError, match="FS_GCS_ENABLE"):
        client.ensure(7, "FS_GCS_ENABLE", 1.0, 0.0)


def test_a_stale_read_back_does_not_make_a_mismatch() -> None:
    """The PARAM_SET overtaken by the read-back (a reordering link) and the first answer duplicated
    late: the old value comes back twice after the set, and the job still ends VERIFIED, with the
    value on the vehicle (it is set again); a vehicle that keeps its old value is a MISMATCH."""
    vehicle = SimVehicle(VehicleParams(system_id=7, personality="arducopter"))
    codec = MavlinkCodec()
    client = ParamClient(codec, {7: ARDUCOPTER_PROFILE.param_encoding}, timeout_s=0.5, retries=3)
    job = client.ensure(7, "FS_GCS_TIMEOUT", 20.0, 0.0)
    t, held, stale = 0.0, [], []
    while t < 3.0 and not job.done:
        t += 0.05
        for _, data in client.take_outbox():
            if job.stage == "set" and job.attempts == 1 and not held:
                held.append(data)  # the first PARAM_SET is overtaken by the read-back
                continue
            vehicle.receive(data, t)
        if held and job.stage == "verify" and held[0] is not None:
            vehicle.receive(held[0], t)  # ... and lands after it
            held[0] = None
        for datagram in vehicle.advance(t):
            for msg in codec.decode(datagram):
                if msg.__class__.__name__ == "ParamValue" and not stale:
                    stale.append(msg)  # the first answer (the old value), duplicated ...
                client.handle_message(msg, t)
        if stale and job.stage == "verify":
            client.handle_message(stale[0], t)  # ... arrives again after the set
        client.poll(t)
    assert job.outcome is ParamOutcome.VERIFIED and job.initial_value == 5.0, (job.outcome, job.read_value)
    assert vehicle.autopilot.settings["gcs_timeout_s"] == 20.0

    stubborn = SimVehicle(VehicleParams(system_id=7, personality="arducopter"))
    stubborn.autopilot.fixed_settings.update(stubborn.autopilot.settings)  # keeps every value
    sets = []
    client = ParamClient(codec, {7: ARDUCOPTER_PROFILE.param_encoding}, timeout_s=0.5, retries=3)
    job = client.ensure(7, "FS_GCS_TIMEOUT", 20.0, 0.0)
    t = 0.0
    while t < 5.0 and not job.done:
        t += 0.05
        for _, data in client.take_outbox():
            sets.append(job.stage)
            stubborn.receive(data, t)
        for datagram in stubborn.advance(t):
            for msg in codec.decode(datagram):
                client.handle_message(msg, t)
        client.poll(t)
    assert job.outcome is ParamOutcome.MISMATCH and job.read_value == 5.0
    assert sets.count("set") == 3  # set and read back three times before it is called a mismatch


@pytest.mark.parametrize("name", ["arducopter", "px4"])
def test_fence_upload_is_stored_by_the_vehicle(name: str) -> None:
    vehicle = SimVehicle(VehicleParams(system_id=4, personality=name))
    codec = MavlinkCodec()
    up = FenceUploader(codec, timeout_s=0.5)
    verts = [(473977000, 85456000), (473978000, 85456000), (473978000, 85458000), (473977000, 85458000)]
    job = up.start(4, verts, 0.0)
    _pump(up, codec, vehicle, 0.0, 5.0, drop_up=1)
    assert job.state is UploadState.DONE, job.reason
    stored = vehicle.missions.plans[1]  # MAV_MISSION_TYPE_FENCE
    assert [(it.x, it.y, it.command, it.param1) for it in stored] == [(a, b, 5001, 4.0) for a, b in verts]


def test_fence_polygon_is_the_hull_grown_by_the_margin() -> None:
    rect = [(0.0, 0.0), (0.0, 4.0), (3.0, 4.0), (3.0, 0.0), (1.0, 2.0)]  # an inner point is not a vertex
    ring = fence_polygon_ned_m(rect, 2.0)
    assert len(ring) == 4
    assert Polygon(ring).area == pytest.approx((3.0 + 4.0) * (4.0 + 4.0))
    assert sorted(map(tuple, np.round(ring, 9))) == [(-2.0, -2.0), (-2.0, 6.0), (5.0, -2.0), (5.0, 6.0)]
    assert Polygon(ring).exterior.is_ccw
    rng = np.random.default_rng(11)
    pts = rng.uniform(-10, 10, size=(12, 2))
    grown = Polygon(fence_polygon_ned_m(pts, 1.5))
    hull = Polygon(pts).convex_hull
    # every edge moved out by exactly the margin: the area grows by perimeter * m at least
    assert grown.area >= hull.area + hull.length * 1.5 - 1e-9
    assert all(grown.exterior.distance(hull.exterior.interpolate(s)) == pytest.approx(1.5, abs=1e-6)
               for s in np.linspace(0, hull.length, 7)[1:-1] if not math.isclose(s, 0.0))
    with pytest.raises(ValueError, match="span an area"):
        fence_polygon_ned_m([(0, 0), (1, 1), (2, 2)], 1.0)


def test_a_duplicated_count_answered_busy_mid_upload_does_not_restart_it() -> None:
    """PX4 v1.14 answers a MISSION_COUNT that arrives mid-transfer (a duplicate on the link)
    MISSION_ERROR and goes on with the transfer; restarting would send one more COUNT into it."""
    vehicle = SimVehicle(VehicleParams(system_id=4, personality="px4"))
    codec = MavlinkCodec()
    up = FenceUploader(codec, timeout_s=0.5)
    verts = [(473977000, 85456000), (473978000, 85456000), (473978000, 85458000), (473977000, 85458000)]
    job = up.start(4, verts, 0.0)
    count_datagram = up.take_outbox()[0][1]
    vehicle.receive(count_datagram, 0.0)
    acks, t = [], 0.0
    while t < 5.0 and job.state is UploadState.SENDING:
        t += 0.05
        for _, data in up.take_outbox():
            vehicle.receive(data, t)
            if len(job.items_sent) == 2 and not acks:
                vehicle.receive(count_datagram, t)  # the link delivers the COUNT a second time
        for datagram in vehicle.advance(t):
            for msg in codec.decode(datagram):
                if type(msg).__name__ == "MissionAck":
                    acks.append(msg.result)
                up.handle_message(msg, t)
        up.poll(t)
    assert acks[0] == 1  # MAV_MISSION_ERROR: busy, from the duplicate
    assert job.state is UploadState.DONE, job.reason
    assert (job.restarts, job.busy_refusals) == (0, 1)
    stored = vehicle.missions.plans[1]
    assert [(it.x, it.y) for it in stored] == verts
