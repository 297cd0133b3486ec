"""Airspace reservations: a UAV moves only along a path granted free of every other UAV's.

Sans-IO, like the planner: it takes times and positions and answers yes or no. Each UAV
holds one reservation, a :class:`~planner.separation.Path`: the route it was last granted,
and the point where it then stays until its next grant. A request for a new route from where
the UAV is is granted only if that route, and staying at its end afterwards, keeps the protected volumes
(:class:`~planner.separation.Separation`) apart from every other UAV's reservation for all
time to come. Every reservation being separated from every other at every instant is thus an
invariant: UAVs that fly what they were granted never lose separation. A UAV refused waits
where it is, which is itself reserved, and asks again.

Granting covers all three places where UAVs meet: the stock (each UAV has its own pick pad,
:func:`stock_pads`, so waits there are rare), the transit between stock and wall, and the
wall work zones (a slot's neighbourhood out to the separation distance is wherever a UAV
working there is). :class:`AirspacePlan` keeps the grants few and the waits short: every UAV
transits at an altitude layer of its own (layers ``height_m`` + 0.5 m apart, above everything
on the site), so transits never meet; it changes altitude only above where it picks, places
or starts from, and a UAV that has waited too long for a grant parks above all the layers,
which breaks any circle of UAVs waiting for each other. A UAV presumed failed keeps its reservation until :meth:`release` (after
its completion belief has run out, or its loss is certain), never before: a silent UAV may
still be in the air where it was last granted. Positions are local NED metres, times mission
seconds.
"""

from __future__ import annotations


from planner.geometry import Ned
from dataclasses import dataclass, field

from planner.separation import DEFAULT_SEPARATION, Path, Separation, Track, overlaps
from planner.structure import Structure

__all__ = ["AirspaceReservations", "AirspacePlan", "stock_pads", "first_overlap"]


def first_overlap(ta: Track | Path, tb: Track | Path, lo: float, sep: Separation) -> float | None:
    """When two tracks first overlap from ``lo`` on, for ever after (each stays at its end
    point once there); ``None`` if never.

    >>> a = Track(0.0, Ned(0, 0, -3), 10.0, Ned(20, 0, -3))
    >>> first_overlap(a, Track(0.0, Ned(10, 0, -3), 0.0, Ned(10, 0, -3)), 0.0, Separation()) is not None
    True
    >>> first_overlap(a, Track(0.0, Ned(10, 0, -6), 0.0, Ned(10, 0, -6)), 0.0, Separation()) is None
    True
    """
    end = max(ta.t1, tb.t1, lo) + 1.0  # past both ends: both stationary from then on
    for start, _e, _d, _w in overlaps(ta, tb, lo, end, sep):
        return start
    return None


def stock_pads(stock: Ned, n: int, separation: Separation = DEFAULT_SEPARATION, margin_m: float = 0.5) -> list[Ned]:
    """``n`` pick pads in a row through the stock point along east, centred on it, spaced
    twice the separation radius plus ``margin_m`` apart (local NED metres).

    >>> [round(p.east_m, 2) for p in stock_pads(Ned(0, 0, 0), 3)]
    [-3.5, 0.0, 3.5]
    """
    step = separation.horizontal_m + margin_m
    return [Ned(stock.north_m, stock.east_m + step * (k - (n - 1) / 2.0), stock.down_m) for k in range(n)]


class AirspaceReservations:
    """The reservations of a fleet (module docstring)."""

    def __init__(self, separation: Separation = DEFAULT_SEPARATION, margin_m: float = 0.05) -> None:
        self.separation = separation
        # grants keep a margin over the protected volumes, so that rounding never turns a
        # granted path that just touches another into a loss
        self._check = Separation(separation.radius_m + margin_m / 2, separation.height_m + margin_m)
        self._tracks: dict[int, Path] = {}
        self.granted = 0
        self.refused = 0

    def request_path(self, uav: int, path: Path) -> bool:
        """May ``uav`` fly ``path`` (from where it is, now: ``path.times[0]``) and then stay at
        its end? All its legs are granted together, or none: a UAV never stops half-way,
        above a column others must use."""
        now = path.times[0]
        for other, tr in self._tracks.items():
            if other != uav and first_overlap(path, tr, now, self._check) is not None:
                self.refused += 1
                return False
        self._tracks[uav] = path
        self.granted += 1
        return True

    def release(self, uav: int) -> None:
        """``uav`` is out of the air (landed, or certainly lost): its reservation ends."""
        self._tracks.pop(uav, None)


@dataclass
class AirspacePlan:
    """The site's airspace for ``n`` UAVs: a pick pad and a transit layer per UAV, a parking
    altitude above all layers, and the routes between (module docstring). Altitudes are
    ``down_m`` values (negative up), local NED metres."""

    structure: Structure
    n: int
    separation: Separation = DEFAULT_SEPARATION
    clearance_m: float = 1.0
    pads: list[Ned] = field(init=False)
    top_down_m: float = field(init=False)
    step_m: float = field(init=False)

    def __post_init__(self) -> None:
        s = self.structure
        self.pads = stock_pads(s.stock, self.n, self.separation)
        # the layers clear every point where a UAV works (pad hovers, approach points) by a
        # protected height and a margin: a UAV at its layer never meets one at work
        highest = min([s.stock.down_m - 2.0] + [b.pose.position.down_m - 1.0 for b in s.bricks])
        self.step_m = self.separation.height_m + 0.5
        self.top_down_m = highest - self.step_m - self.clearance_m
        self.holds = self._holding_points()

    def _holding_points(self) -> list[Ned]:
        """Where each UAV waits near the wall (at its layer): a row of points parallel to the
        pads, clear of every column a UAV climbs or descends in (pads, spawn points, approach
        points) by the separation plus a margin, so a UAV waiting there (for a dependency,
        for airspace) is in nobody's way."""
        gap = self.separation.horizontal_m + 0.5
        columns = list(self.pads) + [self.spawn(k) for k in range(1, self.n + 1)] + [
            b.pose.position for b in self.structure.bricks]
        stock = self.structure.stock
        wall = self.structure.base_middle
        toward = 1.0 if wall.north_m >= stock.north_m else -1.0
        for k in range(1, 200):  # rows from the pads toward the wall, then away from it
            for side in (toward, -toward):
                north = stock.north_m + side * gap * k
                row = [Ned(north, p.east_m, p.down_m) for p in self.pads]
                if all(min(h.horizontal_distance_to(c) for c in columns) >= gap for h in row):
                    return [Ned(h.north_m, h.east_m, self.layer_down_m(i + 1)) for i, h in enumerate(row)]
        raise ValueError("no room for the UAVs' holding points around this site")

    def layer_down_m(self, uav: int) -> float:
        """The transit altitude of UAV ``uav`` (1..n)."""
        return self.top_down_m - (uav - 1) * self.step_m

    def park_down_m(self, uav: int) -> float:
        """Where UAV ``uav`` parks when it has waited too long: above every transit layer."""
        return self.layer_down_m(self.n) - uav * self.step_m

    def spawn(self, uav: int) -> Ned:
        """Where UAV ``uav`` boots: behind its own pad (away from the wall), a separation and
        a margin from it."""
        p = self.pads[uav - 1]
        away = -1.0 if self.structure.base_middle.north_m >= self.structure.stock.north_m else 1.0
        return Ned(p.north_m + away * (self.separation.horizontal_m + 0.5), p.east_m, p.down_m)

    def route(self, uav: int, start: Ned, target: Ned) -> list[Ned]:
        """Waypoints from ``start`` to ``target``: straight up (or down) to the UAV's layer,
        across at its layer, straight down to ``target``; a short hop is flown directly."""
        if start.horizontal_distance_to(target) < 0.5:
            return [target]
        layer = self.layer_down_m(uav)
        pts = [Ned(start.north_m, start.east_m, layer), Ned(target.north_m, target.east_m, layer), target]
        return [p for i, p in enumerate(pts) if not (i == 0 and abs(start.down_m - layer) < 0.05)]
