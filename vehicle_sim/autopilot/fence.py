"""Geofences of one vehicle, pure: the fence plan's geometry and each firmware's breach bookkeeping.

A fence plan arrives by the mission protocol (mission_type FENCE) as items:
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION / _EXCLUSION (param1 = the polygon's vertex count; a
polygon is that many consecutive vertices), MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION / _EXCLUSION (param1 =
radius, m) and MAV_CMD_NAV_FENCE_RETURN_POINT, at x, y = lat, lon (degE7). `check_fence_item` says
whether one item can be stored (a MAV_MISSION_RESULT), `fence_plan_from_items` turns a whole plan into
`FencePlan` geometry in local north/east metres of home (None if its polygons do not add up).

`FenceMonitor` keeps which fences are breached (bits `ALT_MAX`, `CIRCLE`, `POLYGON`, ArduPilot's
FENCE_TYPE) and reports new breaches, as ArduPilot's AC_Fence::check does: a fence breached stays
breached (no new breach) until the vehicle is back inside; past a breached altitude or circle fence a
backup fence `BACKUP_DISTANCE_M` further out breaches anew. `breach_distance_m` is how far outside the
altitude and circle fences the last new breach was (ArduCopter lands past `GIVE_UP_DISTANCE_M`).
Nothing here reads a clock or touches bytes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim.geo import latlon_to_ned

__all__ = ["ALT_MAX", "BACKUP_DISTANCE_M", "CIRCLE", "FENCE_COMMANDS", "GIVE_UP_DISTANCE_M", "POLYGON",
           "FenceItem", "FenceMonitor", "FencePlan", "check_fence_item", "fence_names", "fence_plan_from_items",
           "point_in_polygon"]

M = mavlink
ALT_MAX, CIRCLE, POLYGON = 1, 2, 4
BACKUP_DISTANCE_M = 20.0     # AC_FENCE_ALT_MAX_BACKUP_DISTANCE, AC_FENCE_CIRCLE_RADIUS_BACKUP_DISTANCE
GIVE_UP_DISTANCE_M = 100.0   # AC_FENCE_GIVE_UP_DISTANCE: further out, ArduCopter lands at once

_POLY_IN = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
_POLY_OUT = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
_CIRCLE_IN = M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
_CIRCLE_OUT = M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
FENCE_COMMANDS = frozenset({_POLY_IN, _POLY_OUT, _CIRCLE_IN, _CIRCLE_OUT, M.MAV_CMD_NAV_FENCE_RETURN_POINT})
_GLOBAL_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_INT,
                            M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
Vertex = tuple[float, float]


class FenceItem(Protocol):
    """What the fence reads of a stored mission item (`mission_protocol.MissionItem`)."""

    @property
    def command(self) -> int: ...

    @property
    def frame(self) -> int: ...

    @property
    def param1(self) -> float: ...

    @property
    def x(self) -> int: ...

    @property
    def y(self) -> int: ...


def check_fence_item(item: FenceItem) -> int:
    """MAV_MISSION_RESULT of storing one fence item: a fence command in a global frame at a valid
    lat/lon, a polygon vertex of a polygon of >= 3 vertices, a circle of positive radius."""
    if item.command not in FENCE_COMMANDS:
        return int(M.MAV_MISSION_UNSUPPORTED)
    if item.frame not in _GLOBAL_FRAMES:
        return int(M.MAV_MISSION_UNSUPPORTED_FRAME)
    if not -900_000_000 <= item.x <= 900_000_000:
        return int(M.MAV_MISSION_INVALID_PARAM5_X)
    if not -1_800_000_000 <= item.y <= 1_800_000_000:
        return int(M.MAV_MISSION_INVALID_PARAM6_Y)
    if item.command in (_POLY_IN, _POLY_OUT) and not (math.isfinite(item.param1) and item.param1 >= 3):
        return int(M.MAV_MISSION_INVALID_PARAM1)
    if item.command in (_CIRCLE_IN, _CIRCLE_OUT) and not (math.isfinite(item.param1) and item.param1 > 0):
        return int(M.MAV_MISSION_INVALID_PARAM1)
    return int(M.MAV_MISSION_ACCEPTED)


@dataclass(frozen=True, slots=True)
class FencePlan:
    """Fence geometry in local north/east metres of home. Polygons: vertex tuples (north_m,
    east_m); circles: (north_m, east_m, radius_m)."""

    inclusion_polygons: tuple[tuple[Vertex, ...], ...] = ()
    exclusion_polygons: tuple[tuple[Vertex, ...], ...] = ()
    inclusion_circles: tuple[tuple[float, float, float], ...] = ()
    exclusion_circles: tuple[tuple[float, float, float], ...] = ()

    @property
    def has_zones(self) -> bool:
        """True if there is any polygon or circle (a lone return point is no fence)."""
        return bool(self.inclusion_polygons or self.exclusion_polygons
                    or self.inclusion_circles or self.exclusion_circles)

    def breached(self, north_m: float, east_m: float, union: bool = False) -> bool:
        """Outside the inclusion zones (outside any of them, ArduPilot; outside all of them with
        `union`, PX4 and ArduPilot's FENCE_OPTIONS bit 1) or inside an exclusion zone."""
        inside = [point_in_polygon(north_m, east_m, poly) for poly in self.inclusion_polygons]
        inside += [math.hypot(north_m - n, east_m - e) <= r for n, e, r in self.inclusion_circles]
        if inside and not (any(inside) if union else all(inside)):
            return True
        if any(point_in_polygon(north_m, east_m, poly) for poly in self.exclusion_polygons):
            return True
        return any(math.hypot(north_m - n, east_m - e) < r for n, e, r in self.exclusion_circles)


def point_in_polygon(north_m: float, east_m: float, vertices: Sequence[Vertex]) -> bool:
    """Even-odd rule (a crossing count of a ray towards +east); vertices: (north_m, east_m), open."""
    inside = False
    n = len(vertices)
    for i in range(n):
        n1, e1 = vertices[i]
        n2, e2 = vertices[(i + 1) % n]
        if (n1 > north_m) != (n2 > north_m):
            e_cross = e1 + (north_m - n1) * (e2 - e1) / (n2 - n1)
            if east_m < e_cross:
                inside = not inside
    return inside


def fence_plan_from_items(items: Sequence[FenceItem], home_lat_deg: float, home_lon_deg: float) -> FencePlan | None:
    """The plan's geometry, or None if a polygon is cut short or its vertices disagree on the count."""
    inc_poly: list[tuple[Vertex, ...]] = []
    exc_poly: list[tuple[Vertex, ...]] = []
    inc_circ: list[tuple[float, float, float]] = []
    exc_circ: list[tuple[float, float, float]] = []
    i = 0
    while i < len(items):
        item = items[i]
        here = latlon_to_ned(home_lat_deg, home_lon_deg, item.x / 1e7, item.y / 1e7)
        if item.command in (_POLY_IN, _POLY_OUT):
            count = int(item.param1)
            group = items[i:i + count]
            if len(group) != count or any(g.command != item.command or int(g.param1) != count for g in group):
                return None
            poly = tuple(latlon_to_ned(home_lat_deg, home_lon_deg, g.x / 1e7, g.y / 1e7) for g in group)
            (inc_poly if item.command == _POLY_IN else exc_poly).append(poly)
            i += count
            continue
        if item.command in (_CIRCLE_IN, _CIRCLE_OUT):
            (inc_circ if item.command == _CIRCLE_IN else exc_circ).append((here[0], here[1], float(item.param1)))
        i += 1
    return FencePlan(tuple(inc_poly), tuple(exc_poly), tuple(inc_circ), tuple(exc_circ))


class FenceMonitor:
    """Breached fences of one vehicle (`breached`: ALT_MAX | CIRCLE | POLYGON bits)."""

    def __init__(self) -> None:
        self.breached = 0
        self.breach_distance_m = 0.0
        self._alt_backup_m = 0.0
        self._circle_backup_m = 0.0

    def clear(self) -> None:
        """No fence enabled: nothing is breached."""
        self.breached = 0
        self._alt_backup_m = self._circle_backup_m = 0.0

    def check(self, enabled: int, alt_m: float, north_m: float, east_m: float, alt_max_m: float,
              radius_m: float, plan: FencePlan | None, union: bool = False, backup: bool = True) -> int:
        """Update the breaches of the `enabled` fences at this position (altitude above home, north
        and east of home, m); the new breaches as bits. Disabled fences are cleared."""
        new = 0
        self.breached &= enabled
        distance = 0.0
        if enabled & ALT_MAX:
            if alt_m >= alt_max_m:
                if not self.breached & ALT_MAX or (backup and self._alt_backup_m and alt_m >= self._alt_backup_m):
                    new |= ALT_MAX
                    self._alt_backup_m = alt_m + BACKUP_DISTANCE_M
                    distance = max(distance, alt_m - alt_max_m)
            else:
                self.breached &= ~ALT_MAX
                self._alt_backup_m = 0.0
        if enabled & CIRCLE:
            home_m = math.hypot(north_m, east_m)
            if home_m >= radius_m:
                if not self.breached & CIRCLE or (backup and self._circle_backup_m and home_m >= self._circle_backup_m):
                    new |= CIRCLE
                    self._circle_backup_m = home_m + BACKUP_DISTANCE_M
                    distance = max(distance, home_m - radius_m)
            else:
                self.breached &= ~CIRCLE
                self._circle_backup_m = 0.0
        if enabled & POLYGON and plan is not None:
            if plan.breached(north_m, east_m, union):
                if not self.breached & POLYGON:
                    new |= POLYGON
            else:
                self.breached &= ~POLYGON
        self.breached |= new
        if new:
            self.breach_distance_m = distance
        return new


def fence_names(bits: int) -> str:
    """ArduPilot's AC_Fence::get_fence_names: 'Max Alt fence', 'Max Alt and Polygon fences', ..."""
    names = [name for bit, name in ((ALT_MAX, "Max Alt"), (CIRCLE, "Circle"), (POLYGON, "Polygon")) if bits & bit]
    if not names:
        return ""
    text = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
    return text + (" fences" if len(names) > 1 else " fence")
