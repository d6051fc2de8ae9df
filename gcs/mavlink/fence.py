"""The geofence the mission uploads: its polygon, and a sans-I/O mission-protocol upload client.

``fence_polygon_ned_m(points_ned_m, margin_m)``: the convex hull of the points (Q's vertices and
the bases), grown outward by ``margin_m`` (shapely mitre buffer: the same number of vertices, each
edge moved out by exactly the margin), counter-clockwise, (K, 2) float north/east metres.

``FenceUpload``: MISSION_COUNT(K, mission_type FENCE) -> the vehicle asks for each item
(MISSION_REQUEST_INT, or MISSION_REQUEST as ArduPilot 4.5 does) -> MISSION_ITEM_INT
(MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION 5001, param1 = K, frame GLOBAL_INT, x/y degE7)
-> MISSION_ACK. With no request within ``timeout_s`` the last message is sent again, ``retries``
times; a MISSION_ACK other than ACCEPTED, or the retries spent, fails the upload with a reason,
except INVALID_SEQUENCE: ArduPilot answers so an item out of turn (duplicated on the link, or a
resend that crossed its request) and goes on with the upload; and any other refusal first starts
the upload over, ``restarts`` times (the vehicle's ACCEPTED lost, the last item sent again: the
vehicle, no longer receiving, answers ERROR). A refusal in the middle of a transfer that the
vehicle is still asking for (a request within ``timeout_s``) is not acted on: PX4 answers a
MISSION_COUNT duplicated on the link ERROR ("busy") and goes on with the first transfer, and a
restart would be one more COUNT in the middle of it; if the transfer really died, no request
comes, the resend of the last item is refused in turn, and that refusal restarts the upload.
Pure: handed ``now_s``; ``take_outbox`` gives ``[(system_id, datagram)]``.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import MultiPoint, Polygon
from shapely.geometry.polygon import orient

from gcs.mavlink.codec import MavlinkCodec
from gcs.mavlink.messages import Message, MissionAck, MissionRequest

MAV_MISSION_TYPE_FENCE = 1
MAV_FRAME_GLOBAL_INT = 5
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
MAV_MISSION_ACCEPTED = 0
MAV_MISSION_INVALID_SEQUENCE = 13


def fence_polygon_ned_m(points_ned_m: ArrayLike, margin_m: float) -> NDArray[np.float64]:
    """Convex hull of ``points_ned_m`` ((M, 2), M >= 3 not collinear) grown by ``margin_m`` >= 0.

    Returns (K, 2) float, counter-clockwise in (north, east) as x, y, no repeated closing vertex."""
    pts = np.asarray(points_ned_m, dtype=float).reshape(-1, 2)
    hull = MultiPoint([tuple(p) for p in pts]).convex_hull
    if not isinstance(hull, Polygon) or hull.area <= 0.0:
        raise ValueError("fence points must span an area (at least three points, not collinear)")
    if margin_m < 0.0:
        raise ValueError("margin_m must be >= 0")
    grown = hull.buffer(margin_m, join_style="mitre", mitre_limit=1e6) if margin_m > 0.0 else hull
    assert isinstance(grown, Polygon)
    ring = np.asarray(orient(grown, sign=1.0).exterior.coords, dtype=float)[:-1]
    return ring


class UploadState(enum.Enum):
    SENDING = "sending"
    DONE = "done"
    FAILED = "failed"


@dataclass
class FenceUpload:
    """One fence upload to one vehicle; ``vertices_e7``: [(lat degE7, lon degE7)]."""

    system_id: int
    vertices_e7: list[tuple[int, int]]
    state: UploadState = UploadState.SENDING
    reason: str = ""
    attempts: int = 0
    deadline_s: float = 0.0
    last: bytes = b""
    items_sent: set[int] = field(default_factory=set)
    restarts: int = 0
    last_request_s: float = -math.inf
    busy_refusals: int = 0             # refusals ignored mid-transfer (see the module docstring)


class FenceUploader:
    """Fence uploads of every vehicle (see the module docstring)."""

    def __init__(self, codec: MavlinkCodec, timeout_s: float = 1.5, retries: int = 4, restarts: int = 3) -> None:
        self.codec = codec
        self.restarts = restarts
        self.timeout_s = timeout_s
        self.retries = retries
        self._uploads: dict[int, FenceUpload] = {}
        self._outbox: list[tuple[int, bytes]] = []

    def start(self, system_id: int, vertices_e7: Sequence[tuple[int, int]], now_s: float) -> FenceUpload:
        if len(vertices_e7) < 3:
            raise ValueError("a fence polygon needs at least 3 vertices")
        up = FenceUpload(system_id, [(int(a), int(b)) for a, b in vertices_e7])
        self._uploads[system_id] = up
        self._send(up, self.codec.encode_mission_count(system_id, len(up.vertices_e7), MAV_MISSION_TYPE_FENCE), now_s)
        return up

    def _send(self, up: FenceUpload, data: bytes, now_s: float) -> None:
        up.last = data
        up.attempts += 1
        up.deadline_s = now_s + self.timeout_s
        self._outbox.append((up.system_id, data))

    def handle_message(self, message: Message, now_s: float) -> FenceUpload | None:
        """Fold in a MISSION_REQUEST(_INT) or MISSION_ACK of the fence plan; the upload it ended."""
        if not isinstance(message, (MissionRequest, MissionAck)) or message.mission_type != MAV_MISSION_TYPE_FENCE:
            return None
        up = self._uploads.get(message.system_id)
        if up is None or up.state is not UploadState.SENDING:
            return None
        if isinstance(message, MissionAck):
            if message.result == MAV_MISSION_INVALID_SEQUENCE:
                return None  # an item out of turn (a duplicate, or a resend crossing a request): not final
            if message.result == MAV_MISSION_ACCEPTED and len(up.items_sent) == len(up.vertices_e7):
                up.state = UploadState.DONE
            elif message.result != MAV_MISSION_ACCEPTED and up.items_sent \
                    and now_s - up.last_request_s < self.timeout_s:
                up.busy_refusals += 1  # the answer to a duplicated COUNT: the transfer goes on
                return None
            elif up.restarts < self.restarts:  # e.g. its ACCEPTED lost, the last item resent: ERROR
                up.restarts += 1
                up.items_sent.clear()
                up.attempts = 0
                self._send(up, self.codec.encode_mission_count(up.system_id, len(up.vertices_e7),
                                                               MAV_MISSION_TYPE_FENCE), now_s)
                return None
            else:
                up.state, up.reason = UploadState.FAILED, f"mission_ack result {message.result}"
            return up
        seq = message.seq
        if not 0 <= seq < len(up.vertices_e7):
            up.state, up.reason = UploadState.FAILED, f"vehicle asked for item {seq} of {len(up.vertices_e7)}"
            return up
        lat_e7, lon_e7 = up.vertices_e7[seq]
        up.items_sent.add(seq)
        up.last_request_s = now_s
        up.attempts = 0
        self._send(up, self.codec.encode_mission_item_int(
            up.system_id, seq, MAV_FRAME_GLOBAL_INT, MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            (float(len(up.vertices_e7)),), lat_e7, lon_e7, 0.0, MAV_MISSION_TYPE_FENCE), now_s)
        return None

    def poll(self, now_s: float) -> list[FenceUpload]:
        """Resend what timed out; the uploads that ran out of retries."""
        failed = []
        for up in self._uploads.values():
            if up.state is not UploadState.SENDING or now_s < up.deadline_s:
                continue
            if up.attempts > self.retries:
                up.state, up.reason = UploadState.FAILED, "timeout"
                failed.append(up)
            else:
                self._send(up, up.last, now_s)
        return failed

    def take_outbox(self) -> list[tuple[int, bytes]]:
        out, self._outbox = self._outbox, []
        return out
