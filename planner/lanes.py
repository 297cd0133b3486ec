"""Lanes and turns at the wall: deconfliction without messages, for the communication-less strategy.

Sans-IO: a fixed plan, made offline from the structure and the fleet size (like the offline
partition), and the time. No UAV tells another anything; each follows the plan and looks at
the site (the same observation channel as the wall's).

- **Lanes.** UAV k has a lane of its own: a straight line from its spawn point through its
  pick pad to its holding point near the wall, all on one line pointing from the stock to the
  wall. Lanes are parallel and at least the separation (and a margin) apart, so a UAV in its
  lane (its pad, its climbs and descents there, its transit at the holding altitude, its
  holding point) is clear of every other UAV in its own.
- **The wall zone** is everything past the row of holding points (a separation past the
  pads, toward the wall: every slot is beyond it), below the holding altitude.
  The holding altitude is a protected height (and the margin) above every approach point, so a
  UAV working in the zone passes under the holding points clear of whoever waits there.
- **Turns.** Only one UAV works in the zone at a time. Each UAV may start a visit only at
  instants of its own: time is cut into slots of ``slot_s``, given in turn (UAV 1, 2, ..., n,
  1, ...; mission time, which every UAV keeps alike: GPS time). Early in one of its slots (its
  first quarter), if it sees nobody in the zone, a UAV goes down half a metre at its holding
  point, to its *flag point*: in the zone, so seen by all, and still a protected height above
  every approach point, so in nobody's way. Only if it got there within three quarters of its
  slot, and still sees nobody else in the zone, does it go on (else it goes back up and waits
  for another turn): the next UAV to decide does so a slot after it, and sees it, as long as a
  quarter of a slot outlasts what the observation lags behind. A UAV stopped on its way to
  the flag point (an outage) is thus never in anybody's way, and one stopped past it is seen
  and waited out. A visit (in to the slot at the slot's approach altitude, releases until one
  succeeds, out, up) takes as long as it takes.

Positions are local NED metres, times mission seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from skymason.planner.durations import slot_approach
from skymason.planner.errors import StructureError
from skymason.planner.geometry import Ned
from skymason.planner.separation import DEFAULT_SEPARATION, Separation
from skymason.planner.structure import Brick, Structure

__all__ = ["LanePlan", "FLAG_M"]

FLAG_M = 0.5
"""How far below its holding point a UAV's flag point is (metres): in the zone (which starts
0.3 m below the holding altitude), a protected height above every approach point."""


@dataclass
class LanePlan:
    """The lanes, holding points and turns of ``n`` UAVs on ``structure`` (module docstring).
    A quarter of ``slot_s`` must outlast the observation's lag; ``margin_m`` widens every
    distance the plan keeps."""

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
        dn, de = s.base_middle.north_m - s.stock.north_m, s.base_middle.east_m - s.stock.east_m
        norm = math.hypot(dn, de)
        if norm < 1e-6:
            raise StructureError("the stock is on the wall: no room for lanes", rule="lanes", source=s.name)
        self._u = (dn / norm, de / norm)  # along the lanes, toward the wall
        self._v = (-self._u[1], self._u[0])  # across them
        if s.pads:
            if len(s.pads) < self.n:
                raise StructureError(f"{self.n} UAVs need {self.n} pick pads; the structure has {len(s.pads)}",
                                     rule="pads", source=s.name)
            self.pads = list(s.pads[:self.n])
        else:
            self.pads = [self._at(s.stock, 0.0, gap * (k - (self.n - 1) / 2.0)) for k in range(self.n)]
        across = sorted(self._across(p) for p in self.pads)
        if any(b - a < gap - 1e-9 for a, b in zip(across, across[1:])):
            raise StructureError(f"pick pads less than {gap:g} m apart across the lanes (toward the wall): their "
                                 "lanes would meet", rule="lanes", source=s.name)
        # the holding row: a separation past the pads, toward the wall; every slot beyond it
        self._hold_along = max(self._along(p) for p in self.pads) + gap
        nearest = min(self._along(b.pose.position) for b in s.bricks)
        if nearest < self._hold_along:
            raise StructureError(f"the wall is too close to the stock for a row of holding points between them (its "
                                 f"nearest slot {nearest - self._hold_along + gap:.2f} m from the pads along the lanes, "
                                 f"{gap:g} m needed)", rule="lanes", source=s.name)
        highest = min(slot_approach(b, self.approach_m).down_m for b in s.bricks)
        self.hold_down_m = min(highest - self.separation.height_m - self.margin_m - FLAG_M,
                               min(p.down_m for p in self.pads) - self.hover_m - 0.5)
        self.holds = [Ned(h.north_m, h.east_m, self.hold_down_m)
                      for h in (self._at(p, self._hold_along - self._along(p), 0.0) for p in self.pads)]
        if not (math.isfinite(self.slot_s) and self.slot_s > 0):
            raise ValueError(f"a turn slot must be a positive number of seconds, got {self.slot_s!r}")

    # -- geometry ------------------------------------------------------------------------------
    def _along(self, p: Ned) -> float:
        return p.north_m * self._u[0] + p.east_m * self._u[1]

    def _across(self, p: Ned) -> float:
        return p.north_m * self._v[0] + p.east_m * self._v[1]

    def _at(self, p: Ned, along: float, across: float) -> Ned:
        return Ned(p.north_m + along * self._u[0] + across * self._v[0],
                   p.east_m + along * self._u[1] + across * self._v[1], p.down_m)

    def spawn(self, uav: int) -> Ned:
        """Where UAV ``uav`` boots: in its lane, a separation behind its pad."""
        return self._at(self.pads[uav - 1], -self.gap_m, 0.0)

    def pad_hover(self, uav: int) -> Ned:
        return self.pads[uav - 1].above(self.hover_m)

    def flag(self, uav: int) -> Ned:
        """UAV ``uav``'s flag point: ``FLAG_M`` below its holding point (module docstring)."""
        h = self.holds[uav - 1]
        return Ned(h.north_m, h.east_m, h.down_m + FLAG_M)

    def decided_in_time(self, uav: int, turn: float, t: float) -> bool:
        """Did UAV ``uav``, deciding at ``turn``, reach its flag point at ``t`` early enough (three
        quarters into the slot) for the next UAV to decide to see it?"""
        return t <= math.floor(turn / self.slot_s + 1e-9) * self.slot_s + 0.75 * self.slot_s

    def in_zone(self, p: Ned) -> bool:
        """Is ``p`` in the wall zone (past the holding row, under the holding altitude)?"""
        return self._along(p) > self._hold_along - self.gap_m / 2 and p.down_m > self.hold_down_m + 0.3

    def lane_route(self, uav: int, start: Ned, target: Ned) -> list[Ned]:
        """From ``start`` (in the UAV's lane) to ``target`` (in it too): up to the holding
        altitude, along the lane, down. Both ends must be in the lane (a short hop is flown
        straight: the UAV is already there)."""
        if start.horizontal_distance_to(target) < 0.05:
            return [target]
        return [Ned(start.north_m, start.east_m, self.hold_down_m), Ned(target.north_m, target.east_m, self.hold_down_m),
                target]

    def visit(self, uav: int, brick: Brick) -> tuple[list[Ned], list[Ned]]:
        """The way in (from the UAV's holding point to the slot's approach point) and out
        (back up to the holding point), each a list of waypoints."""
        hold = self.holds[uav - 1]
        a = slot_approach(brick, self.approach_m)
        under = Ned(hold.north_m, hold.east_m, a.down_m)
        return [under, a], [under, hold]

    # -- time ----------------------------------------------------------------------------------
    def turn(self, uav: int, t: float) -> float:
        """The first instant at or after ``t`` at which UAV ``uav`` may start a visit (the
        start of one of its slots), or ``t`` itself if ``t`` is early enough in one (the first
        quarter: a clock that wakes a little late does not miss its turn, and two UAVs decide
        at least three quarters of a slot apart).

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
