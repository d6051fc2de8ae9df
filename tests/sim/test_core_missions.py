"""The mission protocol on the vehicle side (mission, fence, rally), driven with pymavlink-encoded
messages on the virtual clock: uploads, downloads, clears, the vehicle's own re-requests and
timeouts, and the MAV_MISSION_RESULT of each error; the fence plan's geometry against shapely."""

from __future__ import annotations

import math
import random
import struct
from itertools import pairwise
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from shapely.geometry import Point, Polygon

from vehicle_sim.autopilot.fence import (
    ALT_MAX,
    CIRCLE,
    POLYGON,
    FenceMonitor,
    check_fence_item,
    fence_names,
    fence_plan_from_items,
    point_in_polygon,
)
from vehicle_sim.autopilot.mission_protocol import FENCE, MISSION, RALLY, MissionItem
from vehicle_sim.driver import VehicleDriver
from vehicle_sim.geo import latlon_to_ned, ned_to_latlon
from vehicle_sim.mavframe import mavlink as M
from vehicle_sim.params import VehicleParams
from vehicle_sim.vehicle import SimVehicle

HOME = (47.3977, 8.5456, 488.0)
VERTEX = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
REQUEST = {"arducopter": "MISSION_REQUEST", "px4": "MISSION_REQUEST_INT"}
BOTH = pytest.mark.parametrize("personality", ["arducopter", "px4"])


def _driver(personality: str) -> VehicleDriver:
    params = VehicleParams(personality=personality, home_lat_deg=HOME[0], home_lon_deg=HOME[1], home_alt_m=HOME[2])
    d = VehicleDriver(SimVehicle(params, seed=2), dt_s=0.01)
    d.run_for(0.1)
    return d


def _e7(north: float, east: float) -> tuple[int, int]:
    lat, lon = ned_to_latlon(HOME[0], HOME[1], north, east)
    return round(lat * 1e7), round(lon * 1e7)


def _vertex(seq: int, n: int, north: float, east: float, plan: int = FENCE, command: int = VERTEX,
            frame: int = M.MAV_FRAME_GLOBAL_INT, p1: float | None = None) -> Any:
    x, y = _e7(north, east)
    return mavlink2.MAVLink_mission_item_int_message(1, 1, seq, frame, command, 0, 1, float(n) if p1 is None else p1,
                                                     0, 0, 0, x, y, 0.0, plan)


SQUARE = [(-5.0, -5.0), (-5.0, 5.0), (5.0, 5.0), (5.0, -5.0)]


def _square_items() -> list[Any]:
    return [_vertex(i, 4, n, e) for i, (n, e) in enumerate(SQUARE)]


def _since(d: VehicleDriver, mark: int, msg_type: str) -> list[Any]:
    return [m for m in d.messages[mark:] if m.get_type() == msg_type]


def _upload(d: VehicleDriver, items: list[Any], plan: int) -> Any:
    """Answer every request in turn; the MISSION_ACK that ends the upload."""
    mark = len(d.messages)
    d.send(d.enc.mission_count_encode(1, 1, len(items), plan))
    answered = 0
    for _ in range(200):
        d.step()
        acks = _since(d, mark, "MISSION_ACK")
        if acks:
            return acks[-1]
        requests = [m for m in d.messages[mark:] if m.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT")]
        while answered < len(requests):
            req = requests[answered]
            assert req.mission_type == plan and (req.target_system, req.target_component) == (255, 190)
            d.send(items[req.seq])
            answered += 1
    raise AssertionError("no MISSION_ACK")


def _download(d: VehicleDriver, plan: int, use_int: bool = True) -> list[Any]:
    mark = len(d.messages)
    d.send(d.enc.mission_request_list_encode(1, 1, plan))
    d.step()
    count = _since(d, mark, "MISSION_COUNT")[-1]
    assert count.mission_type == plan
    items = []
    for seq in range(count.count):
        enc = d.enc.mission_request_int_encode if use_int else d.enc.mission_request_encode
        d.send(enc(1, 1, seq, plan))
        d.step()
        items.append(_since(d, mark, "MISSION_ITEM_INT" if use_int else "MISSION_ITEM")[-1])
    d.send(d.enc.mission_ack_encode(1, 1, M.MAV_MISSION_ACCEPTED, plan))
    d.step()
    return items


def _fields(m: Any) -> tuple[Any, ...]:
    return (m.seq, m.frame, m.command, m.param1, m.x, m.y, m.z, m.mission_type)


# ---- round trips -----------------------------------------------------------------------------------
@BOTH
def test_fence_upload_asks_item_by_item_and_downloads_the_same(personality: str) -> None:
    d = _driver(personality)
    items = _square_items()
    ack = _upload(d, items, FENCE)
    assert (ack.type, ack.mission_type, ack.target_system) == (M.MAV_MISSION_ACCEPTED, FENCE, 255)
    requests = d.by_type[REQUEST[personality]]
    assert [r.seq for r in requests] == [0, 1, 2, 3]          # ArduPilot asks with MISSION_REQUEST, PX4 _INT
    assert [_fields(m) for m in _download(d, FENCE)] == [_fields(m) for m in items]
    plan = d.vehicle.failsafes.fence_plan
    assert plan is not None and len(plan.inclusion_polygons) == 1
    got = [c for vertex in plan.inclusion_polygons[0] for c in vertex]
    assert got == pytest.approx([c for vertex in SQUARE for c in vertex], abs=0.02)  # degE7 is ~1 cm


@BOTH
def test_rally_round_trip_and_an_empty_fence(personality: str) -> None:
    d = _driver(personality)
    rally = [_vertex(0, 0, 20.0, 3.0, RALLY, M.MAV_CMD_NAV_RALLY_POINT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)]
    assert _upload(d, rally, RALLY).type == M.MAV_MISSION_ACCEPTED
    assert [_fields(m) for m in _download(d, RALLY)] == [_fields(m) for m in rally]
    assert _download(d, FENCE) == []


def test_arducopter_mission_has_home_as_item_zero() -> None:
    d = _driver("arducopter")
    home = _download(d, MISSION)
    assert len(home) == 1 and (home[0].x, home[0].y) == (round(HOME[0] * 1e7), round(HOME[1] * 1e7))
    assert home[0].z == pytest.approx(HOME[2]) and home[0].command == M.MAV_CMD_NAV_WAYPOINT
    wp = [_vertex(0, 0, 0.0, 0.0, MISSION, M.MAV_CMD_NAV_WAYPOINT, p1=0.0),   # item 0: taken as home
          _vertex(1, 0, 10.0, 0.0, MISSION, M.MAV_CMD_NAV_TAKEOFF, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, p1=0.0),
          _vertex(2, 0, 10.0, 5.0, MISSION, M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, p1=0.0)]
    assert _upload(d, wp, MISSION).type == M.MAV_MISSION_ACCEPTED
    got = _download(d, MISSION)
    assert len(got) == 3 and (got[0].x, got[0].y) == (home[0].x, home[0].y)
    assert [_fields(m) for m in got[1:]] == [_fields(m) for m in wp[1:]]


def test_px4_mission_has_no_home_item() -> None:
    d = _driver("px4")
    assert _download(d, MISSION) == []
    wp = [_vertex(0, 0, 10.0, 5.0, MISSION, M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, p1=0.0)]
    assert _upload(d, wp, MISSION).type == M.MAV_MISSION_ACCEPTED
    assert [_fields(m) for m in _download(d, MISSION)] == [_fields(m) for m in wp]


def test_legacy_mission_item_and_mission_request_in_degrees() -> None:
    d = _driver("arducopter")
    lat, lon = ned_to_latlon(HOME[0], HOME[1], 7.0, -3.0)
    item = mavlink2.MAVLink_mission_item_message(1, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                                 M.MAV_CMD_NAV_RALLY_POINT, 0, 1, 0, 0, 0, 0, lat, lon, 15.0, RALLY)
    assert _upload(d, [item], RALLY).type == M.MAV_MISSION_ACCEPTED
    assert "got MISSION_ITEM; GCS should send MISSION_ITEM_INT" in d.texts()
    back = _download(d, RALLY, use_int=False)[0]
    lat32, lon32 = (struct.unpack("<f", struct.pack("<f", v))[0] for v in (lat, lon))   # MISSION_ITEM is float32
    assert d.vehicle.missions.plans[RALLY][0].x == round(lat32 * 1e7)
    assert (back.x, back.y, back.z) == pytest.approx((lat32, lon32, 15.0), abs=4e-6)  # float32 ulp at 47 deg


# ---- clearing ----------------------------------------------------------------------------------------
@BOTH
def test_count_zero_and_clear_all_clear_with_an_ack(personality: str) -> None:
    d = _driver(personality)
    _upload(d, _square_items(), FENCE)
    mark = len(d.messages)
    d.send(d.enc.mission_count_encode(1, 1, 0, FENCE))
    d.step()
    assert [(a.type, a.mission_type) for a in _since(d, mark, "MISSION_ACK")] == [(M.MAV_MISSION_ACCEPTED, FENCE)]
    assert _download(d, FENCE) == [] and d.vehicle.failsafes.fence_plan is None
    _upload(d, _square_items(), FENCE)
    mark = len(d.messages)
    d.send(d.enc.mission_clear_all_encode(1, 1, M.MAV_MISSION_TYPE_ALL))
    d.step()
    assert [(a.type, a.mission_type) for a in _since(d, mark, "MISSION_ACK")] == [
        (M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_ALL)]
    assert _download(d, FENCE) == [] and d.vehicle.failsafes.fence_plan is None


# ---- the vehicle's own retries and timeouts --------------------------------------------------------
@pytest.mark.parametrize(("personality", "retry_s"), [("arducopter", 1.0), ("px4", 0.25)])
def test_a_lost_item_is_asked_again_and_a_silent_upload_ends(personality: str, retry_s: float) -> None:
    d = _driver(personality)
    mark = len(d.messages)
    d.send(d.enc.mission_count_encode(1, 1, 4, FENCE))
    start = d.now_s
    times: list[float] = []
    while d.now_s < start + 10.0:
        for m in d.step():
            if m.get_type() == REQUEST[personality]:
                times.append(d.now_s)
    assert times[0] == pytest.approx(start + 0.01)
    gaps = [b - a for a, b in pairwise(times)]
    assert gaps and all(g == pytest.approx(retry_s + 0.1, abs=0.11) for g in gaps)   # every retry_s, 0.1 s steps
    if personality == "arducopter":  # 8 s without an item: cancelled
        acks = _since(d, mark, "MISSION_ACK")
        assert [(a.type, a.mission_type) for a in acks] == [(M.MAV_MISSION_OPERATION_CANCELLED, FENCE)]
        assert times[-1] - start <= 8.1
    else:                            # 5 s: "Operation timeout", no ack
        assert "Operation timeout" in d.texts() and not _since(d, mark, "MISSION_ACK")
        assert times[-1] - start <= 5.1
    assert not d.vehicle.missions.uploading


def test_a_late_item_resumes_the_upload() -> None:
    d = _driver("arducopter")
    items = _square_items()
    d.send(d.enc.mission_count_encode(1, 1, 4, FENCE))
    d.run_for(2.5)                                   # two re-requests of seq 0 meanwhile
    assert [r.seq for r in d.by_type["MISSION_REQUEST"]] == [0, 0, 0]
    assert _upload_rest(d, items, 0).type == M.MAV_MISSION_ACCEPTED


def _upload_rest(d: VehicleDriver, items: list[Any], start: int) -> Any:
    mark = len(d.messages)
    for item in items[start:]:
        d.send(item)
        d.step()
    return _since(d, mark, "MISSION_ACK")[-1]


# ---- errors ------------------------------------------------------------------------------------------
def _ack_after(d: VehicleDriver, msg: Any, sender: mavlink2.MAVLink | None = None) -> Any:
    mark = len(d.messages)
    if sender is None:
        d.send(msg)
    else:
        d.send_bytes(msg.pack(sender))
    d.step()
    acks = _since(d, mark, "MISSION_ACK")
    return acks[-1] if acks else None


@pytest.mark.parametrize(("personality", "result"), [("arducopter", M.MAV_MISSION_DENIED), ("px4", M.MAV_MISSION_ERROR)])
def test_a_second_station_cannot_start_an_upload_meanwhile(personality: str, result: int) -> None:
    d = _driver(personality)
    d.send(d.enc.mission_count_encode(1, 1, 4, FENCE))
    d.step()
    d.send(_square_items()[0])
    d.step()
    other = mavlink2.MAVLink(None, srcSystem=200, srcComponent=190)
    ack = _ack_after(d, other.mission_count_encode(1, 1, 2, FENCE), other)
    assert (ack.type, ack.target_system) == (result, 200)
    ack = _ack_after(d, other.mission_request_list_encode(1, 1, FENCE), other)   # nor download meanwhile
    assert (ack.type, ack.target_system) == (result, 200)
    assert _upload_rest(d, _square_items(), 1).type == M.MAV_MISSION_ACCEPTED     # the first one goes on


def test_arducopter_item_errors() -> None:
    d = _driver("arducopter")
    assert _ack_after(d, _vertex(0, 4, 0.0, 0.0)).type == M.MAV_MISSION_ERROR      # nobody uploading
    d.send(d.enc.mission_count_encode(1, 1, 4, FENCE))
    d.step()
    assert _ack_after(d, _vertex(2, 4, 0.0, 0.0)).type == M.MAV_MISSION_INVALID_SEQUENCE   # out of turn
    assert d.vehicle.missions.uploading                                                       # goes on
    bad_frame = _vertex(0, 4, 0.0, 0.0, frame=M.MAV_FRAME_LOCAL_NED)
    assert _ack_after(d, bad_frame).type == M.MAV_MISSION_UNSUPPORTED_FRAME
    assert not d.vehicle.missions.uploading                                                   # ended
    d.send(d.enc.mission_count_encode(1, 1, 1, RALLY))
    d.step()
    assert _ack_after(d, _vertex(0, 0, 0.0, 0.0, RALLY, M.MAV_CMD_NAV_WAYPOINT)).type == M.MAV_MISSION_UNSUPPORTED
    ack = _ack_after(d, d.enc.mission_count_encode(1, 1, 10_000, MISSION))
    assert ack.type == M.MAV_MISSION_NO_SPACE and "Only 700 items are supported" in d.texts()


@BOTH
def test_polygons_that_do_not_add_up_are_refused_at_the_end(personality: str) -> None:
    d = _driver(personality)
    items = _square_items()[:3] + [_vertex(3, 3, 0.0, 9.0)]      # a 4-gon's last vertex says 3
    assert _upload(d, items, FENCE).type == M.MAV_MISSION_ERROR
    assert d.vehicle.failsafes.fence_plan is None and _download(d, FENCE) == []
    short = [_vertex(0, 3, 0.0, 0.0), _vertex(1, 3, 1.0, 0.0)]  # a triangle of two vertices
    assert _upload(d, short, FENCE).type == M.MAV_MISSION_ERROR


# ---- fence geometry, pure ----------------------------------------------------------------------------
def test_point_in_polygon_agrees_with_shapely() -> None:
    rng = random.Random(11)
    for _ in range(40):
        k = rng.randint(3, 9)
        angles = sorted(rng.uniform(0.0, 2 * math.pi) for _ in range(k))
        poly = [(rng.uniform(2, 10) * math.cos(a), rng.uniform(2, 10) * math.sin(a)) for a in angles]  # star-shaped
        ref = Polygon(poly)
        for _ in range(50):
            p = (rng.uniform(-11, 11), rng.uniform(-11, 11))
            if ref.exterior.distance(Point(p)) < 1e-6:
                continue
            assert point_in_polygon(p[0], p[1], poly) == ref.contains(Point(p))


def test_fence_plan_from_items_in_local_metres() -> None:
    items = [MissionItem.from_message(m, True) for m in _square_items()]
    circle = MissionItem(M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 0, 1, 2.0, 0, 0, 0,
                         *_e7(1.0, 1.0), 0.0)
    plan = fence_plan_from_items(items + [circle], HOME[0], HOME[1])
    assert plan is not None and plan.exclusion_circles[0] == pytest.approx((1.0, 1.0, 2.0), abs=0.02)
    north, east = latlon_to_ned(HOME[0], HOME[1], items[2].x / 1e7, items[2].y / 1e7)
    assert plan.inclusion_polygons[0][2] == pytest.approx((north, east))
    assert not plan.breached(-3.0, -3.0) and plan.breached(0.5, 0.5) and plan.breached(6.0, 0.0)
    assert check_fence_item(circle) == M.MAV_MISSION_ACCEPTED
    assert check_fence_item(MissionItem(M.MAV_FRAME_GLOBAL_INT, VERTEX, 0, 1, 2.0, 0, 0, 0, 0, 0, 0.0)) \
        == M.MAV_MISSION_INVALID_PARAM1
    assert check_fence_item(MissionItem(M.MAV_FRAME_GLOBAL_INT, VERTEX, 0, 1, 3.0, 0, 0, 0, 910_000_000, 0, 0.0)) \
        == M.MAV_MISSION_INVALID_PARAM5_X


def test_fence_monitor_reports_each_breach_once_and_names_them() -> None:
    mon = FenceMonitor()
    assert mon.check(ALT_MAX | CIRCLE, 5.0, 0.0, 0.0, 10.0, 50.0, None) == 0
    assert mon.check(ALT_MAX | CIRCLE, 11.0, 60.0, 0.0, 10.0, 50.0, None) == ALT_MAX | CIRCLE
    assert mon.breach_distance_m == pytest.approx(10.0)
    assert mon.check(ALT_MAX | CIRCLE, 12.0, 61.0, 0.0, 10.0, 50.0, None) == 0
    assert mon.breached == ALT_MAX | CIRCLE and fence_names(mon.breached) == "Max Alt and Circle fences"
    assert mon.check(CIRCLE, 12.0, 10.0, 0.0, 10.0, 50.0, None) == 0 and mon.breached == 0  # alt off, back in
    assert fence_names(POLYGON) == "Polygon fence" and fence_names(ALT_MAX | CIRCLE | POLYGON) == \
        "Max Alt, Circle and Polygon fences"
