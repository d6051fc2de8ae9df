"""Validation helpers for the mission config: typed field readers and cross-field checks.

Every failure is a :class:`gcs.errors.ConfigError` whose ``field`` is the dotted path of the
offending key (``vehicles[2].access_ned_m``) and whose message says what was found and what is
expected. Pure: no I/O except where a check is about a file (existence is checked here, loading in
``gcs.config``).
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping, Sequence
from typing import Any

from gcs.common.errors import ConfigError
from gcs.config.connection import EXPECTED, parse_connection
from gcs.config.limits import bounds

MISSING: Any = object()
"""Sentinel: the key is required (no default)."""

BOUNDARY_TOL_M = 0.01
"""How far (m) an access point may lie from the boundary of Q and still count as on it."""
ORTHOGONAL_TOL_RAD = math.radians(2.0)
"""How far (rad) x_B - x_E may lean from the edge normal and still count as orthogonal."""


def join(path: str, key: str | int) -> str:
    """The dotted path of ``key`` below ``path`` (``vehicles`` + 2 -> ``vehicles[2]``)."""
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


def type_name(value: object) -> str:
    """A user-facing name of a YAML value's type."""
    if value is None:
        return "null"
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
            list: "a list", dict: "a mapping"}.get(type(value), type(value).__name__)


def is_number(value: object) -> bool:
    """True for int/float but not bool (YAML's ``yes`` is not a gain)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def field_names(cls: type) -> tuple[str, ...]:
    """The field names of dataclass ``cls`` (a section's allowed keys)."""
    return tuple(cls.__dataclass_fields__)  # type: ignore[attr-defined]


def present(value: float | None) -> float:
    """``value`` read with a default, so never None (narrows the type)."""
    assert value is not None
    return value


class Section:
    """One YAML mapping being read: rejects unknown keys, reads typed fields by name."""

    def __init__(self, data: object, path: str, allowed: Sequence[str]) -> None:
        if not isinstance(data, Mapping):
            raise ConfigError(path or "<root>", f"expected a mapping, got {type_name(data)}")
        self.data: Mapping[Any, Any] = data
        self.path = path
        for key in data:
            if not isinstance(key, str) or key not in allowed:
                close = difflib.get_close_matches(str(key), list(allowed), n=1)
                hint = f"; did you mean '{close[0]}'?" if close else ""
                raise ConfigError(join(path, str(key)),
                                  f"unknown key '{key}'{hint} (allowed: {', '.join(allowed)})")

    def field(self, key: str) -> str:
        return join(self.path, key)

    def has(self, key: str) -> bool:
        return key in self.data and self.data[key] is not None

    def raw(self, key: str, default: Any = MISSING) -> Any:
        if key not in self.data:
            if default is MISSING:
                raise ConfigError(self.field(key), "required key is missing")
            return default
        return self.data[key]

    def flag(self, key: str, default: bool) -> bool:
        """A boolean (true/false only)."""
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise ConfigError(self.field(key), f"expected true or false, got {type_name(value)}")
        return value

    def number(self, key: str, default: Any = MISSING, *, gt: float | None = None,
               ge: float | None = None, le: float | None = None,
               optional: bool = False) -> float | None:
        """A real number (int or float, not bool) with optional bounds; None if optional."""
        value = self.raw(key, default)
        if value is None and optional:
            return None
        return check_number(value, self.field(key), gt=gt, ge=ge, le=le)

    def integer(self, key: str, default: Any = MISSING, *, ge: int | None = None,
                le: int | None = None, optional: bool = False) -> int | None:
        """An integer (not bool) with optional bounds; None if optional."""
        value = self.raw(key, default)
        if value is None and optional:
            return None
        return check_integer(value, self.field(key), ge=ge, le=le)

    def string(self, key: str, default: Any = MISSING, *, choices: Sequence[str] | None = None,
               optional: bool = False) -> str | None:
        """A string, optionally one of ``choices``; None if optional."""
        value = self.raw(key, default)
        if value is None and optional:
            return None
        field = self.field(key)
        if not isinstance(value, str):
            raise ConfigError(field, f"expected a string, got {type_name(value)}")
        if choices is not None and value not in choices:
            close = difflib.get_close_matches(value, list(choices), n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise ConfigError(field, f"'{value}' is not one of {', '.join(choices)}{hint}")
        return value

    def point(self, key: str, default: Any = MISSING, *,
              optional: bool = False) -> tuple[float, float] | None:
        """A 2-D point ``[a, b]`` of numbers; None if optional."""
        value = self.raw(key, default)
        if value is None and optional:
            return None
        return check_point(value, self.field(key))

    def points(self, key: str, default: Any = MISSING) -> tuple[tuple[float, float], ...]:
        """A list of 2-D points."""
        value = self.raw(key, default)
        field = self.field(key)
        if not isinstance(value, list):
            raise ConfigError(field, f"expected a list of [a, b] points, got {type_name(value)}")
        return tuple(check_point(p, join(field, i)) for i, p in enumerate(value))


def check_number(value: object, field: str, *, gt: float | None = None,
                 ge: float | None = None, le: float | None = None) -> float:
    """``value`` as a finite float within the bounds, or a ConfigError naming ``field``."""
    if not is_number(value):
        raise ConfigError(field, f"expected a number, got {type_name(value)}")
    try:
        out = float(value)  # type: ignore[arg-type]
    except OverflowError:  # an integer of hundreds of digits
        raise ConfigError(field, "expected a finite number, got an integer too large for "
                                 "a float") from None
    if not math.isfinite(out):
        raise ConfigError(field, f"expected a finite number, got {out}")
    if gt is not None and not out > gt:
        raise ConfigError(field, f"must be > {gt:g}, got {out:g}")
    if ge is not None and not out >= ge:
        raise ConfigError(field, f"must be >= {ge:g}, got {out:g}")
    if le is not None and not out <= le:
        raise ConfigError(field, f"must be <= {le:g}, got {out:g}")
    check_sensible(out, field)
    return out


def check_sensible(value: float, field: str) -> None:
    """``value`` within the field's physically sensible range (``gcs.config.limits``)."""
    low, high = bounds(field)
    if (low is not None and value < low) or (high is not None and value > high):
        raise ConfigError(field, f"{value:g} is outside the physically sensible range {_span(low, high)}")


def _span(low: float | None, high: float | None) -> str:
    return f"{'-inf' if low is None else f'{low:g}'} .. {'inf' if high is None else f'{high:g}'}"


def check_integer(value: object, field: str, *, ge: int | None = None,
                  le: int | None = None) -> int:
    """``value`` as an int within the bounds, or a ConfigError naming ``field``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(field, f"expected an integer, got {type_name(value)}")
    if ge is not None and value < ge:
        raise ConfigError(field, f"must be >= {ge}, got {value}")
    if le is not None and value > le:
        raise ConfigError(field, f"must be <= {le}, got {value}")
    low, high = bounds(field)
    if (low is not None and value < low) or (high is not None and value > high):
        shown = str(value) if abs(value) < 10**30 else f"an integer of {len(str(abs(value)))} digits"
        raise ConfigError(field, f"{shown} is outside the sensible range {_span(low, high)}")
    return value


MAX_COORDINATE = 1.0e7
"""Largest coordinate a point may have (|a|, |b|; 10,000 km in the mission frame): beyond it the
geometry overflows and means nothing."""


def check_point(value: object, field: str) -> tuple[float, float]:
    """A ``[a, b]`` pair of finite numbers, each within +-``MAX_COORDINATE``."""
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ConfigError(field, f"expected a point [a, b] of two numbers, got {value!r}")
    return (check_number(value[0], join(field, 0), ge=-MAX_COORDINATE, le=MAX_COORDINATE),
            check_number(value[1], join(field, 1), ge=-MAX_COORDINATE, le=MAX_COORDINATE))


# --- connection strings ------------------------------------------------------------------------

def check_connection(value: object, field: str) -> str:
    """``value`` if it is a connection string the link can open (the grammar:
    ``gcs.config.connection``), else a ConfigError naming ``field``."""
    if not isinstance(value, str):
        raise ConfigError(field, f"{EXPECTED}, got {type_name(value)}")
    parse_connection(value, field)
    return value


def check_connections_consistent(connections: Sequence[tuple[str, str]]) -> None:
    """Reject endpoint sets that cannot be opened together.

    The same string twice is one shared endpoint (many vehicles on one port: fine). Two
    different strings that bind the same local port (``udpin:0.0.0.0:14550`` and
    ``udpin:127.0.0.1:14550``), or one serial device at two baud rates, make no sense.
    """
    bound: dict[tuple[str, int], tuple[str, str]] = {}
    serial: dict[str, tuple[str, str]] = {}
    for field, conn in connections:
        spec = parse_connection(conn, field)
        if spec.listening:
            key = (spec.protocol, spec.port)
            if key in bound and bound[key][1] != conn and key[1] != 0:
                other_field, other = bound[key]
                raise ConfigError(field, f"'{conn}' binds {key[0]} port {key[1]}, already bound by "
                                         f"'{other}' at {other_field}; use the same string to share "
                                         "one endpoint, or another port")
            bound.setdefault(key, (field, conn))
        elif spec.kind == "serial":
            device = spec.device
            if device in serial and serial[device][1] != conn:
                other_field, other = serial[device]
                raise ConfigError(field, f"serial device {device} is opened as '{conn}' and as "
                                         f"'{other}' at {other_field}; one device, one setting")
            serial.setdefault(device, (field, conn))


# --- geometry ----------------------------------------------------------------------------------

def _point_segment_distance_m(p: tuple[float, float], a: Sequence[float],
                              b: Sequence[float]) -> float:
    ax, ay, bx, by = float(a[0]), float(a[1]), float(b[0]), float(b[1])
    dx, dy = bx - ax, by - ay
    length2 = dx * dx + dy * dy
    t = 0.0 if length2 == 0 else max(0.0, min(1.0, ((p[0] - ax) * dx + (p[1] - ay) * dy) / length2))
    return math.hypot(p[0] - (ax + t * dx), p[1] - (ay + t * dy))


def check_access_and_base(region: Any, access: tuple[float, float], base: tuple[float, float],
                          path: str) -> int:
    """x_E on the boundary of Q; x_B outside Q with x_B - x_E along the outward normal of the
    edge holding x_E (at a vertex, either edge). Returns the edge index holding x_E."""
    edges = [i for i, (a, b) in enumerate(region.edges)
             if _point_segment_distance_m(access, a, b) <= BOUNDARY_TOL_M]
    if not edges:
        nearest = min(_point_segment_distance_m(access, a, b) for a, b in region.edges)
        raise ConfigError(join(path, "access_ned_m"),
                          f"access point {list(access)} is not on the boundary of the region "
                          f"(it is {nearest:.3f} m from it; expected within {BOUNDARY_TOL_M} m)")
    if region.contains(base, BOUNDARY_TOL_M):
        raise ConfigError(join(path, "base_ned_m"),
                          f"base station {list(base)} is inside the region or on its boundary; "
                          "expected outside, beyond the access point along the edge normal")
    dn, de = base[0] - access[0], base[1] - access[1]
    dist = math.hypot(dn, de)
    angles = []
    for i in edges:
        normal = region.outward_normal(i)
        cos = (dn * float(normal[0]) + de * float(normal[1])) / dist
        angles.append(math.acos(max(-1.0, min(1.0, cos))))
    best = min(range(len(edges)), key=lambda k: angles[k])
    if angles[best] > ORTHOGONAL_TOL_RAD:
        normal = region.outward_normal(edges[best])
        raise ConfigError(join(path, "base_ned_m"),
                          f"base_ned_m - access_ned_m must be orthogonal to boundary edge "
                          f"{edges[best]} (outward normal [{float(normal[0]):.3f}, "
                          f"{float(normal[1]):.3f}]); it is {math.degrees(angles[best]):.1f} deg "
                          f"off (tolerance {math.degrees(ORTHOGONAL_TOL_RAD):.0f} deg)")
    return edges[best]


def segments_cross(p1: Sequence[float], p2: Sequence[float], q1: Sequence[float],
                   q2: Sequence[float], tol_m: float = 1e-9) -> bool:
    """True if closed segments p1-p2 and q1-q2 intersect (touching counts)."""
    def orient(a: Sequence[float], b: Sequence[float], c: Sequence[float]) -> float:
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    d1, d2 = orient(q1, q2, p1), orient(q1, q2, p2)
    d3, d4 = orient(p1, p2, q1), orient(p1, p2, q2)
    if ((d1 > tol_m and d2 < -tol_m) or (d1 < -tol_m and d2 > tol_m)) and \
            ((d3 > tol_m and d4 < -tol_m) or (d3 < -tol_m and d4 > tol_m)):
        return True
    return any(_point_segment_distance_m((float(p[0]), float(p[1])), a, b) <= tol_m for p, a, b in
               ((p1, q1, q2), (p2, q1, q2), (q1, p1, p2), (q2, p1, p2)))


# --- cross-field checks on parsed vehicles (duck-typed: gcs.config.VehicleConfig) --------------

def check_v_crit(vehicle: Any, model: Any, control: Any, path: str) -> None:
    """v_crit at the access point (t_E = 0, t_B = travel time x_E -> x_B, eq 24) must be below
    v_s, else the vehicle would be on the fail-safe law as soon as it enters Q."""
    import numpy as np

    from gcs.battery.budget import critical_voltage_v, travel_time_s
    from gcs.common.errors import BatteryModelError

    field = join(path, "battery_model")
    dist_m = math.dist(vehicle.base_ned_m, vehicle.access_ned_m)
    try:
        with np.errstate(all="ignore"):  # absurd (huge) distances or gains: judged by the result
            t_b = travel_time_s(dist_m, control.kappa, vehicle.speed_limit_m_s,
                                control.arrive_radius_m)
            v_crit = float(critical_voltage_v(model, control.v_empty_v, 0.0, t_b, control.margin_s))
    except BatteryModelError as exc:
        raise ConfigError(field, f"cannot compute v_crit at the access point: {exc}") from exc
    if not math.isfinite(v_crit):
        raise ConfigError(field, "cannot compute v_crit at the access point (distances, gains or "
                                 "margin_s out of any usable range)")
    if v_crit >= control.v_s_v:
        raise ConfigError(field, f"v_crit at the access point is {v_crit:.3f} V >= control.v_s_v "
                                 f"({control.v_s_v:g} V): the battery model leaves no time to "
                                 "cover; lower margin_s or v_empty_v, move the base closer, or "
                                 "raise v_s_v")


def check_fleet_geometry(vehicles: Sequence[Any], arrive_radius_m: float) -> None:
    """Distinct access points and base stations (>= 2 arrive radii apart); no two x_B -> x_E
    paths cross at altitudes closer than 0.5 m."""
    sep = 2.0 * arrive_radius_m
    for j, b in enumerate(vehicles):
        for i, a in enumerate(vehicles[:j]):
            for key in ("access_ned_m", "base_ned_m"):
                if math.dist(getattr(a, key), getattr(b, key)) < sep:
                    raise ConfigError(f"vehicles[{j}].{key}",
                                      f"is within {sep:g} m of vehicles[{i}].{key}; each vehicle "
                                      "needs its own")
            if abs(a.altitude_m - b.altitude_m) < 0.5 and segments_cross(
                    a.base_ned_m, a.access_ned_m, b.base_ned_m, b.access_ned_m):
                raise ConfigError(f"vehicles[{j}].base_ned_m",
                                  f"path base -> access crosses vehicles[{i}]'s at the same "
                                  "altitude; move a base station or separate the altitudes by "
                                  ">= 0.5 m")
