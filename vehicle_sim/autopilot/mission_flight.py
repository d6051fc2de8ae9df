"""The uploaded mission as the autopilot flies it: ArduCopter AUTO, PX4 AUTO.MISSION.

`MissionFlight` holds the stored mission (`load`), its current item and state, and, once per
physics step while the autopilot is in AUTO, `step` decides what the current item asks and when
it is done, flying through the autopilot's navigation primitives (`NavAutopilot`). What a ground
station hears of it is queued here (`reached`: MISSION_ITEM_REACHED seqs; `changed`: the current
item moved) and encoded by the mission protocol (`MissionProtocol.report`). Nothing here reads a
clock or touches bytes.

Items, as each firmware flies them (ArduCopter 4.5 mode_auto.cpp / AP_Mission; PX4 v1.14
navigator mission.cpp / mission_block.cpp):
- NAV_TAKEOFF: climb at the current position to the item's altitude (ArduCopter: at least 1 m
  above a landed vehicle; PX4: at least MIS_TAKEOFF_ALT, then on to the item's lat/lon and
  altitude). ArduCopter climbs only once "auto armed": after MAV_CMD_MISSION_START, a GUIDED
  takeoff, or with AUTO_OPTIONS bit 1 (no throttle stick here, so never from a raised throttle).
  PX4 inserts such a takeoff before a first WAYPOINT or LOITER_TIME flown from the ground (no
  MISSION_ITEM_REACHED for it).
- NAV_WAYPOINT: reached within WPNAV_RADIUS in 3D (ArduCopter) or within the item's acceptance
  radius (param2; NAV_ACC_RAD if 0) horizontally and NAV_MC_ALT_RAD vertically (PX4); then held
  param1 s (ArduCopter whole seconds). Lat/lon 0/0: where the vehicle is (or its last target);
  altitude 0: the current altitude (ArduCopter's loc_from_cmd).
- NAV_LOITER_TIME: as a waypoint (ArduCopter: 0/0 the stopping point), held param1 s.
- NAV_LAND: lat/lon given: fly there at the current altitude first, then descend. ArduCopter on
  touchdown disarms (unless a NAV_TAKEOFF follows) without reporting the item reached, and the
  disarm resets the mission to its first item; PX4 reports it reached once landed and disarms
  after COM_DISARM_LAND.
- NAV_RETURN_TO_LAUNCH: ArduCopter flies RTL inside AUTO (reached once landed at home); PX4 issues
  the command and commander switches to AUTO.RTL, leaving the mission.
- Other commands complete at once (DO_CHANGE_SPEED sets the horizontal speed; the rest are noted
  only). ArduCopter reports every completed command with MISSION_ITEM_REACHED and sends
  "Reached command #N" for waypoints and loiters; PX4 reports each item it reached.
- The end: ArduCopter marks the mission complete and holds in AUTO at its stopping point (in the
  air) or disarms (on the ground); PX4 reports "Mission finished, loitering" and commander switches
  to AUTO.LOITER, or "Mission finished, landed".
Seqs on the wire are the mission's as a download sees them (ArduCopter: item 0 is home, so the
first item is 1); `index` here counts the stored items from 0. Positions are local NED of the boot
origin (m); a relative altitude is above the ground (z = 0), an absolute one above mean sea level.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim.autopilot.personality import ARDUCOPTER, Personality
from vehicle_sim.geo import latlon_to_ned
from vehicle_sim.physics.dynamics import DynState

__all__ = ["ACTIVE", "COMPLETE", "NOT_STARTED", "MissionFlight", "NavAutopilot", "NavItem"]

M = mavlink
NOT_STARTED, ACTIVE, COMPLETE = (int(M.MISSION_STATE_NOT_STARTED), int(M.MISSION_STATE_ACTIVE),
                                 int(M.MISSION_STATE_COMPLETE))
_TAKEOFF, _WAYPOINT, _LOITER_TIME = M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME
_LAND, _RTL = M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_RETURN_TO_LAUNCH
_RELATIVE = frozenset({M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                       M.MAV_FRAME_GLOBAL_TERRAIN_ALT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})  # flat ground
_NAV = frozenset({_TAKEOFF, _WAYPOINT, _LOITER_TIME, _LAND, _RTL})
_NAV_LAST = M.MAV_CMD_NAV_LAST  # ArduPilot: ids up to this one are nav commands
Vec3 = tuple[float, float, float]

# Stages of the current item.
_BEGIN, _WAIT_THROTTLE, _CLIMB, _FLY, _HOLD, _TO_LAND, _DESCEND, _RETURN, _DONE = range(9)


class NavItem(Protocol):
    """What the flight reads of a stored item (`mission_protocol.MissionItem`)."""

    @property
    def frame(self) -> int: ...

    @property
    def command(self) -> int: ...

    @property
    def param1(self) -> float: ...

    @property
    def param2(self) -> float: ...

    @property
    def x(self) -> int: ...

    @property
    def y(self) -> int: ...

    @property
    def z(self) -> float: ...


class NavAutopilot(Protocol):
    """What the flight asks of the autopilot (`machine.Autopilot`)."""

    armed: bool
    landed: bool
    auto_armed: bool

    def setting(self, key: str) -> float: ...

    def set_setting(self, key: str, value: float) -> None: ...

    def nav_busy(self) -> bool: ...

    def nav_climb(self, alt_m: float, dyn: DynState) -> None: ...

    def nav_to(self, pos_ned_m: Vec3) -> None: ...

    def nav_land(self, dyn: DynState, aim_ned_m: tuple[float, float] | None = None) -> None: ...

    def nav_return(self, dyn: DynState) -> None: ...

    def nav_hold(self, dyn: DynState) -> None: ...

    def mission_disarm(self) -> None: ...

    def mission_end_loiter(self, dyn: DynState) -> None: ...

    def mission_rtl(self, dyn: DynState) -> None: ...

    def notify(self, kind: str, text: str) -> None: ...


class MissionFlight:
    """The mission of one vehicle as flown (see the module docstring); times vehicle s."""

    def __init__(self, personality: Personality, home_lat_deg: float, home_lon_deg: float, home_alt_m: float) -> None:
        self._copter = personality is ARDUCOPTER
        self._lat0, self._lon0, self._alt0 = home_lat_deg, home_lon_deg, home_alt_m
        self.items: tuple[NavItem, ...] = ()
        self.index = 0
        self.loaded = False          # ArduCopter: a nav command is loaded (else MISSION_CURRENT says 0)
        self.state = NOT_STARTED
        self.running = False         # in AUTO and not finished
        self.reached: list[int] = []  # wire seqs reached, not yet reported
        self.changed = False         # the current item moved, not yet reported
        self.streams_current = False  # PX4: MISSION_CURRENT at 10 Hz while a mission is stored
        self._stage = _BEGIN
        self._target: Vec3 = (0.0, 0.0, 0.0)
        self._hold_since_s: float | None = None

    # ---- what the station sees -------------------------------------------------------------
    @property
    def wire_seq(self) -> int:
        """MISSION_CURRENT.seq: the current item as a download numbers it."""
        if self._copter:
            return self.index + 1 if self.loaded else 0
        return self.index

    @property
    def total(self) -> int:
        """Items in the mission (ArduCopter's home excluded, as its MISSION_CURRENT.total)."""
        return len(self.items)

    def _wire(self, index: int) -> int:
        return index + 1 if self._copter else index

    def current_fields(self, in_auto: bool, seq: int | None = None) -> tuple[int, int, int, int]:
        """MISSION_CURRENT (seq, total, mission_state, mission_mode). ArduCopter
        (GCS_MAVLINK::send_mission_current): the total without home, NO_MISSION for home alone,
        mission_mode 1 in AUTO; PX4 v1.14 fills in the seq only."""
        seq = self.wire_seq if seq is None else seq
        if not self._copter:
            return seq, 0, 0, 0
        state = self.state if self.items else int(M.MISSION_STATE_NO_MISSION)
        return seq, len(self.items), state, int(in_auto)

    # ---- the station's requests ------------------------------------------------------------
    def load(self, items: Sequence[NavItem]) -> None:
        """A mission stored (or cleared). ArduCopter restarts a command it is flying; PX4 starts over."""
        self.items = tuple(items)
        self.streams_current = bool(self.items) and not self._copter
        if not self.items:
            self.index, self.loaded, self.state, self.running = 0, False, NOT_STARTED, False
        elif self._copter and self.running and self.index < len(self.items):
            self._stage = _BEGIN
        else:
            self.index, self._stage = 0, _BEGIN
            self.loaded = self._copter and self.running
        self.changed = True

    def set_current(self, wire_seq: int) -> bool:
        """MISSION_SET_CURRENT: False (nothing changes) outside the mission. ArduCopter's seq 0 is
        its first item; a mission in flight jumps there at once."""
        index = max(wire_seq - 1, 0) if self._copter else wire_seq
        if not 0 <= index < len(self.items):
            return False
        self.index, self._stage, self.changed = index, _BEGIN, True
        self.loaded = self._copter or self.loaded
        if self.state == COMPLETE:
            self.state = ACTIVE if self.running else NOT_STARTED
        return True

    # ---- the autopilot's side --------------------------------------------------------------
    def start(self) -> None:
        """AUTO entered (ArduCopter: at once; PX4: armed): resume the current item, or start over
        after a completed mission."""
        if not self.items:
            return
        if self.state == COMPLETE:
            self.index = 0
        self.state, self.running, self._stage, self.changed = ACTIVE, True, _BEGIN, True
        self.loaded = True

    def stop(self) -> None:
        """AUTO left: the mission stops where it is (resumed on the next start)."""
        self.running = False
        if self.state == ACTIVE:
            self.state = NOT_STARTED

    def reset(self) -> None:
        """ArduCopter's disarm: the mission goes back to its first item (AP_Mission::reset)."""
        if self.index or self.loaded:
            self.changed = True
        self.index, self._stage = 0, _BEGIN
        self.loaded = self.running

    def step(self, ap: NavAutopilot, now_s: float, dyn: DynState) -> None:
        """Once per physics step in AUTO: fly the current item, advance when it is done."""
        for _ in range(len(self.items) + 1):  # instant items complete in one step, bounded
            if not self.running or self.index >= len(self.items):
                return
            if not self._fly_item(ap, now_s, dyn):
                return
            self._advance(ap, dyn)

    def _advance(self, ap: NavAutopilot, dyn: DynState) -> None:
        self.reached.append(self._wire(self.index))
        if self.index + 1 < len(self.items):
            self.index += 1
            self._stage, self.changed = _BEGIN, True
            return
        self.state, self.running, self._stage = COMPLETE, False, _DONE
        if self._copter:
            if ap.landed:
                ap.mission_disarm()
            else:
                ap.nav_hold(dyn)
        elif ap.landed:
            ap.notify("info", "Mission finished, landed")
        else:
            ap.notify("info", "Mission finished, loitering")
            ap.mission_end_loiter(dyn)

    # ---- one item ----------------------------------------------------------------------------
    def _fly_item(self, ap: NavAutopilot, now_s: float, dyn: DynState) -> bool:
        """Fly the current item; True when it is done."""
        item = self.items[self.index]
        cmd = item.command
        if cmd not in _NAV:
            if cmd == M.MAV_CMD_DO_CHANGE_SPEED and item.param2 > 0.0:
                ap.set_setting("speed_xy_m_s", item.param2)
            return True
        if self._stage == _BEGIN:
            self._begin(ap, item, dyn)
        stage = self._stage
        p = dyn.pos_ned_m
        if stage == _WAIT_THROTTLE:
            if ap.armed and (ap.auto_armed or int(ap.setting("auto_options")) & 2):
                self._stage = _CLIMB
                ap.nav_climb(-self._target[2], dyn)
            return False
        if stage == _CLIMB:
            if ap.nav_busy():
                return False
            if self._copter:
                return True
            self._stage = _FLY  # PX4: on to the item's own position
            self._target = self._target_of(item, p)
            ap.nav_to(self._target)
            return False
        if stage == _TO_LAND:
            if self._within(ap, item, p, self._target):
                self._stage = _DESCEND  # the position target stays the landing point
                ap.nav_land(dyn, (self._target[0], self._target[1]))
            return False
        if stage == _DESCEND:
            if not ap.landed:
                return False
            if self._copter and not self._takeoff_next():
                ap.mission_disarm()  # no MISSION_ITEM_REACHED; the disarm resets the mission
                return False
            return True
        if stage == _RETURN:
            return ap.landed
        if stage == _FLY:
            if not self._within(ap, item, p, self._target):
                return False
            self._stage = _HOLD
            self._hold_since_s = now_s
        if self._stage == _HOLD:
            assert self._hold_since_s is not None
            if item.command == _TAKEOFF:
                hold_s = 0.0
            else:
                hold_s = float(int(item.param1)) if self._copter else max(item.param1, 0.0)
            if now_s - self._hold_since_s + 1e-9 < hold_s:
                return False
            if self._copter:
                ap.notify("info", f"Reached command #{self._wire(self.index)}")
            return True
        return False

    def _begin(self, ap: NavAutopilot, item: NavItem, dyn: DynState) -> None:
        p = dyn.pos_ned_m
        cmd = item.command
        self._hold_since_s = None
        if cmd == _TAKEOFF:
            self._begin_takeoff(ap, item, dyn)
        elif cmd == _LAND:
            if item.x == 0 and item.y == 0:
                self._stage = _DESCEND
                ap.nav_land(dyn)
            else:
                north, east = self._north_east(item)
                self._target = (north, east, p[2])
                self._stage = _TO_LAND
                ap.nav_to(self._target)
        elif cmd == _RTL:
            if self._copter:
                self._stage = _RETURN
                ap.nav_return(dyn)
            else:  # the command goes to commander, whose AUTO.RTL ends the mission (nothing reached)
                self.state, self.running, self._stage = NOT_STARTED, False, _DONE
                ap.mission_rtl(dyn)
        elif not self._copter and ap.landed:
            self._begin_px4_takeoff(ap, item, dyn)  # inserted before the item, reported with it
        else:
            self._target = self._target_of(item, p)
            self._stage = _FLY
            ap.nav_to(self._target)

    def _begin_takeoff(self, ap: NavAutopilot, item: NavItem, dyn: DynState) -> None:
        p = dyn.pos_ned_m
        if not self._copter:
            takeoff_m = max(self._alt_m(item, -p[2]), ap.setting("takeoff_alt_m"))
            if ap.landed or -p[2] <= takeoff_m - ap.setting("alt_acceptance_m"):
                self._begin_px4_takeoff(ap, item, dyn)
            else:  # PX4 in the air above the takeoff altitude: the takeoff is a waypoint
                self._target, self._stage = self._target_of(item, p), _FLY
                ap.nav_to(self._target)
            return
        alt_m = self._alt_m(item, -p[2])
        alt_m = max(alt_m, -p[2] + (1.0 if ap.landed else 0.0))
        self._target = (p[0], p[1], -alt_m)
        if ap.landed and not (ap.auto_armed or int(ap.setting("auto_options")) & 2):
            self._stage = _WAIT_THROTTLE  # takeoff_run: not auto armed, the motors stay at idle
            return
        self._stage = _CLIMB
        ap.nav_climb(alt_m, dyn)

    def _begin_px4_takeoff(self, ap: NavAutopilot, item: NavItem, dyn: DynState) -> None:
        """PX4's calculate_takeoff_altitude: the item's altitude, at least MIS_TAKEOFF_ALT above the
        ground; then the item's own position."""
        p = dyn.pos_ned_m
        alt_m = max(self._alt_m(item, -p[2]), ap.setting("takeoff_alt_m"))
        ap.notify("info", f"Takeoff to {alt_m:.1f} meters above home")
        self._target = (p[0], p[1], -alt_m)
        self._stage = _CLIMB
        ap.nav_climb(alt_m, dyn)

    # ---- geometry ----------------------------------------------------------------------------
    def _north_east(self, item: NavItem) -> tuple[float, float]:
        return latlon_to_ned(self._lat0, self._lon0, item.x / 1e7, item.y / 1e7)

    def _alt_m(self, item: NavItem, default_m: float) -> float:
        """The item's altitude above the ground (m); 0 keeps `default_m` (ArduCopter)."""
        if item.z == 0.0 and self._copter:
            return default_m
        return item.z if item.frame in _RELATIVE else item.z - self._alt0

    def _target_of(self, item: NavItem, here: Vec3) -> Vec3:
        """Where an item flies to: lat/lon 0/0 keeps the current target (or position)."""
        if item.x == 0 and item.y == 0:
            base = self._target if self._stage in (_FLY, _HOLD, _CLIMB) else here
            north, east = base[0], base[1]
        else:
            north, east = self._north_east(item)
        return north, east, -self._alt_m(item, -here[2])

    def _within(self, ap: NavAutopilot, item: NavItem, p: Vec3, target: Vec3) -> bool:
        dn, de, dd = p[0] - target[0], p[1] - target[1], p[2] - target[2]
        if self._copter:
            radius = ap.setting("wp_radius_m")
            return dn * dn + de * de + dd * dd <= radius * radius
        radius = item.param2 if item.command == _WAYPOINT and item.param2 > 0.0 else ap.setting("acceptance_radius_m")
        return math.hypot(dn, de) <= radius and abs(dd) <= ap.setting("alt_acceptance_m")

    def starts_with_takeoff(self) -> bool:
        """ArduCopter's AP_Mission::starts_with_takeoff_cmd: the first nav command from where the
        mission resumes (do commands and NAV_DELAY skipped) is a takeoff."""
        for item in self.items[self.index if self.loaded else 0:]:
            if item.command <= _NAV_LAST and item.command != M.MAV_CMD_NAV_DELAY:
                return bool(item.command == _TAKEOFF)
        return False

    def _takeoff_next(self) -> bool:
        """ArduCopter's continue_after_land_check_for_takeoff: the next nav command is a takeoff."""
        for item in self.items[self.index + 1:]:
            if item.command in _NAV:
                return bool(item.command == _TAKEOFF)
        return False
