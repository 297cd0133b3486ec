"""Airspace reservations: a UAV moves only along a route granted clear of every other UAV's.

Sans-IO, like the planner: it takes positions and answers yes or no. Each UAV holds one
reservation, a *route*: the polyline from where it is along the legs it was granted still to
fly, ending at the point where it then stays until its next grant. A reservation is a swept
volume, not a schedule: it holds whatever the UAV's speed, its stops, an outage in the middle
of a leg or a real autopilot's timing. A request for a new route from where the UAV is is
granted only if the protected volumes (:class:`~skymason.planner.separation.Separation`, with a
margin) swept along it stay apart from those swept along every other UAV's reservation; as
the UAV flies, its reservation shrinks to what is left (:meth:`AirspaceReservations.progress`),
never grows. Every reservation being separated from every other is thus an invariant, and a
UAV always inside its own reservation never loses separation. A UAV refused waits where it
is, which is itself reserved, and asks again.

Granting covers all three places where UAVs meet: the stock (each UAV has its own pick pad,
:func:`stock_pads`, so waits there are rare), the transit between stock and wall, and the
wall work zones (a slot's neighbourhood out to the separation distance is wherever a UAV
working there is). :class:`AirspacePlan` offers the routes worth asking for, shortest first:
the straight line; the same with a square exit from and entry to the wall; over each of a
few shared transit layers (``height_m``, the margin and 0.5 m apart, above everything worked
on), lowest first. A UAV that has
waited too long for a grant parks above all the layers, which breaks any circle of UAVs
waiting for each other. A UAV presumed failed keeps its reservation until :meth:`release`
(after its completion belief has run out, or its loss is certain), never before: a silent UAV
may still be in the air on what it was granted. Positions are local NED metres.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from skymason.planner.geometry import Ned
from skymason.planner.separation import DEFAULT_SEPARATION, Separation
from skymason.planner.errors import StructureError
from skymason.planner.durations import slot_approach
from skymason.planner.structure import Brick, Structure

__all__ = ["AirspaceReservations", "AirspacePlan", "stock_pads", "segments_conflict", "routes_conflict"]

_CELL_M = 0.5
"""A point within this of a slot (horizontally) is at the wall; also the slot grid's cell."""


def _clip(poly: list[tuple[float, float]], a: float, b: float, c: float) -> list[tuple[float, float]]:
    """The part of convex polygon ``poly`` in the half-plane a*s + b*t <= c."""
    out: list[tuple[float, float]] = []
    for i, p in enumerate(poly):
        q = poly[(i + 1) % len(poly)]
        fp, fq = a * p[0] + b * p[1] - c, a * q[0] + b * q[1] - c
        if fp <= 0:
            out.append(p)
        if (fp < 0 < fq) or (fq < 0 < fp):
            x = fp / (fp - fq)
            out.append((p[0] + x * (q[0] - p[0]), p[1] + x * (q[1] - p[1])))
    return out


def segments_conflict(a0: Ned, a1: Ned, b0: Ned, b1: Ned, sep: Separation) -> bool:
    """Do the protected volumes swept along segment ``a0``-``a1`` and segment ``b0``-``b1``
    overlap: is there a point of each less than ``sep.horizontal_m`` apart horizontally and
    at most ``sep.height_m`` vertically? Exact: the pairs of points within the height form a
    convex polygon of the two segments' parameters, on which the squared horizontal distance,
    a convex quadratic, is least at its stationary point or on an edge. A point is a segment
    of length zero.

    >>> segments_conflict(Ned(0, -5, -3), Ned(0, 5, -3), Ned(-5, 1, -3), Ned(5, 1, -3), Separation())
    True
    >>> segments_conflict(Ned(0, -5, -3), Ned(0, 5, -3), Ned(-5, 1, -6), Ned(5, 1, -6), Separation())
    False
    >>> segments_conflict(Ned(0, 0, 0), Ned(0, 0, -10), Ned(2, 0, -5), Ned(2, 0, -5), Separation())
    True
    """
    # horizontal difference D(s, t) = c + s*u - t*w; vertical difference g(s, t) = cz + s*uz - t*wz
    c = (a0.north_m - b0.north_m, a0.east_m - b0.east_m)
    u = (a1.north_m - a0.north_m, a1.east_m - a0.east_m)
    w = (b1.north_m - b0.north_m, b1.east_m - b0.east_m)
    cz, uz, wz = a0.down_m - b0.down_m, a1.down_m - a0.down_m, b1.down_m - b0.down_m
    h = sep.height_m
    poly = _clip(_clip([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)], uz, -wz, h - cz), -uz, wz, h + cz)
    if not poly:
        return False
    limit = sep.horizontal_m ** 2

    def f(s: float, t: float) -> float:
        dn, de = c[0] + s * u[0] - t * w[0], c[1] + s * u[1] - t * w[1]
        return dn * dn + de * de

    best = min(f(*p) for p in poly)
    if best < limit:
        return True
    uu, ww, uw = u[0] * u[0] + u[1] * u[1], w[0] * w[0] + w[1] * w[1], u[0] * w[0] + u[1] * w[1]
    cu, cw = c[0] * u[0] + c[1] * u[1], c[0] * w[0] + c[1] * w[1]
    for i, p in enumerate(poly):  # each edge p -> q: a quadratic in x in [0, 1]
        q = poly[(i + 1) % len(poly)]
        ds, dt = q[0] - p[0], q[1] - p[1]
        dn, de = ds * u[0] - dt * w[0], ds * u[1] - dt * w[1]
        qq = dn * dn + de * de
        if qq > 1e-18:
            rn, re = c[0] + p[0] * u[0] - p[1] * w[0], c[1] + p[0] * u[1] - p[1] * w[1]
            x = min(1.0, max(0.0, -(rn * dn + re * de) / qq))
            best = min(best, f(p[0] + x * ds, p[1] + x * dt))
    det = uu * ww - uw * uw
    if det > 1e-12:  # the stationary point of the quadratic, if inside the polygon
        s_, t_ = (-cu * ww + cw * uw) / det, (cw * uu - cu * uw) / det
        inside = all((q[0] - p[0]) * (t_ - p[1]) - (q[1] - p[1]) * (s_ - p[0]) >= -1e-12
                     for p, q in zip(poly, poly[1:] + poly[:1]))
        if inside:
            best = min(best, f(s_, t_))
    return best < limit


def _box(a: Ned, b: Ned) -> tuple[float, float, float, float, float, float]:
    return (min(a.north_m, b.north_m), max(a.north_m, b.north_m), min(a.east_m, b.east_m), max(a.east_m, b.east_m),
            min(a.down_m, b.down_m), max(a.down_m, b.down_m))


def routes_conflict(ra: Sequence[Ned], rb: Sequence[Ned], sep: Separation) -> bool:
    """Do the volumes swept along two routes (polylines, one point: a hover) overlap? Pairs
    of legs whose bounding boxes are further apart than the protected volume are skipped
    before the exact test (:func:`segments_conflict`)."""
    la = list(zip(ra, ra[1:])) or [(ra[0], ra[0])]
    lb = list(zip(rb, rb[1:])) or [(rb[0], rb[0])]
    h, v = sep.horizontal_m, sep.height_m
    boxes_b = [_box(b0, b1) for b0, b1 in lb]
    for a0, a1 in la:
        n0, n1, e0, e1, d0, d1 = _box(a0, a1)
        for (b0, b1), (m0, m1, f0, f1, g0, g1) in zip(lb, boxes_b):
            if m0 - n1 >= h or n0 - m1 >= h or f0 - e1 >= h or e0 - f1 >= h or g0 - d1 > v or d0 - g1 > v:
                continue
            if segments_conflict(a0, a1, b0, b1, sep):
                return True
    return False


def stock_pads(stock: Ned, n: int, separation: Separation = DEFAULT_SEPARATION, margin_m: float = 0.5) -> list[Ned]:
    """``n`` pick pads in a row through the stock point along east, centred on it, spaced
    twice the separation radius plus ``margin_m`` apart (local NED metres).

    >>> [round(p.east_m, 2) for p in stock_pads(Ned(0, 0, 0), 3)]
    [-3.5, 0.0, 3.5]
    """
    step = separation.horizontal_m + margin_m
    return [Ned(stock.north_m, stock.east_m + step * (k - (n - 1) / 2.0), stock.down_m) for k in range(n)]


class AirspaceReservations:
    """The reservations of a fleet (module docstring). ``margin_m`` widens the protected
    volumes of every check: a simulated vehicle flies its route exactly (5 cm keep rounding
    from turning a route that just touches another into a loss); a real one needs its
    tracking error and arrival tolerance."""

    def __init__(self, separation: Separation = DEFAULT_SEPARATION, margin_m: float = 0.05) -> None:
        self.separation = separation
        self.margin_m = margin_m
        self._check = Separation(separation.radius_m + margin_m / 2, separation.height_m + margin_m)
        self._routes: dict[int, tuple[Ned, ...]] = {}
        self._waiting: dict[int, tuple[float, tuple[Ned, ...]]] = {}  # uav -> (ticket, the route it waits for)
        self._leaving: set[int] = set()  # UAVs flying a way out (:meth:`leave`)
        self.above_waits: dict[int, tuple[Ned, tuple[Ned, ...]]] = {}
        """UAVs waiting above a slot for their way down: uav -> (where it waits, the rest of its
        visit from there). A UAV goes to wait above a slot only where it and those already
        waiting so cannot block each other's way down (:meth:`may_wait_above`)."""
        self.granted = 0
        self.refused = 0
        self.version = 0
        """Bumped whenever airspace is given back (a reservation shrinks or ends) or a waiter
        leaves the queue: the only changes after which a refused request can be granted."""
        self.listeners: list[Callable[[], None]] = []
        """Called after every bump of :attr:`version` (a runtime wakes its waiting UAVs)."""

    def request(self, uav: int, route: Sequence[Ned], ticket: float | None = None,
                way_out: int | None = None) -> bool:
        """May ``uav`` fly ``route`` (``route[0]`` is where it is) and then stay at its end?
        All its legs are granted together, or none: a UAV never stops half-way, above a
        column others must use.

        With ``ticket`` (e.g. the mission time the UAV first asked), the request queues: it is
        also refused while an older ticket of another UAV waits for a route that conflicts
        with it, and on refusal it waits in the queue (its oldest ticket kept) until granted
        or :meth:`withdraw`. Granting in ticket order among conflicting requests is
        prioritized planning: nobody is overtaken for ever by later requests for the same air,
        and a request never waits for a younger one. Nor does it wait for an older one that
        waits for the air it holds itself: that one cannot move before this one does (a
        circular wait the campaign found: UAVs at their holding points and UAVs bound for
        their pads, each queued behind the other).

        With ``way_out`` (an index into ``route``), the points from there on are the UAV's
        way out of where it will work: they are checked against every other reservation but
        those of UAVs :meth:`leave`-ing (whose routes only shrink, and will be gone by the
        time this way out is flown: it is asked for again then, with :meth:`leave`)."""
        r = tuple(route)
        if not r:
            raise ValueError("a route has at least the point where the UAV is")
        main, tail = (r, ()) if way_out is None else (r[:way_out + 1], r[way_out:])
        for other, held in self._routes.items():
            if other != uav and (routes_conflict(main, held, self._check) or (
                    tail and other not in self._leaving and routes_conflict(tail, held, self._check))):
                return self._refuse(uav, r, ticket)
        if ticket is not None:
            mine = self._waiting.get(uav, (ticket, r))[0]
            here = self._routes.get(uav)
            for other, (t, wanted) in self._waiting.items():
                if other != uav and (t, other) < (mine, uav) and routes_conflict(r, wanted, self._check):
                    if here is not None and routes_conflict(wanted, here, self._check):
                        continue  # the older one waits for the air this UAV holds: let it move, or neither ever does
                    return self._refuse(uav, r, ticket)
        self._routes[uav] = r
        self._leaving.discard(uav)
        self.granted += 1
        if self._waiting.pop(uav, None) is not None:
            self._changed()
        return True

    def leave(self, uav: int, route: Sequence[Ned]) -> bool:
        """``uav`` asks to fly its *way out* ``route`` (from where it is) now: granted as
        :meth:`request` grants, and then it is *leaving*: a way out asked for later (the tail
        of another UAV's visit, ``way_out``) is not held up by its route, which only shrinks
        from now on and is flown without a stop. A way out may so be granted over the air
        another UAV is leaving; it is asked for again, whole, before it is flown (this
        method), and granted once the other has flown out of it."""
        if not self.request(uav, route):
            return False
        self._leaving.add(uav)
        return True

    def free(self, uav: int, route: Sequence[Ned], way_out: int | None = None) -> bool:
        """Would :meth:`request` grant ``route`` now, queue aside? Changes nothing."""
        r = tuple(route)
        main, tail = (r, ()) if way_out is None else (r[:way_out + 1], r[way_out:])
        return not any(other != uav and (routes_conflict(main, held, self._check) or (
            tail and other not in self._leaving and routes_conflict(tail, held, self._check)))
            for other, held in self._routes.items())

    def _refuse(self, uav: int, route: tuple[Ned, ...], ticket: float | None) -> bool:
        self.refused += 1
        if ticket is not None:
            old = self._waiting.get(uav)
            # the first refusal's route is what it waits for (its preferred one), the ticket its oldest
            self._waiting[uav] = (ticket, route) if old is None else (min(old[0], ticket), old[1])
        return False

    def withdraw(self, uav: int) -> None:
        """``uav`` no longer waits (it was granted another route, gave up, or is lost)."""
        if self._waiting.pop(uav, None) is not None:
            self._changed()

    def waiting(self) -> dict[int, float]:
        """The UAVs waiting in the queue, with their tickets."""
        return {u: t for u, (t, _) in self._waiting.items()}

    def progress(self, uav: int, rest: Sequence[Ned]) -> None:
        """``uav`` has flown part of its route: its reservation becomes ``rest`` (where it is,
        then what is left). It only shrinks: ``rest`` is part of what was granted."""
        if uav in self._routes and rest:
            self._routes[uav] = tuple(rest)
            self._changed()

    def held(self, uav: int) -> tuple[Ned, ...] | None:
        """What ``uav`` holds now (``None``: nothing, it is not in the air)."""
        return self._routes.get(uav)

    def may_wait_above(self, uav: int, above: Ned, down: Sequence[Ned]) -> bool:
        """Could ``uav`` wait at ``above`` for its way ``down`` without a circle of waits: no
        UAV already waiting above a slot is in the way of ``down``, nor ``above`` in the way of
        theirs? (Two UAVs waiting above neighbouring slots, each in the other's way down, wait
        for ever: the campaign found it.)"""
        mine = tuple(down)
        return not any(other != uav and (routes_conflict(mine, (at,), self._check)
                                         or routes_conflict(theirs, (above,), self._check))
                       for other, (at, theirs) in self.above_waits.items())

    def release(self, uav: int) -> None:
        """``uav`` is out of the air (landed, or certainly lost): its reservation ends."""
        self.above_waits.pop(uav, None)
        gone = self._routes.pop(uav, None) is not None
        self._leaving.discard(uav)
        if (self._waiting.pop(uav, None) is not None) or gone:
            self._changed()

    def _changed(self) -> None:
        self.version += 1
        for listener in self.listeners:
            listener()


@dataclass
class AirspacePlan:
    """The site's airspace for ``n`` UAVs: a pick pad and a holding point per UAV, at most
    ``max_layers`` shared transit layers, two parking levels above them, and the routes
    between (module docstring). Altitudes are
    ``down_m`` values (negative up), local NED metres; ``hover_m`` and ``approach_m`` are how
    high above the pads and the slots UAVs work. ``margin_m`` is the reservations' (the
    plan's points are that much further apart, so that they can all be held at once)."""

    structure: Structure
    n: int
    separation: Separation = DEFAULT_SEPARATION
    clearance_m: float = 0.1
    margin_m: float = 0.05
    max_layers: int = 3
    approach_m: float = 1.0
    hover_m: float = 2.0
    pads: list[Ned] = field(init=False)
    top_down_m: float = field(init=False)
    step_m: float = field(init=False)

    def __post_init__(self) -> None:
        s = self.structure
        self.gap_m = self.separation.horizontal_m + self.margin_m + 0.5
        self.pads = self._pads()
        # the layers clear every point where a UAV works (pad hovers, approach points) by a
        # protected height and a margin: a UAV at its layer never meets one at work
        highest = min([s.stock.down_m - self.hover_m] + [b.pose.position.down_m - self.approach_m for b in s.bricks])
        self.step_m = self.separation.height_m + self.margin_m + 0.5
        self.layers = max(1, min(self.n, self.max_layers))
        self.top_down_m = highest - self.step_m - self.clearance_m
        # the holding points clear every approach point by a protected height (a UAV there is
        # apart from any UAV at work below it), and no more: a visit's climb and descent are short
        work = min([b.pose.position.down_m - self.approach_m for b in s.bricks] + [s.stock.down_m - self.hover_m])
        self.hold_down_m = work - self.separation.height_m - self.margin_m - self.clearance_m
        self.holds = self._holding_points()
        self._slot_cells: dict[tuple[int, int], list[Ned]] = {}
        for b in s.bricks:
            q = b.pose.position
            self._slot_cells.setdefault((math.floor(q.north_m / _CELL_M), math.floor(q.east_m / _CELL_M)), []).append(q)

    def _pads(self) -> list[Ned]:
        """The structure's own pick pads (the first ``n``), else a row through the stock
        point (:func:`stock_pads`). Pads closer than the separation cannot both be worked."""
        s = self.structure
        if not s.pads:  # the row through the stock point, the middle pads to the lowest UAV numbers
            row = stock_pads(s.stock, self.n, self.separation, self.margin_m + 0.5)
            mid = (self.n - 1) / 2.0
            return [row[k] for k in sorted(range(self.n), key=lambda k: (abs(k - mid), -k))]
        if len(s.pads) < self.n:
            raise StructureError(f"{self.n} UAVs need {self.n} pick pads; the structure has {len(s.pads)} "
                                 "(add pads, or leave them out for a row laid out through the stock point)",
                                 rule="pads", source=s.name)
        pads = list(s.pads[:self.n])
        for i, a in enumerate(pads):
            for j in range(i + 1, len(pads)):
                d = a.horizontal_distance_to(pads[j])
                if d < self.separation.horizontal_m + self.margin_m:
                    raise StructureError(f"pick pads {i + 1} and {j + 1} are {d:.2f} m apart, closer than the "
                                         f"separation and its margin ({self.separation.horizontal_m + self.margin_m:g} "
                                         "m): two UAVs cannot work both", rule="pads", source=s.name)
        return pads

    def _holding_points(self) -> list[Ned]:
        """Where each UAV waits near the wall, with its brick, for its visit: a row of points
        parallel to the pads (each behind its own pad, toward the wall), as close to the wall
        as it can be while clear of every column a UAV climbs or descends in (pads, spawn
        points, slots) by the separation plus a margin, at :attr:`hold_down_m`, a protected
        height above every approach point and pad hover point (so a holding point may be
        closer to a pad than the separation). A UAV waiting there is in nobody's way: visits
        pass under it, at work height, or beside it."""
        gap = self.gap_m
        # a protected height above every pad hover and approach point, the row need only be
        # clear of the columns UAVs fly up and down in to its altitude: the slots' (a visit
        # comes down from above a slot) and the take-off columns
        columns = [self.spawn(k) for k in range(1, self.n + 1)] + [b.pose.position for b in self.structure.bricks]
        stock = self.structure.stock
        wall = self.structure.base_middle
        toward = 1.0 if wall.north_m >= stock.north_m else -1.0
        nearest = min(toward * (b.pose.position.north_m - stock.north_m) for b in self.structure.bricks)
        steps = [nearest - gap - 0.25 * k for k in range(0, int(max(nearest - gap, 0.0) / 0.25) + 1)]
        steps += [-gap * k for k in range(1, 200)]  # else rows away from the wall, behind the pads
        for along in steps:
            north = stock.north_m + toward * along
            row = [Ned(north, p.east_m, p.down_m) for p in self.pads]
            if all(min(h.horizontal_distance_to(c) for c in columns) >= gap for h in row):
                return [Ned(h.north_m, h.east_m, self.hold_down_m) for h in row]
        raise ValueError("no room for the UAVs' holding points around this site")

    def above(self, brick: Brick) -> Ned:
        """The point above ``brick``'s approach point at the holding altitude: where a UAV
        waits for the slot's zone while another works in it (a protected height above it)."""
        a = slot_approach(brick, self.approach_m)
        return Ned(a.north_m, a.east_m, self.hold_down_m)

    def to_above(self, uav: int, start: Ned, brick: Brick) -> list[list[Ned]]:
        """The ways from ``start`` (a holding point) to :meth:`above` ``brick``'s slot: level
        at the holding altitude, or up a protected height, level there (over the other
        holding points), and down."""
        a = self.above(brick)
        up = Ned(start.north_m, start.east_m, start.down_m - self.step_m)
        return [[a], [up, Ned(a.north_m, a.east_m, up.down_m), a]]

    def visits(self, uav: int, brick: Brick) -> list[tuple[str, list[Ned], list[Ned]]]:
        """The ways to visit ``brick``'s slot from UAV ``uav``'s holding point:
        ``(kind, inbound, outbound)``, ``inbound`` ending at the slot's approach point (the
        release is made there, its column down to the slot reserved with it), ``outbound``
        back to the holding point. In: ``over`` (level at the holding altitude to
        :meth:`above` the slot, then straight down: the first leg may be flown, and waited
        at the end of, while another UAV works below) or ``under`` (straight down at the
        holding point, then level at the approach height). Out: always under (level at the
        approach height, then up at the holding point), so that a UAV leaving never climbs
        into one waiting above the wall. Every leg is level or vertical."""
        h = self.holds[uav - 1]
        a = slot_approach(brick, self.approach_m)
        under_out = self.way_out(uav, brick)
        if a.horizontal_distance_to(h) < 0.05:
            return [("straight", [a], under_out)]
        return [("over", [self.above(brick), a], under_out),
                ("under", [Ned(h.north_m, h.east_m, a.down_m), a], under_out)]

    def pad_hover(self, uav: int) -> Ned:
        """Where UAV ``uav`` grasps, and waits between tasks: ``hover_m`` above its pad."""
        return self.pads[uav - 1].above(self.hover_m)

    def way_out(self, uav: int, brick: Brick) -> list[Ned]:
        """From ``brick``'s approach point back to the UAV's pad hover point, where its next
        fetch starts: level at the approach height to under its holding point and on to above
        its pad (the lane from the pad to the holding point, a separation from every other
        lane), then up or down to the hover point."""
        h, p = self.holds[uav - 1], self.pad_hover(uav)
        a = slot_approach(brick, self.approach_m)
        out = [Ned(h.north_m, h.east_m, a.down_m), Ned(p.north_m, p.east_m, a.down_m), p]
        return [q for i, q in enumerate(out) if i == len(out) - 1 or q.distance_to(out[i + 1]) > 0.05]

    def direct(self, uav: int, brick: Brick) -> list[Ned]:
        """The shortest visit, from the UAV's pad hover point: up or down to the approach
        height, level to the approach point (under every holding point)."""
        p = self.pad_hover(uav)
        a = slot_approach(brick, self.approach_m)
        return [q for q in (Ned(p.north_m, p.east_m, a.down_m), a) if q.distance_to(p) > 0.05]

    def layer_down_m(self, layer: int) -> float:
        """The altitude of transit layer ``layer`` (1..:attr:`layers`, from the lowest)."""
        return self.top_down_m - (layer - 1) * self.step_m

    def _own_layer(self, uav: int) -> int:
        return (uav - 1) % self.layers + 1

    def park_down_m(self, uav: int) -> float:
        """Where UAV ``uav`` parks when it has waited too long: one of two levels above every
        transit layer (by the parity of its number)."""
        return self.layer_down_m(self.layers) - (1 + (uav - 1) % 2) * self.step_m

    def spawn(self, uav: int) -> Ned:
        """Where UAV ``uav`` boots: behind its own pad (away from the wall), a separation and
        a margin from it."""
        p = self.pads[uav - 1]
        away = -1.0 if self.structure.base_middle.north_m >= self.structure.stock.north_m else 1.0
        return Ned(p.north_m + away * self.gap_m, p.east_m, p.down_m)

    def route(self, uav: int, start: Ned, target: Ned, layer: int | None = None) -> list[Ned]:
        """Waypoints from ``start`` to ``target``: straight up (or down) to a transit layer
        (``layer``, 1..:attr:`layers`; by default one by the UAV's number), across at it,
        straight down to ``target``; a short hop is flown directly."""
        if start.horizontal_distance_to(target) < 0.5:
            return self.square(start, [target])
        down = self.layer_down_m(self._own_layer(uav) if layer is None else layer)
        pts = [Ned(start.north_m, start.east_m, down), Ned(target.north_m, target.east_m, down), target]
        return [p for i, p in enumerate(pts) if not (i == 0 and abs(start.down_m - down) < 0.05)]

    def routes(self, uav: int, start: Ned, target: Ned) -> list[tuple[str, list[Ned]]]:
        """The routes worth asking for, shortest first, each with its kind: the straight line
        (``straight``: what an undeconflicted UAV flies, made :meth:`square`; granted whenever
        nobody is near it); the same with a square exit from the wall and entry to it
        (``square``, :meth:`front`), which passes clear of UAVs at work beside the slot; then
        the layered :meth:`route` over each transit layer, lowest first (``layer K``; the
        layers are shared: the grant, not the layer, keeps UAVs apart)."""
        out: list[tuple[str, list[Ned]]] = [("straight", self.square(start, [target]))]
        dogleg = [p for p in (self._front_if_at_wall(start), self._front_if_at_wall(target)) if p is not None]
        if dogleg:
            out.append(("square", self.square(start, dogleg + [target])))
        for k in range(1, self.layers + 1):
            r = self.route(uav, start, target, layer=k)
            if all(r != o for _, o in out):
                out.append((f"layer {k}", r))
        return out

    @staticmethod
    def square(start: Ned, points: Sequence[Ned]) -> list[Ned]:
        """``points`` flown from ``start`` in legs that are level or vertical: a leg that also
        changes altitude climbs first (to a higher point) or descends last (to a lower one).
        Autopilots fly a level or a vertical leg straight; a sloped one they fly with their
        own horizontal and vertical speeds, off the line the reservation holds.

        >>> AirspacePlan.square(Ned(0.0, 0.0, -2.0), [Ned(10.0, 0.0, -3.0)])
        [Ned(north_m=0.0, east_m=0.0, down_m=-3.0), Ned(north_m=10.0, east_m=0.0, down_m=-3.0)]
        """
        out: list[Ned] = []
        here = start
        for p in points:
            if abs(p.down_m - here.down_m) > 0.05 and here.horizontal_distance_to(p) > 0.05:
                out.append(Ned(here.north_m, here.east_m, p.down_m) if p.down_m < here.down_m
                           else Ned(p.north_m, p.east_m, here.down_m))
            out.append(p)
            here = p
        return out

    def front(self, point: Ned) -> Ned:
        """The point twice the separation radius and a margin out from the wall in front of
        ``point`` (toward the stock, at the same altitude): where a UAV bound for a slot
        waits while another works near it, and the way in and out square to the wall."""
        s = self.structure
        dn, de = s.stock.north_m - s.base_middle.north_m, s.stock.east_m - s.base_middle.east_m
        norm = max((dn * dn + de * de) ** 0.5, 1e-9)
        gap = self.gap_m
        return Ned(point.north_m + dn / norm * gap, point.east_m + de / norm * gap, point.down_m)

    def _front_if_at_wall(self, point: Ned) -> Ned | None:
        """``front(point)`` if ``point`` is above a slot (within 0.5 m horizontally), else
        ``None``. Looked up in a grid of the slots, made once: a route is asked for every
        half second by every waiting UAV, and a wall may have 100,000 slots."""
        cells = self._slot_cells
        cn, ce = math.floor(point.north_m / _CELL_M), math.floor(point.east_m / _CELL_M)
        near = any(point.horizontal_distance_to(p) < _CELL_M
                   for dn in (-1, 0, 1) for de in (-1, 0, 1) for p in cells.get((cn + dn, ce + de), ()))
        return self.front(point) if near else None

    def stage(self, approach: Ned, start: Ned) -> Ned | None:
        """Another place to wait near the slot above ``approach``: on the straight way from
        ``start``, twice the separation radius and a margin short of it, at the approach
        altitude; ``None`` if ``start`` is about that close already."""
        gap = self.gap_m
        d = approach.horizontal_distance_to(start)
        if d <= gap + 0.5:
            return None
        f = gap / d
        return Ned(approach.north_m + (start.north_m - approach.north_m) * f,
                   approach.east_m + (start.east_m - approach.east_m) * f, approach.down_m)
