"""A vehicle that keeps to its lane and goes into the wall zone only when nobody it sees may
come in the way of its visit (issue 10; issue 19: in parallel).

:class:`LaneVehicle` wraps any :class:`~skymason.vehicles.base.Vehicle` and is one itself: the
communication-less robots' life cycle is unchanged. It follows :class:`skymason.planner.lanes.LanePlan`
and nothing else: no message to or from anyone. Its inputs besides its own vehicle are what
the site shows: ``observe()``, the positions of the UAVs in the air as the site sees them (a
camera over the site: the same observation channel as the wall's), and the wall itself.

- Every flight outside the zone is in the UAV's own lane (:meth:`~skymason.planner.lanes.LanePlan.lane_route`):
  one straight leg behind the holding row, level at the holding altitude beyond it (its pad,
  its spawn point, its holding point and where it waits with a brick are all in it).
- A segment's safe point (where a robot waits with its brick) is over the brick's foot in the
  UAV's lane, at the holding altitude (:meth:`~skymason.planner.lanes.LanePlan.wait_point`); a
  brick is let go of at the UAV's holding point, off the wall.
- :meth:`LaneVehicle.enter` waits there for the brick's dependencies (a look at the wall every
  quarter slot), then for a slot in which nobody seen in the zone may come in the way of the
  visit (:meth:`~skymason.planner.lanes.LanePlan.blocks`), goes down to the flag point, looks
  again at the slot's end and goes in (or back up, and another slot), as the plan's module
  docstring says; it gives up (``False``) if it sees the brick on the wall. The
  communication-less robot's gate calls it before its first release, so a brick placed by
  another meanwhile is let go of at the holding point, not released over a filled slot;
  :meth:`place` calls it too if nobody did. Waits for traffic are ``airspace_wait`` events
  (every ``report_every_s``).
- After a visit the UAV goes back the way it came, and on to its pad.
- What it sees of the others also tells which open bricks they are bringing
  (:meth:`LaneVehicle.being_brought`: where they wait, or their way in, says so).
- A UAV found in the zone when it was not placing (an outage or a lost link stopped it there)
  leaves it before anything else, the way its visit came in
  (:meth:`~skymason.planner.lanes.LanePlan.way_out`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Set as AbstractSet

from skymason.mission.events import EventLog
from skymason.planner.durations import slot_approach
from skymason.planner.geometry import Ned
from skymason.planner.lanes import LanePlan
from skymason.planner.structure import Brick
from skymason.vehicles.base import Vehicle
from skymason.vehicles.wrapper import VehicleWrapper
from skymason.vehicles.clock import Clock

__all__ = ["LaneVehicle"]


class LaneVehicle(VehicleWrapper):
    """``inner`` in its lane, in the wall zone only when nobody may be in its way (module docstring)."""

    def __init__(self, inner: Vehicle, plan: LanePlan, clock: Clock, observe: Callable[[], dict[int, Ned]], *,
                 log: EventLog | None = None, retry_s: float = 0.5, report_every_s: float = 10.0) -> None:
        super().__init__(inner)
        self.plan = plan
        self.clock = clock
        self.observe = observe
        self.log = log
        self.retry_s = retry_s
        self.report_every_s = report_every_s
        self.visits = 0
        self.zone_busy = 0  # slots passed because somebody seen in the zone might come in the way
        self.late_flags = 0  # slots given up at the flag point: got there too late
        self.yielded = 0  # slots given up at the flag point: somebody in the way, or first in priority
        self.filled = 0  # waits ended because the brick was seen on the wall
        self._home: Ned | None = None
        self._at_slot: int | None = None  # the brick whose approach point the UAV is at, in the zone
        self._visiting: Brick | None = None  # the brick of the visit under way (in the zone)
        # a vehicle that keeps to lanes already (a lane vehicle behind a proxy): its lanes are the
        # ones the UAVs fly, and this one only passes everything through
        under = getattr(inner, "plan", None)
        self.passes_through = isinstance(under, LanePlan)
        if isinstance(under, LanePlan):
            self.plan = under

    @property
    def pick_pad(self) -> Ned:
        return self.inner.pick_pad if self.passes_through and self.inner.pick_pad is not None \
            else self.plan.pads[self.uav_id - 1]

    @property
    def hold(self) -> Ned:
        return self.plan.holds[self.uav_id - 1]

    async def start(self) -> None:
        if self.passes_through:
            return await self.inner.start()
        await self.inner.start()
        if self._home is None:
            home = self.inner.home_point
            self._home = home if home is not None else self.inner.position

    # -- moving ----------------------------------------------------------------------------------
    async def _leave_zone(self) -> None:
        """Out of the wall zone if the UAV is in it (always allowed): back the way its visit
        came in (:meth:`~skymason.planner.lanes.LanePlan.way_out`), up to the holding altitude."""
        await self._settle()
        here = self.inner.position
        if not self.plan.in_zone(here):
            self._visiting = None
            return
        self._at_slot = None
        await self._fly(self.plan.way_out(self.uav_id, here, self._visiting))
        self._visiting = None

    async def _lane(self, target: Ned) -> None:
        await self._fly(self.plan.lane_route(self.uav_id, self.inner.position, target))

    def wait_point(self, brick: Brick) -> Ned:
        """Over the brick's foot in the UAV's lane, at the holding altitude (not the segment's
        shared safe point)."""
        under = self.inner.wait_point(brick) if self.passes_through else None
        return under if under is not None else self.plan.wait_point(self.uav_id, brick)

    async def fly_to(self, target: Ned) -> None:
        """In the lane to ``target``."""
        if self.passes_through:
            return await self.inner.fly_to(target)
        await self._leave_zone()
        if self.inner.position.distance_to(target) > 1e-6:
            await self._lane(target)

    async def pick(self, brick: Brick, stock: Ned) -> bool:
        if self.passes_through:
            return await self.inner.pick(brick, stock)
        await self._leave_zone()
        return await self.inner.pick(brick, self.pick_pad)

    async def place(self, brick: Brick) -> bool:
        """One release of ``brick``, in the zone (module docstring). A failed release leaves the
        UAV at the slot for the next one (the robot tries again); a placed or fallen brick sends
        it out and up. Seen on the wall while waiting to go in: no release, ``False``, the
        brick still held (the robot's gate then lets it go)."""
        if self.passes_through:
            return await self.inner.place(brick)
        if self._at_slot != brick.id and not await self.enter(brick):
            return False
        ok = await self.inner.place(brick)
        if ok or not (await self.inner.health()).holding_brick:
            self._at_slot = None
            # out and up as the place returns: its outcome is known, and a link lost on the way
            # out must not hide it (the next action waits for the flight, and meets the loss)
            self._in_background(self._out(brick))
        return ok

    async def _out(self, brick: Brick) -> None:
        """Out of the zone the way the visit came, and on to the pad: whatever the robot does
        next (another brick, or the same one again after it fell) starts with a grasp there."""
        await self._fly(self.plan.visit(self.uav_id, brick)[1])
        self._visiting = None
        await self._lane(self.plan.pad_hover(self.uav_id))

    async def _fly(self, waypoints: list[Ned]) -> None:
        for wp in waypoints:
            await self.inner.fly_to(wp)

    async def enter(self, brick: Brick, feasible: Callable[[AbstractSet[int]], bool] | None = None,
                    feasible_seen_s: float | None = None, give_up_s: float | None = None) -> bool:
        """Go in to ``brick``'s approach point, once every dependency is on the wall and nobody
        seen in the zone may come in the way (module docstring); ``True`` once there. ``False``
        (back where it waited, the brick held) as soon as the brick is seen on the wall.
        ``feasible(wall)`` says whether every dependency is on the wall (the robot's gate knows);
        ``feasible_seen_s``, when the robot last saw it so. The UAV goes in only for a brick it
        saw feasible a quarter of a slot before it decides (without ``feasible``, any brick is
        taken for feasible since ever), and looks at the wall every quarter slot until then;
        ``False`` too if it is not feasible after ``give_up_s``."""
        if self._at_slot == brick.id:
            return True
        await self._leave_zone()
        plan, clock, me = self.plan, self.clock, self.uav_id
        wait, flag = plan.wait_point(me, brick), plan.flag(me, brick)
        if self.inner.position.distance_to(wait) > 1e-6:
            await self._lane(wait)
        s = plan.slot_s
        ready_s = -math.inf if feasible is None else (math.inf if feasible_seen_s is None else feasible_seen_s)
        next_report = t0 = clock.now()
        while True:
            now = clock.now()
            if give_up_s is not None and ready_s == math.inf and now - t0 >= give_up_s:
                return False
            k = plan.slot(now)
            start = k * s
            deciding = now - start <= s / 4 + 1e-9  # early enough in the slot to decide in it
            if deciding or ready_s == math.inf:
                wall = await self.inner.observe_site()
                if brick.id in wall:
                    self.filled += 1
                    return False
                if ready_s == math.inf and feasible is not None and feasible(wall):
                    ready_s = clock.now()
            if deciding and ready_s <= start - s / 4 + 1e-9:  # seen feasible long enough ago
                first = self._in_the_way(brick, wall, None)
                if first is None:
                    self.zone_busy += 1
                else:
                    await self.inner.fly_to(flag)
                    if not plan.decided_in_time(me, start, clock.now()):
                        self.late_flags += 1
                    else:
                        await clock.sleep_until(start + s)  # everyone deciding in this slot is at its flag by now
                        wall = await self.inner.observe_site()
                        if brick.id in wall:
                            await self.inner.fly_to(wait)
                            self.filled += 1
                            return False
                        if self._in_the_way(brick, wall, (first, k)) is not None:
                            break
                        self.yielded += 1
                    await self.inner.fly_to(wait)  # not there in time, or somebody in the way: another slot
                now = clock.now()
                if self.log is not None and now >= next_report:  # alive, waiting for the way in
                    self.log.emit(now, me, "airspace_wait", brick.id,
                                  to=[round(v, 2) for v in slot_approach(brick, plan.approach_m).as_tuple()])
                    next_report = now + self.report_every_s
            await self.inner.check_alive()
            now = clock.now()
            step = s if ready_s < math.inf else s / 4  # waiting for the brick's dependencies: a look every quarter slot
            await clock.sleep_until((math.floor(now / step + 1e-9) + 1) * step)
        self.visits += 1
        self._at_slot = brick.id
        self._visiting = brick
        await self._fly(plan.visit(me, brick)[0])
        return True

    def in_the_air(self) -> set[int]:
        """The other UAVs the site sees in the air."""
        return {u for u in self.observe() if u != self.uav_id}

    def being_brought(self, wall: AbstractSet[int]) -> set[int]:
        """The open bricks (every dependency on ``wall``) that the other UAVs are seen bringing:
        waiting over their foot, or on their way to them (:meth:`~skymason.planner.lanes.LanePlan.bringing`)."""
        plan = self.plan
        cands = plan.open_feasible(wall)
        out: set[int] = set()
        for u, p in self.observe().items():
            if u != self.uav_id:
                out.update(plan.bringing(u, p, cands))
        return out

    def _in_the_way(self, brick: Brick, wall: AbstractSet[int],
                    then: tuple[frozenset[int], int] | None) -> frozenset[int] | None:
        """``None`` if a UAV seen in the zone now may come in the way of the visit to ``brick``;
        else the UAVs seen in the zone. At the first look (``then`` is ``None``) every one of them
        counts; at the second (``then``: those seen at the first, and the slot), one that was not
        in the zone at the first decided in the same slot, and counts only if it has the
        priority in it."""
        plan, me = self.plan, self.uav_id
        seen = {u: p for u, p in self.observe().items() if u != me and plan.in_zone(p)}
        if seen:
            cands = plan.open_feasible(wall)
            for u, p in seen.items():
                if then is not None and u not in then[0] and plan.rank(me, then[1]) < plan.rank(u, then[1]):
                    continue  # decided in this slot too, after me in priority: it gives way
                if plan.blocks(u, p, me, brick, cands):
                    return None
        return frozenset(seen)

    # -- the rest ----------------------------------------------------------------------------------
    async def drop(self) -> None:
        """Let the brick go at the UAV's holding point, off the wall (out of the zone first)."""
        if self.passes_through:
            return await self.inner.drop()
        await self._leave_zone()
        if self.inner.position.distance_to(self.hold) > 1e-6:
            await self._lane(self.hold)
        await self.inner.drop()

    async def land(self) -> None:
        """Home along the lane, and straight down."""
        if self.passes_through:
            return await self.inner.land()
        await self._leave_zone()
        if self._home is not None:
            await self._lane(self._home.above(self.plan.hover_m))
        await self.inner.land_here()
