"""Deconfliction: a vehicle that flies only what the airspace grants it (issue 10).

:class:`DeconflictedVehicle` wraps any :class:`~vehicles.base.Vehicle` and is one itself,
so the robots' life cycles (both strategies) are unchanged. Every flight becomes the route
of :meth:`planner.airspace.AirspacePlan.route` (up to the UAV's own transit layer, across,
down), and each leg is flown only once :class:`~planner.airspace.AirspaceReservations` has
granted it free of every other UAV's granted legs and hover points. Refused, the UAV hovers
where it is (its reservation) and asks again every ``retry_s``; after ``park_after_s`` of
refusals it climbs to its parking altitude above all the layers, and routes on from there.
A grasp is made at the UAV's own pick pad; a release only after the flight to the slot's
approach point was granted. Landing at the end flies home the same way and gives the
airspace back.

The reservations are shared by the fleet through the mission process: for the centralized
strategy they are part of the planner's state; for the communication-less one they stand for
what each UAV sees of the others' declared tracks (Remote ID-like broadcasts of position and
next waypoint), with no message exchanged between robots.
"""

from __future__ import annotations

from planner.airspace import AirspacePlan, AirspaceReservations
from planner.separation import Path
from planner.geometry import Ned
from planner.structure import Brick
from planner.durations import slot_approach
from mission.events import EventLog
from vehicles.base import Health, Vehicle
from vehicles.clock import Clock

__all__ = ["DeconflictedVehicle"]


class DeconflictedVehicle(Vehicle):
    """``inner`` flying only granted legs (module docstring). ``speed_m_s`` is the speed the
    grants assume for its flights (the simulated vehicle's cruise speed, exactly)."""

    def __init__(self, inner: Vehicle, plan: AirspacePlan, reservations: AirspaceReservations, clock: Clock, *,
                 speed_m_s: float, approach_m: float = 1.0, retry_s: float = 0.5, park_after_s: float = 15.0,
                 log: EventLog | None = None, report_every_s: float = 10.0) -> None:
        self.inner = inner
        self.uav_id = inner.uav_id
        self.plan = plan
        self.reservations = reservations
        self.clock = clock
        self.speed_m_s = speed_m_s
        self.approach_m = approach_m
        self.retry_s = retry_s
        self.park_after_s = park_after_s
        self.site_source = inner.site_source
        self.log = log
        self.report_every_s = report_every_s
        self.waited_s = 0.0
        self.parked = 0
        self._carrying: Brick | None = None

    @property
    def pick_pad(self) -> Ned:
        """The UAV's own pick pad at the stock (the fetch flies there)."""
        return self.plan.pads[self.uav_id - 1]

    @property
    def position(self) -> Ned:
        return self.inner.position

    async def start(self) -> None:
        await self.inner.start()

    async def _route(self, waypoints: list[Ned]) -> bool:
        """Fly the whole route once granted as one (every leg, or none); False after
        ``park_after_s`` of refusals."""
        waited = 0.0
        while True:
            now = self.clock.now()
            times, points, t, p = [now], [self.inner.position], now, self.inner.position
            for wp in waypoints:
                t += p.distance_to(wp) / self.speed_m_s
                times.append(t)
                points.append(wp)
                p = wp
            if self.reservations.request_path(self.uav_id, Path(tuple(times), tuple(points))):
                for wp in waypoints:
                    await self.inner.fly_to(wp)
                return True
            if waited >= self.park_after_s:
                return False
            if self.log is not None and waited % self.report_every_s < 1e-9:  # alive, waiting for airspace
                b = self._carrying
                self.log.emit(now, self.uav_id, "airspace_wait", b.id if b is not None else None,
                              to=[round(waypoints[-1].north_m, 2), round(waypoints[-1].east_m, 2),
                                  round(waypoints[-1].down_m, 2)])
            await self.inner.check_alive()
            await self.clock.sleep(self.retry_s)
            waited += self.retry_s
            self.waited_s += self.retry_s

    async def fly_to(self, target: Ned) -> None:
        """Fly the route to ``target``, each leg once granted. A segment's safe point is a
        point of transit shared by every UAV working on that segment: the UAV stops at its own
        layer above it instead of coming down to it."""
        if any(target.distance_to(p) < 1e-6 for p in self.plan.structure.safe_points.values()):
            # a segment's safe point is shared by every UAV: wait at its own holding point
            target = self.plan.holds[self.uav_id - 1]
        while True:
            if await self._route(self.plan.route(self.uav_id, self.inner.position, target)):
                return
            # refused too long: park straight up above every layer (if that is free), then
            # route on from there
            here = self.inner.position
            park = Ned(here.north_m, here.east_m, self.plan.park_down_m(self.uav_id))
            if here.distance_to(park) > 0.05 and await self._route([park]):
                self.parked += 1

    async def pick(self, brick: Brick, stock: Ned) -> bool:
        """A grasp at the UAV's own pad (it is there: the fetch flew it to the pad's hover point)."""
        ok = await self.inner.pick(brick, self.pick_pad)
        self._carrying = brick if ok else None
        return ok

    async def place(self, brick: Brick) -> bool:
        await self.fly_to(slot_approach(brick, self.approach_m))
        ok = await self.inner.place(brick)
        if ok or not (await self.inner.health()).holding_brick:
            self._carrying = None
            await self._clear_the_wall()
        return ok

    async def _clear_the_wall(self) -> None:
        """Done at the slot (placed, or the brick fell): out of the work zone to its holding
        point, so that a UAV waiting for work never sits where another must place."""
        await self.fly_to(self.plan.holds[self.uav_id - 1])

    async def observe_site(self) -> frozenset[int]:
        return await self.inner.observe_site()

    async def health(self) -> Health:
        return await self.inner.health()

    async def check_alive(self) -> None:
        await self.inner.check_alive()

    async def drop(self) -> None:
        await self.inner.drop()
        self._carrying = None
        await self._clear_the_wall()

    async def land(self) -> None:
        """Home the deconflicted way, land, and give the airspace back."""
        spawn = getattr(self.inner, "home_point", None)
        if spawn is not None:
            await self.fly_to(spawn)
        await self.inner.land()
        self.reservations.release(self.uav_id)

    async def close(self) -> None:
        await self.inner.close()
