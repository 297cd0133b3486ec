"""A vehicle that keeps to its lane and enters the wall zone only on its turn (issue 10).

:class:`LaneVehicle` wraps any :class:`~skymason.vehicles.base.Vehicle` and is one itself: the
communication-less robots' life cycle is unchanged. It follows :class:`skymason.planner.lanes.LanePlan`
and nothing else: no message to or from anyone. Its only input besides its own vehicle is
``observe()``, the positions of the UAVs in the air as the site sees them (a camera over the
site: the same observation channel as the wall's), used for one question: is anybody in the
wall zone?

- Every flight outside the zone is in the UAV's own lane: up to the holding altitude, along
  the lane, down (its pad, its holding point, its spawn point are all in it).
- A segment's safe point (where a robot waits with its brick) is the UAV's holding point.
- A place waits at the holding point for a turn of the UAV's on which nobody is seen in the
  zone; then it goes down to its flag point and, if it was there in time and alone, in to the
  slot, and releases until the brick is placed (or falls), then out and up again. Waits are
  ``airspace_wait`` events (alive).
- A UAV found in the zone when it was not placing (an outage or a lost link stopped it there)
  leaves it before anything else: out at its altitude to under its holding point, and up.
"""

from __future__ import annotations

from collections.abc import Callable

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
    """``inner`` in its lane, in the wall zone only on its turn (module docstring)."""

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
        self.zone_busy = 0  # turns passed because somebody was seen in the zone
        self.late_flags = 0  # turns given up at the flag point (too late there, or not alone)
        self._home: Ned | None = None
        self._at_slot: int | None = None  # the brick whose approach point the UAV is at, in the zone

    @property
    def pick_pad(self) -> Ned:
        return self.plan.pads[self.uav_id - 1]

    @property
    def hold(self) -> Ned:
        return self.plan.holds[self.uav_id - 1]

    async def start(self) -> None:
        await self.inner.start()
        if self._home is None:
            home = self.inner.home_point
            self._home = home if home is not None else self.inner.position

    # -- moving ----------------------------------------------------------------------------------
    async def _leave_zone(self) -> None:
        """Out of the wall zone if the UAV is in it (always allowed): at its altitude to under
        its holding point, then up to it."""
        await self._settle()
        here = self.inner.position
        if not self.plan.in_zone(here):
            return
        self._at_slot = None
        h = self.hold
        under = Ned(h.north_m, h.east_m, here.down_m)
        if here.horizontal_distance_to(under) > 0.05:
            await self.inner.fly_to(under)
        await self.inner.fly_to(h)

    async def _lane(self, target: Ned) -> None:
        await self._fly(self.plan.lane_route(self.uav_id, self.inner.position, target))

    def wait_point(self, brick: Brick) -> Ned:
        """The UAV's own holding point (not the segment's shared safe point)."""
        return self.hold

    async def fly_to(self, target: Ned) -> None:
        """In the lane to ``target``."""
        await self._leave_zone()
        if self.inner.position.distance_to(target) > 1e-6:
            await self._lane(target)

    async def pick(self, brick: Brick, stock: Ned) -> bool:
        await self._leave_zone()
        return await self.inner.pick(brick, self.pick_pad)

    async def place(self, brick: Brick) -> bool:
        """One release of ``brick``, in the zone on the UAV's turn (module docstring). A failed
        release leaves the UAV at the slot for the next one (the robot tries again); a placed
        or fallen brick sends it out and up."""
        if self._at_slot != brick.id:
            await self._leave_zone()
            if self.inner.position.distance_to(self.hold) > 1e-6:
                await self._lane(self.hold)
            await self._enter(brick)
        ok = await self.inner.place(brick)
        if ok or not (await self.inner.health()).holding_brick:
            self._at_slot = None
            # out and up as the place returns: its outcome is known, and a link lost on the way
            # out must not hide it (the next action waits for the flight, and meets the loss)
            self._in_background(self._fly(self.plan.visit(self.uav_id, brick)[1]))
        return ok

    async def _fly(self, waypoints: list[Ned]) -> None:
        for wp in waypoints:
            await self.inner.fly_to(wp)

    async def _enter(self, brick: Brick) -> None:
        """Wait at the holding point for a turn on which nobody is seen in the zone, go down to
        the flag point, and on (in to the slot's approach point) only if it got there in time
        and still nobody else is in the zone; else back up, and another turn."""
        next_report = self.clock.now()
        while True:
            now = self.clock.now()
            turn = self.plan.turn(self.uav_id, now)
            if turn == now:
                if not self._zone_taken():
                    await self.inner.fly_to(self.plan.flag(self.uav_id))
                    if self.plan.decided_in_time(self.uav_id, turn, self.clock.now()) and not self._zone_taken():
                        break
                    self.late_flags += 1
                    await self.inner.fly_to(self.hold)  # not seen in time, or not alone: give the turn up
                else:
                    self.zone_busy += 1
                turn = self.plan.turn(self.uav_id, self.clock.now() + self.plan.slot_s)
                now = self.clock.now()
            if self.log is not None and now >= next_report:  # alive, waiting for its turn
                self.log.emit(now, self.uav_id, "airspace_wait", brick.id,
                              to=[round(v, 2) for v in slot_approach(brick, self.plan.approach_m).as_tuple()])
                next_report = now + self.report_every_s
            await self.inner.check_alive()
            await self.clock.sleep_until(turn)
        self.visits += 1
        self._at_slot = brick.id
        for wp in self.plan.visit(self.uav_id, brick)[0]:
            await self.inner.fly_to(wp)

    def _zone_taken(self) -> bool:
        return any(self.plan.in_zone(p) for u, p in self.observe().items() if u != self.uav_id)

    # -- the rest ----------------------------------------------------------------------------------
    async def drop(self) -> None:
        await self._settle()
        await self.inner.drop()
        await self._leave_zone()

    async def land(self) -> None:
        """Home along the lane, and straight down."""
        await self._leave_zone()
        if self._home is not None:
            await self._lane(self._home.above(self.plan.hover_m))
        await self.inner.land_here()
