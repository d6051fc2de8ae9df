"""The MAVLink mission protocol on the vehicle side, for the three plans: mission, fence and rally.

What a ground station does and what the vehicle answers (mission_type selects the plan):
- upload: MISSION_COUNT -> the vehicle asks for each item in turn -> MISSION_ITEM_INT (or MISSION_ITEM)
  -> ... -> MISSION_ACK(ACCEPTED) once the last item is stored. ArduCopter asks with MISSION_REQUEST
  (as ArduPilot 4.5 does; clients answer it with MISSION_ITEM_INT), asks again after 1 s without an
  item and cancels after 8 s (MISSION_ACK OPERATION_CANCELLED); PX4 asks with MISSION_REQUEST_INT,
  again after 0.25 s, and gives up after 5 s ("Operation timeout"). MISSION_COUNT 0 clears the plan.
- download: MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT (MISSION_REQUEST) per item
  -> MISSION_ITEM_INT (MISSION_ITEM) -> the station's MISSION_ACK. ArduCopter's mission has its home
  as item 0 (count = items + 1; an uploaded item 0 is taken as home and not kept).
- MISSION_CLEAR_ALL -> MISSION_ACK (mission_type ALL clears the three).
Errors are MISSION_ACKs with the MAV_MISSION_RESULT the firmware gives: another station uploading
the same plan (ArduPilot; PX4: any transfer) DENIED (PX4 ERROR), more items than the plan holds
NO_SPACE, an item out of turn INVALID_SEQUENCE (PX4 ignores it and asks again), an unsupported
command UNSUPPORTED, a frame the plan cannot hold UNSUPPORTED_FRAME, a fence plan whose polygons do
not add up ERROR. A fence plan stored is handed to the failsafes (`Failsafes.set_fence_plan`).

`MissionProtocol` is the per-vehicle state (plans, uploads in progress); `MESSAGES` the message
handlers the vehicle's dispatch table takes in; `MissionProtocol.step(now_s, vehicle)` (called once
per physics step while `uploading`) asks again and times out. Nothing reads a clock.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from vehicle_sim.autopilot.failsafe import Failsafes
from vehicle_sim.autopilot.fence import check_fence_item, fence_plan_from_items
from vehicle_sim.autopilot.machine import Autopilot
from vehicle_sim.autopilot.personality import ARDUCOPTER, FlightMode, Personality
from vehicle_sim.mavframe import FrameEncoder, mavlink
from vehicle_sim.params import VehicleParams

__all__ = ["FENCE", "MESSAGES", "MISSION", "RALLY", "MissionItem", "MissionProtocol", "MissionVehicle"]

M = mavlink
MISSION, FENCE, RALLY = int(M.MAV_MISSION_TYPE_MISSION), int(M.MAV_MISSION_TYPE_FENCE), int(M.MAV_MISSION_TYPE_RALLY)
_ALL = int(M.MAV_MISSION_TYPE_ALL)
PLANS = (MISSION, FENCE, RALLY)
_ACCEPTED, _ERROR = int(M.MAV_MISSION_ACCEPTED), int(M.MAV_MISSION_ERROR)
_GLOBAL_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_INT,
                            M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                            M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})
MISSION_COMMANDS = frozenset({
    M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_UNLIM, M.MAV_CMD_NAV_LOITER_TURNS, M.MAV_CMD_NAV_LOITER_TIME,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LOITER_TO_ALT,
    M.MAV_CMD_NAV_SPLINE_WAYPOINT, M.MAV_CMD_NAV_DELAY, M.MAV_CMD_CONDITION_DELAY,
    M.MAV_CMD_CONDITION_DISTANCE, M.MAV_CMD_CONDITION_YAW, M.MAV_CMD_DO_JUMP, M.MAV_CMD_DO_CHANGE_SPEED,
    M.MAV_CMD_DO_SET_HOME, M.MAV_CMD_DO_SET_SERVO, M.MAV_CMD_DO_SET_RELAY, M.MAV_CMD_DO_LAND_START,
    M.MAV_CMD_DO_SET_ROI, M.MAV_CMD_DO_SET_ROI_LOCATION, M.MAV_CMD_DO_SET_ROI_NONE,
    M.MAV_CMD_DO_DIGICAM_CONTROL, M.MAV_CMD_DO_MOUNT_CONTROL, M.MAV_CMD_DO_SET_CAM_TRIGG_DIST,
    M.MAV_CMD_DO_FENCE_ENABLE, M.MAV_CMD_DO_GRIPPER, M.MAV_CMD_IMAGE_START_CAPTURE,
    M.MAV_CMD_IMAGE_STOP_CAPTURE, M.MAV_CMD_VIDEO_START_CAPTURE, M.MAV_CMD_VIDEO_STOP_CAPTURE,
})
"""Mission commands both firmwares' mission parsers store (a subset of what they accept)."""
_DO_FRAMES = _GLOBAL_FRAMES | {M.MAV_FRAME_MISSION}
_MAX_ITEMS = {"arducopter": {MISSION: 700, FENCE: 100, RALLY: 20}, "px4": {MISSION: 500, FENCE: 64, RALLY: 8}}
"""Items each plan holds (the firmware's bound is its storage; these are this simulator's)."""


@dataclass(frozen=True, slots=True)
class MissionItem:
    """One stored item, as MISSION_ITEM_INT carries it (its seq is its index): x, y are degE7 in
    global frames (else metres * 1e4), z metres."""

    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float

    @classmethod
    def from_message(cls, msg: Any, is_int: bool) -> MissionItem:
        """From MISSION_ITEM_INT (is_int) or MISSION_ITEM (x, y float degrees / metres)."""
        if is_int:
            x, y = int(msg.x), int(msg.y)
        else:
            scale = 1e7 if msg.frame in _GLOBAL_FRAMES else 1e4
            x = round(msg.x * scale) if math.isfinite(msg.x) else 0
            y = round(msg.y * scale) if math.isfinite(msg.y) else 0
        return cls(int(msg.frame), int(msg.command), int(msg.current), int(msg.autocontinue), float(msg.param1),
                   float(msg.param2), float(msg.param3), float(msg.param4), x, y, float(msg.z))


class MissionVehicle(Protocol):
    """What the handlers see of a vehicle (`SimVehicle`)."""

    @property
    def params(self) -> VehicleParams: ...

    @property
    def autopilot(self) -> Autopilot: ...

    @property
    def failsafes(self) -> Failsafes: ...

    @property
    def missions(self) -> MissionProtocol: ...

    @property
    def encoder(self) -> FrameEncoder: ...

    def reply(self, frame: bytes) -> None: ...


@dataclass
class _Upload:
    """One upload in progress: the plan, its station, the items so far, the timers (vehicle s)."""

    plan: int
    sysid: int
    compid: int
    count: int
    last_recv_s: float
    last_request_s: float
    items: list[MissionItem] = field(default_factory=list)


class MissionProtocol:
    """Plans and uploads of one vehicle (see the module docstring)."""

    def __init__(self, personality: Personality, home_lat_deg: float, home_lon_deg: float, home_alt_m: float) -> None:
        self.personality = personality
        self._arducopter = personality is ARDUCOPTER
        self.plans: dict[int, tuple[MissionItem, ...]] = {p: () for p in PLANS}
        self._uploads: dict[int, _Upload] = {}
        self._max = _MAX_ITEMS[personality.name]
        self._home = MissionItem(int(M.MAV_FRAME_GLOBAL), int(M.MAV_CMD_NAV_WAYPOINT), 0, 1, 0.0, 0.0, 0.0, 0.0,
                                 round(home_lat_deg * 1e7), round(home_lon_deg * 1e7), home_alt_m)
        self._warned: set[str] = set()
        self.retry_s, self.timeout_s = (1.0, 8.0) if self._arducopter else (0.25, 5.0)
        self._next_current_s = 0.0  # PX4: the next MISSION_CURRENT of its 10 Hz
        self._last_reached = -1
        self._reached_resends = 0

    @property
    def home(self) -> MissionItem:
        """The home the vehicle reports (HOME_POSITION, ArduCopter's item 0): x, y degE7, z m AMSL."""
        return self._home

    def set_home(self, lat_e7: int, lon_e7: int, alt_m: float) -> None:
        """DO_SET_HOME: the reported home moves (flight, fence and swap stay on the boot origin)."""
        self._home = MissionItem(int(M.MAV_FRAME_GLOBAL), int(M.MAV_CMD_NAV_WAYPOINT), 0, 1, 0.0, 0.0, 0.0, 0.0,
                                 lat_e7, lon_e7, alt_m)

    @property
    def uploading(self) -> bool:
        return bool(self._uploads)

    def items_for_download(self, plan: int) -> tuple[MissionItem, ...]:
        """The plan as a download sees it (ArduCopter's mission: home first)."""
        items = self.plans[plan]
        return (self._home, *items) if self._arducopter and plan == MISSION else items

    def reboot(self) -> None:
        """Uploads in progress end (the plans are kept, as in the firmware's storage)."""
        self._uploads.clear()

    # ---- what goes out -------------------------------------------------------------------------
    @staticmethod
    def _ack(v: MissionVehicle, sysid: int, compid: int, result: int, plan: int) -> None:
        v.reply(v.encoder.encode(M.MAVLink_mission_ack_message, sysid, compid, result, plan))

    def _request(self, v: MissionVehicle, up: _Upload, now_s: float) -> None:
        cls = M.MAVLink_mission_request_message if self._arducopter else M.MAVLink_mission_request_int_message
        v.reply(v.encoder.encode(cls, up.sysid, up.compid, len(up.items), up.plan))
        up.last_request_s = now_s

    def _warn_once(self, v: MissionVehicle, text: str) -> None:
        if self._arducopter and text not in self._warned:
            self._warned.add(text)
            v.autopilot.notify("mission", text)

    def _busy_for(self, plan: int) -> _Upload | None:
        """The upload that blocks a transfer of `plan` (ArduPilot: of that plan; PX4: any)."""
        if self._arducopter:
            return self._uploads.get(plan)
        return next(iter(self._uploads.values()), None)

    def _store(self, v: MissionVehicle, plan: int, items: tuple[MissionItem, ...]) -> int:
        """Store a completed (or cleared) plan; the MAV_MISSION_RESULT."""
        if plan == FENCE:
            p = v.params
            geometry = fence_plan_from_items(items, p.home_lat_deg, p.home_lon_deg)
            if geometry is None:
                return _ERROR
            v.failsafes.set_fence_plan(geometry)
        if plan == MISSION:
            if self._arducopter:
                items = items[1:]  # item 0 is home
            v.autopilot.mission.load(items)
        self.plans[plan] = items
        return _ACCEPTED

    def _check_item(self, plan: int, seq: int, item: MissionItem) -> int:
        if plan == FENCE:
            return check_fence_item(item)
        if plan == RALLY:
            if item.command != M.MAV_CMD_NAV_RALLY_POINT:
                return int(M.MAV_MISSION_UNSUPPORTED)
            return _ACCEPTED if item.frame in _GLOBAL_FRAMES else int(M.MAV_MISSION_UNSUPPORTED_FRAME)
        if self._arducopter and seq == 0:
            return _ACCEPTED  # home: whatever it says
        if item.command not in MISSION_COMMANDS:
            return int(M.MAV_MISSION_UNSUPPORTED)
        return _ACCEPTED if item.frame in _DO_FRAMES else int(M.MAV_MISSION_UNSUPPORTED_FRAME)

    # ---- handlers ------------------------------------------------------------------------------
    def handle_count(self, v: MissionVehicle, msg: Any, now_s: float) -> None:
        plan, sysid, compid = int(msg.mission_type), msg.get_srcSystem(), msg.get_srcComponent()
        if plan not in PLANS:
            if not self._arducopter:
                self._ack(v, sysid, compid, _ERROR, plan)
            return
        busy = self._busy_for(plan)
        if busy is not None:
            if (busy.sysid, busy.compid, busy.plan) != (sysid, compid, plan) or (not self._arducopter and busy.items):
                self._ack(v, sysid, compid, int(M.MAV_MISSION_DENIED) if self._arducopter else _ERROR, plan)
                return
            del self._uploads[busy.plan]  # the same station starts again
        if msg.count > self._max[plan]:
            self._ack(v, sysid, compid, int(M.MAV_MISSION_NO_SPACE), plan)
            if self._arducopter:
                v.autopilot.notify("mission", f"Only {self._max[plan]} items are supported")
            return
        if msg.count == 0:
            self._ack(v, sysid, compid, self._store(v, plan, ()), plan)
            return
        up = self._uploads[plan] = _Upload(plan, sysid, compid, int(msg.count), now_s, now_s)
        self._request(v, up, now_s)

    def handle_item(self, v: MissionVehicle, msg: Any, now_s: float, is_int: bool) -> None:
        plan, sysid, compid = int(msg.mission_type), msg.get_srcSystem(), msg.get_srcComponent()
        up = self._uploads.get(plan)
        if up is None:
            self._ack(v, sysid, compid, _ERROR, plan)
            return
        if not is_int:
            self._warn_once(v, "got MISSION_ITEM; GCS should send MISSION_ITEM_INT")
        if msg.seq != len(up.items):
            if self._arducopter:
                self._ack(v, sysid, compid, int(M.MAV_MISSION_INVALID_SEQUENCE), plan)
            return
        if (sysid, compid) != (up.sysid, up.compid):
            self._ack(v, sysid, compid, int(M.MAV_MISSION_DENIED), plan)
            return
        item = MissionItem.from_message(msg, is_int)
        result = self._check_item(plan, msg.seq, item)
        if result != _ACCEPTED:
            del self._uploads[plan]
            self._ack(v, sysid, compid, result, plan)
            return
        up.items.append(item)
        up.last_recv_s = now_s
        if len(up.items) < up.count:
            self._request(v, up, now_s)
            return
        del self._uploads[plan]
        self._ack(v, sysid, compid, self._store(v, plan, tuple(up.items)), plan)

    def handle_request_list(self, v: MissionVehicle, msg: Any, now_s: float) -> None:
        plan, sysid, compid = int(msg.mission_type), msg.get_srcSystem(), msg.get_srcComponent()
        if plan not in PLANS:
            if not self._arducopter:
                self._ack(v, sysid, compid, _ERROR, plan)
            return
        if self._busy_for(plan) is not None:
            self._ack(v, sysid, compid, int(M.MAV_MISSION_DENIED) if self._arducopter else _ERROR, plan)
            return
        v.reply(v.encoder.encode(M.MAVLink_mission_count_message, sysid, compid,
                                 len(self.items_for_download(plan)), plan))

    def handle_request(self, v: MissionVehicle, msg: Any, now_s: float, is_int: bool) -> None:
        plan, sysid, compid = int(msg.mission_type), msg.get_srcSystem(), msg.get_srcComponent()
        if plan not in PLANS:
            return
        if self._busy_for(plan) is not None:
            self._ack(v, sysid, compid, int(M.MAV_MISSION_DENIED) if self._arducopter else _ERROR, plan)
            return
        items = self.items_for_download(plan)
        if not 0 <= msg.seq < len(items):
            self._ack(v, sysid, compid, _ERROR, plan)
            return
        it = items[msg.seq]
        if is_int:
            v.reply(v.encoder.encode(M.MAVLink_mission_item_int_message, sysid, compid, msg.seq, it.frame, it.command,
                                     it.current, it.autocontinue, it.param1, it.param2, it.param3, it.param4,
                                     it.x, it.y, it.z, plan))
            return
        self._warn_once(v, "got MISSION_REQUEST; use MISSION_REQUEST_INT!")
        scale = 1e7 if it.frame in _GLOBAL_FRAMES else 1e4
        v.reply(v.encoder.encode(M.MAVLink_mission_item_message, sysid, compid, msg.seq, it.frame, it.command,
                                 it.current, it.autocontinue, it.param1, it.param2, it.param3, it.param4,
                                 it.x / scale, it.y / scale, it.z, plan))

    def handle_clear_all(self, v: MissionVehicle, msg: Any, now_s: float) -> None:
        plan, sysid, compid = int(msg.mission_type), msg.get_srcSystem(), msg.get_srcComponent()
        targets = PLANS if plan == _ALL else (plan,) if plan in PLANS else ()
        if not targets:
            return
        if any(self._busy_for(p) is not None for p in targets):
            self._ack(v, sysid, compid, _ERROR, plan)
            return
        for p in targets:
            self._store(v, p, ())
        self._ack(v, sysid, compid, _ACCEPTED, plan)

    def handle_set_current(self, v: MissionVehicle, msg: Any, now_s: float) -> None:
        """MISSION_SET_CURRENT: a seq inside the mission becomes current (in AUTO the vehicle flies
        there). ArduCopter answers with MISSION_CURRENT of the seq asked (its seq 0 means the first
        item) and ignores a seq outside the mission; PX4's MISSION_CURRENT follows from `report`, a
        seq outside is "WPM: WP CURR CMD: Not in list"."""
        ap = v.autopilot
        if ap.mission.set_current(int(msg.seq)):
            if self._arducopter:
                fields = ap.mission.current_fields(ap.mode == FlightMode.AUTO, int(msg.seq))
                v.reply(v.encoder.encode(M.MAVLink_mission_current_message, *fields))
        elif not self._arducopter:
            ap.notify("mission_error", "WPM: WP CURR CMD: Not in list")

    def report(self, now_s: float, v: MissionVehicle) -> None:
        """What the flown mission tells the stations (after each physics step while it has news):
        MISSION_ITEM_REACHED at once; PX4 (mavlink_mission.cpp) also MISSION_CURRENT on every
        change and at 10 Hz while a mission is stored, with the last item reached sent 10 more
        times at that rate. ArduCopter's MISSION_CURRENT is its EXTENDED_STATUS stream's."""
        flight = v.autopilot.mission
        enc = v.encoder
        for seq in flight.reached:
            v.reply(enc.encode(M.MAVLink_mission_item_reached_message, seq))
            self._last_reached, self._reached_resends = seq, 0
        if self._arducopter:
            flight.reached.clear()
            flight.changed = False
            return
        fresh = bool(flight.reached)
        flight.reached.clear()
        if flight.changed or now_s >= self._next_current_s:
            flight.changed = False
            if flight.items:
                v.reply(enc.encode(M.MAVLink_mission_current_message, *flight.current_fields(False)))
            if now_s >= self._next_current_s:
                self._next_current_s = now_s + 0.1 - 1e-9
                if self._last_reached >= 0 and self._reached_resends < 10 and not fresh and flight.items:
                    v.reply(enc.encode(M.MAVLink_mission_item_reached_message, self._last_reached))
                    self._reached_resends += 1

    # ---- time ----------------------------------------------------------------------------------
    def step(self, now_s: float, v: MissionVehicle) -> None:
        """Ask again for an item not received within `retry_s`; end an upload silent for `timeout_s`."""
        for plan, up in list(self._uploads.items()):
            if now_s - up.last_recv_s > self.timeout_s:
                del self._uploads[plan]
                if self._arducopter:
                    self._ack(v, up.sysid, up.compid, int(M.MAV_MISSION_OPERATION_CANCELLED), plan)
                else:
                    v.autopilot.notify("mission_timeout", "Operation timeout")
            elif now_s - up.last_request_s > self.retry_s:
                self._request(v, up, now_s)


Handler = Callable[[MissionVehicle, Any, float], None]


def _count(v: MissionVehicle, msg: Any, now_s: float) -> None:
    v.missions.handle_count(v, msg, now_s)


def _item_int(v: MissionVehicle, msg: Any, now_s: float) -> None:
    v.missions.handle_item(v, msg, now_s, True)


def _item(v: MissionVehicle, msg: Any, now_s: float) -> None:
    v.missions.handle_item(v, msg, now_s, False)


def _request_list(v: MissionVehicle, msg: Any, now_s: float) -> None:
    v.missions.handle_request_list(v, msg, now_s)


def _request_int(v: MissionVehicle, msg: Any, now_s: float) -> None:
    v.missions.handle_request(v, msg, now_s, True)


def _request(v: MissionVehicle, msg: Any, now_s: float) -> None:
    v.missions.handle_request(v, msg, now_s, False)


def _clear_all(v: MissionVehicle, msg: Any, now_s: float) -> None:
    v.missions.handle_clear_all(v, msg, now_s)


def _set_current(v: MissionVehicle, msg: Any, now_s: float) -> None:
    v.missions.handle_set_current(v, msg, now_s)


MESSAGES: dict[int, Handler] = {
    M.MAVLINK_MSG_ID_MISSION_COUNT: _count,
    M.MAVLINK_MSG_ID_MISSION_ITEM_INT: _item_int,
    M.MAVLINK_MSG_ID_MISSION_ITEM: _item,
    M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: _request_list,
    M.MAVLINK_MSG_ID_MISSION_REQUEST_INT: _request_int,
    M.MAVLINK_MSG_ID_MISSION_REQUEST: _request,
    M.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: _clear_all,
    M.MAVLINK_MSG_ID_MISSION_SET_CURRENT: _set_current,
}
"""Message id -> handler(vehicle, msg, now_s); the station's closing MISSION_ACK needs no answer."""
