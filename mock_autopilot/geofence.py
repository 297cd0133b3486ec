"""Geofence and rally points of the mock autopilot, sans-IO and pure: geometry, breach
detection, the uploaded fence and rally lists, and the choice of the return point.

Everything is in local metres (north, east) around the site origin and heights above the
(flat) ground; the vehicle converts the uploaded global items with
:func:`skymason.vehicles.geo.global_to_ned` before handing them here.

**The fence** (:class:`Fence`) is what both autopilots enforce:

- zones from a MISSION_TYPE_FENCE upload (:func:`parse_fence`): polygons of
  ``MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION`` / ``_EXCLUSION`` vertices (param1 = the
  polygon's vertex count, repeated on each of its vertices, which come one after the other) and
  circles ``MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION`` / ``_EXCLUSION`` (param1 = radius, metres).
  A point is inside when it is inside **every** inclusion zone and outside every exclusion
  zone, as PX4 (``Geofence::isInsidePolygonOrCircle``) and ArduPilot (``AC_PolyFence_loader::
  breached``) check it; ArduPilot's ``FENCE_OPTIONS`` bit 1 makes it *any* inclusion zone
  (``union=True``). ``MAV_CMD_NAV_FENCE_RETURN_POINT`` is stored and not used (ArduCopter
  and PX4 multicopters do not use it either);
- a maximum height above home (PX4 ``GF_MAX_VER_DIST``, ArduPilot ``FENCE_ALT_MAX``);
- a maximum horizontal distance from home (PX4 ``GF_MAX_HOR_DIST``, ArduPilot's
  ``FENCE_RADIUS`` circle).

Breach bits (:data:`BREACH_ALTITUDE`, :data:`BREACH_CIRCLE`, :data:`BREACH_POLYGON`) are
ArduPilot's ``AC_FENCE_TYPE_*`` values. :class:`FenceMonitor` turns positions into *new*
breaches (the rising edges an autopilot acts on), with ArduPilot's backup fences: once the
altitude or circle fence is breached, a second one 20 m further out triggers the action again.

**Rally points** (MISSION_TYPE_RALLY, ``MAV_CMD_NAV_RALLY_POINT``): :func:`return_point` is
the point RTL returns to, the closest of home and the rally points (PX4 ``RTL_TYPE`` 0; ArduPilot
``RALLY_INCL_HOME`` = 1 and ``RALLY_LIMIT_KM``).

>>> square = Polygon(((0, 0), (0, 10), (10, 10), (10, 0)), inclusion=True)
>>> fence = Fence(zones=(square, Circle((5, 5), 2.0, inclusion=False)), max_height_m=20.0)
>>> fence.breaches(1.0, 1.0, 5.0), fence.breaches(5.0, 5.0, 5.0), fence.breaches(1, 1, 25) == BREACH_ALTITUDE
(0, 4, True)
>>> round(fence.distance_outside(12.0, 5.0, 5.0), 6)
2.0
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink2

__all__ = [
    "BREACH_ALTITUDE", "BREACH_CIRCLE", "BREACH_POLYGON", "BREACH_NAMES", "Circle", "Fence", "FenceError",
    "FenceMonitor", "Polygon", "Zone", "breach_names", "parse_fence", "parse_rally", "point_in_polygon",
    "return_point", "validate_fence_items", "validate_rally_items",
]

M = mavlink2
BREACH_ALTITUDE = 1
"""The maximum height (ArduPilot ``AC_FENCE_TYPE_ALT_MAX``)."""
BREACH_CIRCLE = 2
"""The maximum distance from home (ArduPilot ``AC_FENCE_TYPE_CIRCLE``)."""
BREACH_POLYGON = 4
"""The uploaded inclusion/exclusion zones (ArduPilot ``AC_FENCE_TYPE_POLYGON``)."""
BREACH_NAMES = {BREACH_ALTITUDE: "Max Alt", BREACH_CIRCLE: "Circle", BREACH_POLYGON: "Polygon"}
BACKUP_DISTANCE_M = 20.0
"""ArduCopter's backup fence: 20 m beyond the point of a breach (``AC_FENCE_*_BACKUP_DISTANCE``)."""

POLYGON_COMMANDS = frozenset({M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION})
CIRCLE_COMMANDS = frozenset({M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION})
INCLUSION_COMMANDS = frozenset({M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION})
FENCE_COMMANDS = POLYGON_COMMANDS | CIRCLE_COMMANDS | {M.MAV_CMD_NAV_FENCE_RETURN_POINT}
GLOBAL_ITEM_FRAMES = frozenset({
    M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    M.MAV_FRAME_GLOBAL_TERRAIN_ALT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
})
"""Frames a fence or rally item may use (x/y latitude/longitude in degrees * 1e7), as in PX4."""
MAX_POLYGON_VERTICES = 1000


class FenceItem(Protocol):
    """What a fence or rally item needs (a :class:`~skymason.mock_autopilot.mission_protocol.MissionItem`)."""

    frame: int
    command: int
    param1: float
    x: int
    y: int
    z: float


ToLocal = Callable[[float, float], tuple[float, float]]
"""``(lat_deg, lon_deg) -> (north_m, east_m)`` around the site origin."""


class FenceError(ValueError):
    """A fence or rally list that cannot be used; ``result`` is the MISSION_ACK type to answer."""

    def __init__(self, message: str, result: int = M.MAV_MISSION_INVALID):
        super().__init__(message)
        self.result = result


# ------------------------------------------------------------------------ geometry ---
def point_in_polygon(n: float, e: float, vertices: Sequence[tuple[float, float]]) -> bool:
    """True if ``(n, e)`` is inside the simple polygon ``vertices`` (even-odd rule, PNPOLY as
    PX4's ``Geofence::insidePolygon``).

    >>> point_in_polygon(1, 1, [(0, 0), (0, 2), (2, 2), (2, 0)]), point_in_polygon(3, 1, [(0, 0), (0, 2), (2, 2), (2, 0)])
    (True, False)
    """
    inside = False
    j = len(vertices) - 1
    for i in range(len(vertices)):
        ni, ei = vertices[i]
        nj, ej = vertices[j]
        if (ei >= e) != (ej >= e) and n <= (nj - ni) * (e - ei) / (ej - ei) + ni:
            inside = not inside
        j = i
    return inside


def _segment_distance(n: float, e: float, a: tuple[float, float], b: tuple[float, float]) -> float:
    dn, de = b[0] - a[0], b[1] - a[1]
    length2 = dn * dn + de * de
    t = 0.0 if length2 == 0 else max(0.0, min(1.0, ((n - a[0]) * dn + (e - a[1]) * de) / length2))
    return math.hypot(n - (a[0] + t * dn), e - (a[1] + t * de))


@dataclass(frozen=True, slots=True)
class Polygon:
    """A fence polygon: ``vertices`` (north, east) metres, in order."""

    vertices: tuple[tuple[float, float], ...]
    inclusion: bool

    def contains(self, n: float, e: float) -> bool:
        return point_in_polygon(n, e, self.vertices)

    def boundary_distance(self, n: float, e: float) -> float:
        """Distance from ``(n, e)`` to the polygon's edges, metres."""
        vs = self.vertices
        return min(_segment_distance(n, e, vs[i - 1], vs[i]) for i in range(len(vs)))


@dataclass(frozen=True, slots=True)
class Circle:
    """A fence circle: ``centre`` (north, east) metres, ``radius_m``."""

    centre: tuple[float, float]
    radius_m: float
    inclusion: bool

    def contains(self, n: float, e: float) -> bool:
        return math.hypot(n - self.centre[0], e - self.centre[1]) < self.radius_m

    def boundary_distance(self, n: float, e: float) -> float:
        return abs(math.hypot(n - self.centre[0], e - self.centre[1]) - self.radius_m)


Zone = Polygon | Circle


@dataclass(frozen=True, slots=True)
class Fence:
    """What is enforced: ``zones`` (the uploaded fence), ``max_height_m`` above home and
    ``max_distance_m`` from ``home`` (``inf``: off), ``union`` (inside any inclusion zone
    suffices; ArduPilot ``FENCE_OPTIONS`` bit 1). ``enabled`` masks the breach types checked."""

    zones: tuple[Zone, ...] = ()
    max_height_m: float = math.inf
    max_distance_m: float = math.inf
    home: tuple[float, float] = (0.0, 0.0)
    union: bool = False
    enabled: int = BREACH_ALTITUDE | BREACH_CIRCLE | BREACH_POLYGON

    @property
    def active(self) -> bool:
        """True if anything can be breached."""
        return bool(self._checks())

    def _checks(self) -> int:
        m = 0
        if math.isfinite(self.max_height_m):
            m |= BREACH_ALTITUDE
        if math.isfinite(self.max_distance_m):
            m |= BREACH_CIRCLE
        if self.zones:
            m |= BREACH_POLYGON
        return m & self.enabled

    def inside_zones(self, n: float, e: float) -> bool:
        """Inside the uploaded zones (every inclusion zone, or any with ``union``; no exclusion zone)."""
        inclusions = [z for z in self.zones if z.inclusion]
        if any(z.contains(n, e) for z in self.zones if not z.inclusion):
            return False
        if not inclusions:
            return True
        if self.union:
            return any(z.contains(n, e) for z in inclusions)
        return all(z.contains(n, e) for z in inclusions)

    def breaches(self, n: float, e: float, height_m: float) -> int:
        """The breach bits of the point ``(n, e)`` at ``height_m`` above home (0: inside)."""
        checks = self._checks()
        out = 0
        if checks & BREACH_ALTITUDE and height_m >= self.max_height_m:
            out |= BREACH_ALTITUDE
        if checks & BREACH_CIRCLE and math.hypot(n - self.home[0], e - self.home[1]) >= self.max_distance_m:
            out |= BREACH_CIRCLE
        if checks & BREACH_POLYGON and not self.inside_zones(n, e):
            out |= BREACH_POLYGON
        return out

    def contains(self, n: float, e: float, height_m: float) -> bool:
        return self.breaches(n, e, height_m) == 0

    def distance_outside(self, n: float, e: float, height_m: float) -> float:
        """How far (metres) the point is beyond the fence it breaches (0 if inside): the
        largest of the altitude excess, the circle excess and the distance to the nearest
        boundary of a zone it is on the wrong side of."""
        checks = self._checks()
        d = 0.0
        if checks & BREACH_ALTITUDE:
            d = max(d, height_m - self.max_height_m)
        if checks & BREACH_CIRCLE:
            d = max(d, math.hypot(n - self.home[0], e - self.home[1]) - self.max_distance_m)
        if checks & BREACH_POLYGON and not self.inside_zones(n, e):
            gaps = [z.boundary_distance(n, e) for z in self.zones if not z.inclusion and z.contains(n, e)]
            outside = [z.boundary_distance(n, e) for z in self.zones if z.inclusion and not z.contains(n, e)]
            if outside and self.union and len(outside) == sum(z.inclusion for z in self.zones):
                gaps.append(min(outside))  # outside all of them: the nearest one is the way back
            elif outside and not self.union:
                gaps.extend(outside)
            d = max(d, max(gaps, default=0.0))
        return max(0.0, d)


def breach_names(bits: int) -> str:
    """ArduPilot's words for breach bits.

    >>> breach_names(BREACH_ALTITUDE | BREACH_POLYGON)
    'Max Alt and Polygon fences'
    """
    names = [BREACH_NAMES[b] for b in (BREACH_ALTITUDE, BREACH_CIRCLE, BREACH_POLYGON) if bits & b]
    if not names:
        return ""
    text = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
    return text + (" fences" if len(names) > 1 else " fence")


@dataclass(slots=True)
class FenceMonitor:
    """Breach state of one vehicle: ``update`` returns the breaches that are new (rising
    edges; with ``backup`` the altitude and circle fences trigger again each
    :data:`BACKUP_DISTANCE_M` further out, as ArduCopter's backup fences do)."""

    backup: bool = False
    breached: int = 0
    count: int = 0
    since_s: float = 0.0
    _alt_backup_m: float = math.inf
    _circle_backup_m: float = math.inf
    last_type: int = field(default=0)

    def update(self, fence: Fence, n: float, e: float, height_m: float, now_s: float) -> int:
        now = fence.breaches(n, e, height_m)
        new = now & ~self.breached
        if self.backup:
            if now & BREACH_ALTITUDE and height_m >= self._alt_backup_m:
                new |= BREACH_ALTITUDE
            dist = math.hypot(n - fence.home[0], e - fence.home[1])
            if now & BREACH_CIRCLE and dist >= self._circle_backup_m:
                new |= BREACH_CIRCLE
            if new & BREACH_ALTITUDE:
                self._alt_backup_m = height_m + BACKUP_DISTANCE_M
            if new & BREACH_CIRCLE:
                self._circle_backup_m = dist + BACKUP_DISTANCE_M
            if not now & BREACH_ALTITUDE:
                self._alt_backup_m = math.inf
            if not now & BREACH_CIRCLE:
                self._circle_backup_m = math.inf
        if new:
            if not self.breached:
                self.since_s = now_s
            self.count += 1
            self.last_type = new
        self.breached = now
        return new

    def clear(self) -> None:
        self.breached = 0
        self._alt_backup_m = self._circle_backup_m = math.inf


# ------------------------------------------------------------------- uploaded lists ---
def _check_frame(item: FenceItem, what: str) -> None:
    if item.frame not in GLOBAL_ITEM_FRAMES:
        raise FenceError(f"{what} item in frame {item.frame}: only global frames are supported", M.MAV_MISSION_UNSUPPORTED_FRAME)
    if not (-90e7 <= item.x <= 90e7 and -180e7 <= item.y <= 180e7):
        raise FenceError(f"{what} item at an impossible latitude/longitude", M.MAV_MISSION_INVALID_PARAM5_X)


def parse_fence(items: Sequence[FenceItem], to_local: ToLocal) -> list[Zone]:
    """The zones of a MISSION_TYPE_FENCE list; :class:`FenceError` if it is not a valid fence
    (an unknown command, a local frame, a polygon whose vertices do not come together with its
    vertex count, fewer than 3 vertices, a circle without a positive finite radius)."""
    zones: list[Zone] = []
    i = 0
    while i < len(items):
        it = items[i]
        cmd = it.command
        if cmd not in FENCE_COMMANDS:
            raise FenceError(f"fence item {i}: command {cmd} is not a fence command", M.MAV_MISSION_UNSUPPORTED)
        _check_frame(it, "fence")
        if cmd == M.MAV_CMD_NAV_FENCE_RETURN_POINT:
            i += 1
            continue
        if cmd in CIRCLE_COMMANDS:
            r = it.param1
            if not (math.isfinite(r) and r > 0):
                raise FenceError(f"fence item {i}: circle radius {r!r} (param1) must be positive", M.MAV_MISSION_INVALID_PARAM1)
            zones.append(Circle(to_local(it.x / 1e7, it.y / 1e7), float(r), cmd in INCLUSION_COMMANDS))
            i += 1
            continue
        count = it.param1
        if not (math.isfinite(count) and count == int(count) and 3 <= count <= MAX_POLYGON_VERTICES):
            raise FenceError(f"fence item {i}: a polygon needs 3 or more vertices (param1 = {count!r})", M.MAV_MISSION_INVALID_PARAM1)
        n = int(count)
        group = items[i:i + n]
        if len(group) < n or any(g.command != cmd or g.param1 != count for g in group):
            raise FenceError(f"fence items {i}..{i + n - 1}: a polygon's {n} vertices must follow one another "
                             "with the same command and vertex count", M.MAV_MISSION_INVALID_PARAM1)
        for g in group:
            _check_frame(g, "fence")
        zones.append(Polygon(tuple(to_local(g.x / 1e7, g.y / 1e7) for g in group), cmd in INCLUSION_COMMANDS))
        i += n
    return zones


def parse_rally(items: Sequence[FenceItem], to_local: ToLocal) -> list[tuple[float, float]]:
    """The rally points (north, east) of a MISSION_TYPE_RALLY list; :class:`FenceError` for
    anything but ``MAV_CMD_NAV_RALLY_POINT`` in a global frame."""
    out = []
    for i, it in enumerate(items):
        if it.command != M.MAV_CMD_NAV_RALLY_POINT:
            raise FenceError(f"rally item {i}: command {it.command} is not MAV_CMD_NAV_RALLY_POINT", M.MAV_MISSION_UNSUPPORTED)
        _check_frame(it, "rally")
        out.append(to_local(it.x / 1e7, it.y / 1e7))
    return out


def _identity(lat: float, lon: float) -> tuple[float, float]:
    return lat, lon


def _refusal(parse: Callable[[Sequence[FenceItem], ToLocal], object], items: Sequence[FenceItem]) -> FenceError | None:
    try:
        parse(items, _identity)
    except FenceError as exc:
        return exc
    return None


def validate_fence_items(items: Sequence[FenceItem]) -> FenceError | None:
    """The reason a fence upload is refused, or ``None`` (see :func:`parse_fence`)."""
    return _refusal(parse_fence, items)


def validate_rally_items(items: Sequence[FenceItem]) -> FenceError | None:
    """The reason a rally upload is refused, or ``None`` (see :func:`parse_rally`)."""
    return _refusal(parse_rally, items)


def return_point(position: tuple[float, float], home: tuple[float, float], rally: Sequence[tuple[float, float]], *,
                 include_home: bool = True, limit_m: float = 0.0) -> tuple[float, float]:
    """Where RTL returns: the rally point closest to ``position``, or ``home`` when it is
    closer (``include_home``, PX4's RTL_TYPE 0 and ArduPilot's RALLY_INCL_HOME = 1) or when there
    is no rally point. ``limit_m`` > 0 (ArduPilot RALLY_LIMIT_KM): a closest rally point further
    than that, with home closer, is not used.

    >>> return_point((0, 0), (10, 0), [(3, 4), (-8, 0)])
    (3, 4)
    >>> return_point((9, 0), (10, 0), [(3, 4)]), return_point((9, 0), (10, 0), [(3, 4)], include_home=False)
    ((10, 0), (3, 4))
    """
    if not rally:
        return home
    n, e = position
    best = min(rally, key=lambda p: math.hypot(p[0] - n, p[1] - e))
    d_best = math.hypot(best[0] - n, best[1] - e)
    d_home = math.hypot(home[0] - n, home[1] - e)
    if include_home and d_home < d_best:
        return home
    if limit_m > 0 and d_best > limit_m and d_home < d_best:
        return home
    return best
