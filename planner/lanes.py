"""Lanes, holding points and visit volumes at the wall: deconfliction without messages, for the
communication-less strategy.

Sans-IO: a fixed plan, made offline from the structure and the fleet size, and the time. No
UAV tells another anything; each follows the plan and looks at the site (the same observation
channel as the wall's: where the bricks are, and where the UAVs in the air are).

- **Lanes.** UAV k has a lane of its own: the vertical plane through a straight line from its
  spawn point through its pick pad to its holding point, pointing from the stock to the wall.
  Lanes are parallel and at least the separation (and a margin) apart, so a UAV in its lane is
  clear of every other UAV in its own. It flies there in straight legs (from its pad up to the
  holding row in one).
- **The holding altitude** is a protected height, the margin and the flag's half metre above
  every approach point (and above every pad's hover point): a UAV there is in nobody's way but
  its lane's. Holding points are in a row across the lanes at that altitude, a separation and
  half a metre short of the nearest slot (out of everybody's way by distance too: bricks are
  let go of there). A UAV with a brick waits over the brick's *foot* (the point of its lane
  level with the slot along the lanes), at the holding altitude (:meth:`LanePlan.wait_point`).
- **The wall zone** is everything past the holding row, under the holding altitude (0.3 m).
  A UAV works in it only on a *visit*: from its flag point (half a metre under where it waits)
  straight down to the foot, at the highest approach altitude, level across to over the slot,
  down to the approach point, the releases; and the same way out, up to where it waited.
  Every leg is level or vertical (autopilots fly those straight). The visit's volume follows
  from the plan and the brick alone (:meth:`LanePlan.visit_pieces`).
- **Who may be in the way.** A UAV seen in the zone is on one of its visits: seen at a foot,
  going to one of the open bricks there whose dependencies are on the wall, or coming back
  from one (from any other brick there it only climbs back); seen across or over a slot, to
  one of the bricks whose way passes there, or back. :meth:`LanePlan.blocks` says whether any
  of those ways could come within the separation of another UAV's visit; a UAV seen anywhere
  else in the zone is in everybody's way.
- **Decisions in slots.** Time is cut into slots of ``slot_s`` (mission time, which every UAV
  keeps alike: GPS time). A UAV with a brick to place decides early in a slot (its first
  quarter): if nobody it sees in the zone may come in the way of its visit, it goes down half
  a metre from where it waits, to its *flag point* (in the zone, so seen by all; still a
  protected height above every approach point, so in nobody's way). It must be there within
  three quarters of the slot (else back up): half a slot must outlast that descent as the
  vehicle flies it, acceleration and settling included (:func:`slot_for_flag`), else no UAV is
  ever there in time and none ever goes in. At the slot's end it looks again: every UAV that
  decided in the same slot and went on is at its flag point by then, and seen, as long as a
  quarter of a slot outlasts what the observation lags behind. It goes on unless one seen in
  the way was in the zone already when it decided, or decided in the same slot and has the
  priority (:meth:`LanePlan.rank`: the UAV whose turn the slot is first, UAV 1, 2, ..., n in
  turn); else back up, and another slot. A UAV stopped on its way
  to the flag point (an outage) is thus never in anybody's way, and one stopped past it is
  seen and waited out (or worked around, far enough from it).
- A UAV goes in only for a brick it saw open and with every dependency on the wall a quarter
  of a slot before it decided, and not if it sees the brick placed when it looks: so every
  UAV that later sees it on its way counts the brick among those it may be going to.

UAVs whose visits may meet take turns; UAVs at work far apart on a long wall work at once.
Positions are local NED metres, times mission seconds.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field

from skymason.planner.durations import slot_approach
from skymason.planner.errors import StructureError
from skymason.planner.geometry import Ned
from skymason.planner.separation import DEFAULT_SEPARATION, Separation
from skymason.planner.structure import Brick, Structure

__all__ = ["LanePlan", "FLAG_M", "Piece", "lane_axes", "lane_pads", "pieces_conflict", "slot_for_flag"]

FLAG_M = 0.5
"""How far below its holding point a UAV's flag point is (metres): in the zone (which starts
0.3 m below the holding altitude), a protected height above every approach point."""


def slot_for_flag(slot_s: float, flag_s: float, step_s: float = 0.25) -> float:
    """The decision slot to use, at least ``slot_s``, for UAVs that take ``flag_s`` seconds
    (their own duration model: acceleration and settling included) to go down from where they
    wait to their flag point. A UAV decides in a slot's first quarter and must be at its flag
    point three quarters into it (:meth:`LanePlan.decided_in_time`): half a slot must outlast
    the descent, or no UAV ever gets there in time and none ever goes in. Longer than
    ``slot_s`` only if it has to be, then rounded up to a multiple of ``step_s``.

    >>> slot_for_flag(1.0, 0.25), slot_for_flag(1.0, 0.93), slot_for_flag(4.0, 0.93)
    (1.0, 2.0, 4.0)
    """
    if not (math.isfinite(flag_s) and flag_s >= 0):
        raise ValueError(f"a descent to the flag point takes a finite time, got {flag_s!r}")
    need = 2.0 * flag_s
    if need <= slot_s - 1e-6:
        return slot_s
    return max(slot_s, math.ceil((need + 1e-6) / step_s) * step_s)


Piece = tuple[float, float, float, float, float, float]
"""Part of a swept volume: the horizontal segment ``(north1, east1, north2, east2)`` (a point
for a vertical climb or descent) swept over the altitudes ``(down_lo, down_hi)`` (one, for a
level leg): every route a lane plan flies is level legs and vertical ones."""


def lane_axes(structure: Structure) -> tuple[tuple[float, float], tuple[float, float]]:
    """The unit vectors (north, east) along the lanes (from the stock toward the wall) and
    across them."""
    s = structure
    dn, de = s.base_middle.north_m - s.stock.north_m, s.base_middle.east_m - s.stock.east_m
    norm = math.hypot(dn, de)
    if norm < 1e-6:
        raise StructureError("the stock is on the wall: no room for lanes", rule="lanes", source=s.name)
    u = (dn / norm, de / norm)
    return u, (-u[1], u[0])


def lane_pads(structure: Structure, n: int, gap_m: float) -> list[Ned]:
    """The pick pads of ``n`` lanes ``gap_m`` apart: the structure's own (the first ``n``), or a
    row across the lanes through the stock point, UAV 1 leftmost."""
    s = structure
    if s.pads:
        if len(s.pads) < n:
            raise StructureError(f"{n} UAVs need {n} pick pads; the structure has {len(s.pads)}",
                                 rule="pads", source=s.name)
        return list(s.pads[:n])
    _, v = lane_axes(s)
    return [Ned(s.stock.north_m + gap_m * (k - (n - 1) / 2.0) * v[0], s.stock.east_m + gap_m * (k - (n - 1) / 2.0) * v[1],
                s.stock.down_m) for k in range(n)]


def _seg_dist2(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> float:
    """Squared distance between two horizontal segments (points: segments of length 0)."""
    def point_seg(px: float, py: float, x1: float, y1: float, x2: float, y2: float) -> float:
        dx, dy = x2 - x1, y2 - y1
        ll = dx * dx + dy * dy
        t = 0.0 if ll < 1e-18 else min(1.0, max(0.0, ((px - x1) * dx + (py - y1) * dy) / ll))
        ex, ey = x1 + t * dx - px, y1 + t * dy - py
        return ex * ex + ey * ey

    ax1, ay1, ax2, ay2 = a
    bx1, by1, bx2, by2 = b
    # proper crossing: the distance is 0
    d1x, d1y, d2x, d2y = ax2 - ax1, ay2 - ay1, bx2 - bx1, by2 - by1
    den = d1x * d2y - d1y * d2x
    if abs(den) > 1e-12:
        s = ((bx1 - ax1) * d2y - (by1 - ay1) * d2x) / den
        t = ((bx1 - ax1) * d1y - (by1 - ay1) * d1x) / den
        if 0.0 <= s <= 1.0 and 0.0 <= t <= 1.0:
            return 0.0
    return min(point_seg(ax1, ay1, bx1, by1, bx2, by2), point_seg(ax2, ay2, bx1, by1, bx2, by2),
               point_seg(bx1, by1, ax1, ay1, ax2, ay2), point_seg(bx2, by2, ax1, ay1, ax2, ay2))


def pieces_conflict(p: Piece, q: Piece, horizontal_m: float, height_m: float) -> bool:
    """Could a UAV somewhere on ``p`` and one somewhere on ``q`` be closer than
    ``horizontal_m`` horizontally and ``height_m`` vertically (to a nanometre)? (Exact for
    pieces: the horizontal and vertical extents are independent.)

    >>> pieces_conflict((0, 0, 0, 10, -3, -3), (2, 5, 2, 5, -6, -3.5), 3.0, 2.0)
    True
    >>> pieces_conflict((0, 0, 0, 10, -3, -3), (2, 5, 2, 5, -8, -5.5), 3.0, 2.0)
    False
    """
    if p[4] - q[5] >= height_m - 1e-9 or q[4] - p[5] >= height_m - 1e-9:
        return False
    return _seg_dist2(p[:4], q[:4]) < horizontal_m * horizontal_m


@dataclass
class LanePlan:
    """The lanes, holding points, visit volumes and decision slots of ``n`` UAVs on
    ``structure`` (module docstring). A quarter of ``slot_s`` must outlast the observation's
    lag; ``margin_m`` widens every distance the plan keeps (and is how far off its route a
    UAV may be seen: its tracking error)."""

    structure: Structure
    n: int
    separation: Separation = DEFAULT_SEPARATION
    approach_m: float = 1.0
    hover_m: float = 2.0
    margin_m: float = 0.05
    slot_s: float = 1.0
    pads: list[Ned] = field(init=False)
    holds: list[Ned] = field(init=False)

    def __post_init__(self) -> None:
        s = self.structure
        gap = self.separation.horizontal_m + self.margin_m + 0.5
        self.gap_m = gap
        self._u, self._v = lane_axes(s)
        self.pads = lane_pads(s, self.n, gap)
        across = sorted(self._across(p) for p in self.pads)
        if any(b - a < gap - 1e-9 for a, b in zip(across, across[1:])):
            raise StructureError(f"pick pads less than {gap:g} m apart across the lanes (toward the wall): their "
                                 "lanes would meet", rule="lanes", source=s.name)
        if not (math.isfinite(self.slot_s) and self.slot_s > 0):
            raise ValueError(f"a turn slot must be a positive number of seconds, got {self.slot_s!r}")
        self._reach = self.separation.horizontal_m + self.margin_m
        self._height = self.separation.height_m + self.margin_m
        self.tolerance_m = max(self.margin_m, 0.05)
        # the bricks' geometry, by index: approach point, how far along the lanes, slot altitude
        self._index = {b.id: i for i, b in enumerate(s.bricks)}
        self._ax = [slot_approach(b, self.approach_m) for b in s.bricks]
        self._ax_along = [self._along(a) for a in self._ax]
        self._slot_down = [b.pose.position.down_m for b in s.bricks]
        self.top_down_m = min(a.down_m for a in self._ax)  # the highest approach altitude: the way across
        # the holding row: a separation, the margin and half a metre short of the nearest slot,
        # and past the pads (a metre: the pads out of the zone, room for the lanes' last level
        # half metre); the holding altitude a protected height, the margin and the flag's half
        # metre over every approach point (and over every pad's hover point)
        nearest = min(self._along(b.pose.position) for b in s.bricks)
        self._hold_along = min(nearest, min(self._ax_along)) - self._reach - 0.5
        last_pad = max(self._along(p) for p in self.pads)
        if self._hold_along < last_pad + 1.0:
            raise StructureError(f"the wall is too close to the stock for a row of holding points between them (its "
                                 f"nearest slot {nearest - last_pad:.2f} m from the pads along the lanes, "
                                 f"{self._reach + 1.5:g} m needed)", rule="lanes", source=s.name)
        self.hold_down_m = min(self.top_down_m - self.separation.height_m - self.margin_m - FLAG_M,
                               min(p.down_m for p in self.pads) - self.hover_m - 0.5)
        self.holds = [Ned(h.north_m, h.east_m, self.hold_down_m)
                      for h in (self._at(p, self._hold_along - self._along(p), 0.0) for p in self.pads)]
        self._lane_x = [self._across(p) for p in self.pads]
        self.deps: Mapping[int, Collection[int]] | None = None
        self._memo: dict[tuple[int, int, int, int], bool] = {}
        self._seen_memo: dict[tuple[int, float, float, float], tuple[tuple[int, str], ...]] = {}

    # -- geometry ------------------------------------------------------------------------------
    def _along(self, p: Ned) -> float:
        return p.north_m * self._u[0] + p.east_m * self._u[1]

    def _across(self, p: Ned) -> float:
        return p.north_m * self._v[0] + p.east_m * self._v[1]

    def _at(self, p: Ned, along: float, across: float) -> Ned:
        return Ned(p.north_m + along * self._u[0] + across * self._v[0],
                   p.east_m + along * self._u[1] + across * self._v[1], p.down_m)

    def set_dependencies(self, deps: Mapping[int, Collection[int]]) -> None:
        """Tell the plan the bricks' dependencies (brick id -> the ids it depends on): then
        :meth:`open_feasible`, and so :meth:`blocks`, leave out of a UAV's possible ways in the
        bricks whose dependencies are not on the wall yet. Call it before the UAVs fly."""
        self.deps = deps
        self._memo.clear()
        self._seen_memo.clear()

    def spawn(self, uav: int) -> Ned:
        """Where UAV ``uav`` boots: in its lane, a separation behind its pad."""
        return self._at(self.pads[uav - 1], -self.gap_m, 0.0)

    def pad_hover(self, uav: int) -> Ned:
        return self.pads[uav - 1].above(self.hover_m)

    def flag(self, uav: int, brick: Brick | None = None) -> Ned:
        """UAV ``uav``'s flag point for ``brick``: ``FLAG_M`` below where it waits with it (its
        holding point without a brick)."""
        w = self.wait_point(uav, brick) if brick is not None else self.holds[uav - 1]
        return Ned(w.north_m, w.east_m, w.down_m + FLAG_M)

    def wait_point(self, uav: int, brick: Brick) -> Ned:
        """Where UAV ``uav`` waits with ``brick``: over its foot, at the holding altitude."""
        f = self.foot(uav, brick)
        return Ned(f.north_m, f.east_m, self.hold_down_m)

    def foot(self, uav: int, brick: Brick) -> Ned:
        """Where UAV ``uav``'s way down to ``brick`` ends: the point of its lane level with the
        approach point along the lanes, at the highest approach altitude."""
        return self._foot(uav, self._index[brick.id])

    def _foot(self, uav: int, i: int) -> Ned:
        f = self._at(self.holds[uav - 1], self._ax_along[i] - self._hold_along, 0.0)
        return Ned(f.north_m, f.east_m, self.top_down_m)

    def decided_in_time(self, uav: int, turn: float, t: float) -> bool:
        """Did UAV ``uav``, deciding at ``turn``, reach its flag point at ``t`` early enough (three
        quarters into the slot) for those deciding at the slot's end to see it?"""
        return t <= math.floor(turn / self.slot_s + 1e-9) * self.slot_s + 0.75 * self.slot_s

    def in_zone(self, p: Ned) -> bool:
        """Is ``p`` in the wall zone (past the holding row, under the holding altitude)?"""
        return self._along(p) > self._hold_along - 0.25 and p.down_m > self.hold_down_m + 0.3

    def lane_route(self, uav: int, start: Ned, target: Ned) -> list[Ned]:
        """From ``start`` to ``target``, both in the UAV's lane and out of the zone: one straight
        leg behind the holding row (in the lane, clear of everybody whatever the height), level
        at the holding altitude past it (in nobody's way), with a level half metre before the
        row. A short hop is flown straight: the UAV is already there."""
        if start.horizontal_distance_to(target) < 0.05:
            return [target]
        row = self._hold_along - 0.5
        hd = self.hold_down_m
        beyond_start, beyond_target = self._along(start) > row + 1e-6, self._along(target) > row + 1e-6
        if beyond_start and beyond_target and abs(start.down_m - hd) < 1e-6 and abs(target.down_m - hd) < 1e-6:
            return [target]
        out: list[Ned] = []
        if beyond_start:  # level back behind the row first (from the holding altitude)
            if abs(start.down_m - hd) > 1e-6:
                out.append(start.with_down(hd))
            out.append(self._at(start, row - self._along(start), 0.0).with_down(hd))
        if beyond_target:  # up behind the row, level the rest
            out.append(self._at(target, row - self._along(target), 0.0).with_down(hd))
            if abs(target.down_m - hd) > 1e-6:
                out.append(target.with_down(hd))
        out.append(target)
        return [q for k, q in enumerate(out) if q.distance_to(out[k - 1] if k else start) > 1e-6]

    def visit(self, uav: int, brick: Brick) -> tuple[list[Ned], list[Ned]]:
        """The way in (from the UAV's flag point for ``brick`` down to its foot, level across,
        down to the approach point) and out (back, and up to where it waited), each a list of
        waypoints."""
        f = self.foot(uav, brick)
        flag = self.flag(uav, brick)
        a = slot_approach(brick, self.approach_m)
        over = Ned(a.north_m, a.east_m, self.top_down_m)
        way = [f, over, a]
        way_in = [q for k, q in enumerate(way) if q.distance_to(way[k - 1] if k else flag) > 1e-6]
        back = way_in[:-1][::-1]
        if not back or back[-1].distance_to(f) > 1e-6:
            back.append(f)
        return way_in, back + [self.wait_point(uav, brick)]

    def way_out(self, uav: int, here: Ned, brick: Brick | None = None) -> list[Ned]:
        """From ``here`` in the zone (on one of the UAV's visits, stopped there by an outage, say)
        back up to the holding altitude the way the visit came (``brick``: the visit's, if
        known)."""
        i = self._index.get(brick.id) if brick is not None else None
        parts = self._on_visits(uav, here)
        found = [(j, w) for j, w in parts if j == i] or list(parts)
        if not found:  # nowhere a visit goes (it cannot be): straight up
            return [here.with_down(self.hold_down_m)]
        j, where = found[0]
        f = self._foot(uav, j)
        a = self._ax[j]
        out = [Ned(a.north_m, a.east_m, self.top_down_m)] if where == "slot" else []
        out += [f] if where in ("slot", "across") else []
        out += [f.with_down(self.hold_down_m)]
        return [q for k, q in enumerate(out) if q.distance_to(out[k - 1] if k else here) > 1e-6]

    # -- visit volumes -----------------------------------------------------------------------------
    def _pieces(self, uav: int, i: int) -> tuple[Piece, Piece, Piece]:
        """UAV ``uav``'s visit to brick index ``i``: down at the foot (from the holding altitude),
        across, over the slot (down to it)."""
        a = self._ax[i]
        f = self._foot(uav, i)
        top = self.top_down_m
        return ((f.north_m, f.east_m, f.north_m, f.east_m, self.hold_down_m, top),
                (f.north_m, f.east_m, a.north_m, a.east_m, top, top),
                (a.north_m, a.east_m, a.north_m, a.east_m, top, max(a.down_m, self._slot_down[i])))

    def visit_pieces(self, uav: int, brick: Brick) -> list[Piece]:
        """The volume UAV ``uav``'s visit to ``brick`` sweeps: down at the foot, across, over
        the slot."""
        return list(self._pieces(uav, self._index[brick.id]))

    def _conflict(self, uav: int, i: int, other: int, j: int) -> bool:
        """Does ``uav``'s visit to brick index ``i`` meet ``other``'s visit to brick index ``j``?
        (Memoized: the plan is fixed.)"""
        key = (uav, i, other, j)
        got = self._memo.get(key)
        if got is None:
            got = any(pieces_conflict(p, q, self._reach, self._height)
                      for p in self._pieces(uav, i) for q in self._pieces(other, j))
            if len(self._memo) > 2_000_000:
                self._memo.clear()
            self._memo[key] = got
        return got

    def _on_visit(self, uav: int, i: int, p: Ned) -> str | None:
        """Where ``p`` is (within the tolerance) on UAV ``uav``'s visit to brick index ``i``:
        ``"foot"`` (going down or up there), ``"across"``, ``"slot"`` (over it, down to it), or
        ``None``."""
        tol = self.tolerance_m
        top = self.top_down_m
        a = self._ax[i]
        if abs(self._across(p) - self._lane_x[uav - 1]) <= tol and abs(self._along(p) - self._ax_along[i]) <= tol \
                and self.hold_down_m - tol <= p.down_m <= top + tol:
            return "foot"
        if abs(p.down_m - top) <= tol:
            f = self._foot(uav, i)
            if _seg_dist2((p.north_m, p.east_m, p.north_m, p.east_m), (f.north_m, f.east_m, a.north_m, a.east_m)) \
                    <= tol * tol:
                return "across"
        if top - tol <= p.down_m <= max(a.down_m, self._slot_down[i]) + tol and \
                math.hypot(p.north_m - a.north_m, p.east_m - a.east_m) <= tol:
            return "slot"
        return None

    def _on_visits(self, uav: int, p: Ned) -> tuple[tuple[int, str], ...]:
        key = (uav, round(p.north_m, 3), round(p.east_m, 3), round(p.down_m, 3))
        got = self._seen_memo.get(key)
        if got is None:
            found = []
            for i in range(len(self._ax)):
                w = self._on_visit(uav, i, p)
                if w is not None:
                    found.append((i, w))
            got = tuple(found)
            if len(self._seen_memo) > 100_000:
                self._seen_memo.clear()
            self._seen_memo[key] = got
        return got

    def open_feasible(self, placed: Collection[int]) -> list[int]:
        """The ids of the bricks not in ``placed`` whose dependencies all are (every brick not
        in ``placed`` if the plan was given no dependencies)."""
        deps = self.deps
        if deps is None:
            return [b.id for b in self.structure.bricks if b.id not in placed]
        return [b.id for b in self.structure.bricks
                if b.id not in placed and all(d in placed for d in deps.get(b.id, ()))]

    def bringing(self, other: int, seen_at: Ned, candidates: Collection[int]) -> list[int]:
        """Which of ``candidates`` (open feasible bricks) UAV ``other``, seen at ``seen_at``, may
        be bringing: seen waiting over their foot at the holding altitude, or on its way to them
        in the zone."""
        index, tol = self._index, self.tolerance_m
        if self.in_zone(seen_at):
            on = {j for j, _ in self._on_visits(other, seen_at)}
            return [b for b in candidates if index.get(b) in on]
        if abs(seen_at.down_m - self.hold_down_m) > tol or abs(self._across(seen_at) - self._lane_x[other - 1]) > tol:
            return []
        along = self._along(seen_at)
        return [b for b in candidates if b in index and abs(self._ax_along[index[b]] - along) <= tol]

    def blocks(self, other: int, seen_at: Ned, uav: int, brick: Brick, candidates: Collection[int]) -> bool:
        """Could UAV ``other``, seen at ``seen_at`` in the zone, come within the separation (and
        the margin) of UAV ``uav``'s visit to ``brick``? ``candidates``: the bricks it may be
        going to (:meth:`open_feasible` of what ``uav`` sees on the wall). Seen at a foot, it
        may go to those of them there, or be coming back from any brick there (the rest of its
        way up only); seen across or over a slot, to or from one whose way passes there;
        anywhere else in the zone, it may be in anybody's way."""
        i = self._index[brick.id]
        found = self._on_visits(other, seen_at)
        if not found:
            return True
        going = {self._index[b] for b in candidates if b in self._index}
        climbing = False
        for j, where in found:
            if where == "foot" and j not in going:
                climbing = True  # coming back from it: up
            elif self._conflict(uav, i, other, j):
                return True
        if climbing:
            up = (seen_at.north_m, seen_at.east_m, seen_at.north_m, seen_at.east_m, self.hold_down_m,
                  seen_at.down_m + self.tolerance_m)
            return any(pieces_conflict(q, up, self._reach, self._height) for q in self._pieces(uav, i))
        return False

    # -- time ----------------------------------------------------------------------------------
    def slot(self, t: float) -> int:
        """The number of the slot ``t`` is in."""
        return math.floor(t / self.slot_s + 1e-9)

    def rank(self, uav: int, slot: int) -> int:
        """UAV ``uav``'s priority in slot ``slot`` among UAVs deciding in it (0 first): the UAV
        whose turn the slot is (:meth:`turn`) first, then the next ones in turn.

        >>> plan_rank = LanePlan.__new__(LanePlan); plan_rank.n = 3
        >>> [plan_rank.rank(k, 4) for k in (1, 2, 3)]
        [2, 0, 1]
        """
        return (uav - 1 - slot) % self.n

    def turn(self, uav: int, t: float) -> float:
        """The first instant at or after ``t`` that starts a slot where UAV ``uav`` has the first
        priority (its turn), or ``t`` itself if ``t`` is early enough in one (the first quarter:
        a clock that wakes a little late does not miss its turn).

        >>> plan_turns = LanePlan.__new__(LanePlan); plan_turns.n, plan_turns.slot_s = 3, 1.0
        >>> [plan_turns.turn(2, t) for t in (0.0, 1.0, 1.2, 1.3, 4.1)]
        [1.0, 1.0, 1.2, 4.0, 4.1]
        """
        k = math.floor(t / self.slot_s)
        if k % self.n == uav - 1 and t - k * self.slot_s <= self.slot_s / 4:
            return t
        k += 1
        while k % self.n != uav - 1:
            k += 1
        return k * self.slot_s
