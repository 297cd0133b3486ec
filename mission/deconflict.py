"""Deconfliction: a vehicle that flies only what the airspace grants it (issue 10).

:class:`DeconflictedVehicle` wraps any :class:`~skymason.vehicles.base.Vehicle` and is one itself,
so the robots' life cycles (both strategies) are unchanged. Every flight is one of the
routes :meth:`skymason.planner.airspace.AirspacePlan.routes` offers (the straight line, a square exit
and entry at the wall, over a transit layer), flown only once
:class:`~skymason.planner.airspace.AirspaceReservations` has granted it whole, clear of the volume
every other UAV holds; as the UAV flies, what is behind it is given back. Refused, the UAV
hovers where it is (its reservation) and asks again every ``retry_s``; a UAV bound for a slot
may wait instead just outside the work zone; after ``park_after_s`` of refusals it climbs to
its parking altitude above all the layers, and routes on from there. A grasp is made at the
UAV's own pick pad, where it also waits with its brick and between tasks; a release only
after the flight to the slot's approach point was granted. Landing at the end flies home the
same way and gives the airspace back.

Reservations are swept volumes, not schedules, so they hold on every backend: a simulated
vehicle, a MAVLink autopilot with its own speed and timing (give the reservations a margin
for its tracking error), a UAV stopped mid-leg by an outage.

The reservations are shared by the fleet through the mission process: for the centralized
strategy they are part of the planner's state; for the communication-less one they stand for
what each UAV sees of the others' declared routes (Remote ID-like broadcasts of position and
next waypoints), with no message exchanged between robots.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable

from skymason.planner.airspace import AirspacePlan, AirspaceReservations
from skymason.planner.geometry import Ned
from skymason.planner.structure import Brick
from skymason.mission.events import EventLog
from skymason.vehicles.base import Vehicle, VehicleError
from skymason.vehicles.wrapper import VehicleWrapper
from skymason.vehicles.clock import Clock

__all__ = ["DeconflictedVehicle"]


class DeconflictedVehicle(VehicleWrapper):
    """``inner`` flying only granted routes (module docstring)."""

    def __init__(self, inner: Vehicle, plan: AirspacePlan, reservations: AirspaceReservations, clock: Clock, *,
                 approach_m: float = 1.0, hover_m: float = 2.0, retry_s: float = 0.5,
                 park_after_s: float = 15.0, progress_every_s: float = 0.5, log: EventLog | None = None,
                 report_every_s: float = 10.0, there_m: float = 0.5,
                 observe: Callable[[], dict[int, Ned]] | None = None) -> None:
        super().__init__(inner)
        self.plan = plan
        self.reservations = reservations
        self.clock = clock
        self.approach_m = approach_m
        self.hover_m = hover_m
        self.retry_s = retry_s
        self.park_after_s = park_after_s
        self.progress_every_s = progress_every_s
        self.there_m = there_m  # closer than this to a target is there (a MAVLink arrival is within its tolerance)
        self.log = log
        self.observe = observe  # a site camera: the UAVs in the air, where it sees them
        self.report_every_s = report_every_s
        self.waited_s = 0.0
        self.parked = 0
        self._carrying: Brick | None = None
        self._home: tuple[Ned, Ned] | None = None  # (the hover above home, home on the ground)
        self._leg_to: Ned | None = None  # the end of the leg being flown
        self._at_slot: int | None = None  # the brick whose slot the UAV is visiting
        self._way_out: list[Ned] | None = None  # the visit's reserved way back to the holding point
        self._flying = False  # a granted leg is being flown (its robot is at work, whatever the planner presumes)
        self._wake = asyncio.Event()  # set whenever airspace is given back
        reservations.listeners.append(self._wake.set)

    @property
    def pick_pad(self) -> Ned:
        """The UAV's own pick pad at the stock (the fetch flies there)."""
        return self.plan.pads[self.uav_id - 1]

    async def start(self) -> None:
        """Start the vehicle and hold the airspace where it is (on the ground, or the top of
        its take-off column with the column below it): a UAV not granted where it stands,
        after ``park_after_s`` (another's volume is there), cannot fly deconflicted."""
        await self.inner.start()
        if self._home is None:
            home = self.inner.home_point
            here = self.inner.position
            self._home = (home.above(self.hover_m), home) if home is not None else (here, Ned(here.north_m, here.east_m, 0.0))
        if self.reservations.held(self.uav_id) is not None:
            # a rejoin: it holds what it held, but its route was cut short: it may still be
            # finishing the leg it was on (an autopilot flies its last goto), nothing after it
            here = self.inner.position
            self.reservations.progress(self.uav_id, [here] + ([self._leg_to] if self._leg_to is not None else []))
            self._leg_to = None
            self._at_slot = self._way_out = None  # a visit cut short: nothing after the leg is held
            # and back above its own pad: a UAV left where it was cut short (above a slot, in a
            # corridor) and then given nothing to do would be in everybody's way for good
            if here.distance_to(self.pad_hover) >= self.there_m:
                await self._fly_to(self.pad_hover)
            return
        here = self.inner.position
        column = [here] + ([self._home[1]] if here.horizontal_distance_to(self._home[1]) < 0.05 else [])
        waited = 0.0
        while not self.reservations.request(self.uav_id, column):
            if waited >= self.park_after_s:
                raise VehicleError(self.uav_id, f"UAV {self.uav_id} at {here} is inside the airspace another UAV "
                                                "holds: it cannot fly deconflicted from there (spawn points at least "
                                                f"{self.reservations.separation.horizontal_m:g} m apart, plus the margin)")
            await self.clock.sleep(self.retry_s)
            waited += self.retry_s

    async def _grant(self, options: list[list[Ned]], *, patience_s: float | None = None,
                     kinds: list[str] | None = None, ticket: float | None = None,
                     way_outs: list[int | None] | None = None, leave: bool = False) -> int | None:
        """The index of the first of ``options`` (whole reservations from where the vehicle
        is: ``[here, ...]`` is prepended) granted, asked for again whenever airspace is given
        back (a reservation shrinks or ends: no polling), and at least every ``retry_s``;
        ``None`` after ``patience_s`` of refusals (default ``park_after_s``; ``inf``: until
        granted). With ``ticket`` the request queues in ticket order
        (:meth:`~skymason.planner.airspace.AirspaceReservations.request`); ``way_outs`` are
        where each option's way out starts (an index into it), and ``leave`` asks for a way
        out now (:meth:`~skymason.planner.airspace.AirspaceReservations.leave`)."""
        patience_s = self.park_after_s if patience_s is None else patience_s
        t0 = next_report = self.clock.now()
        await self.inner.check_alive()  # a lost vehicle is granted nothing (a grant is a sign of life)
        try:
            while True:
                self._wake.clear()
                here = self.inner.position
                for i, route in enumerate(options):
                    w = way_outs[i] if way_outs is not None else None
                    if (self.reservations.leave(self.uav_id, [here, *route]) if leave else
                            self.reservations.request(self.uav_id, [here, *route], ticket,
                                                      None if w is None else w + 1)):
                        self.reservations.withdraw(self.uav_id)
                        if self.log is not None:  # also a sign of life: a detour takes longer than believed
                            end = route[-1]
                            length = sum(a.distance_to(b) for a, b in zip([here, *route], route))
                            self.log.emit(self.clock.now(), self.uav_id, "airspace_grant",
                                          self._carrying.id if self._carrying is not None else None,
                                          to=[round(end.north_m, 2), round(end.east_m, 2), round(end.down_m, 2)],
                                          route=kinds[i] if kinds else None, legs=len(route),
                                          length_m=round(length, 2))
                        self.waited_s += self.clock.now() - t0
                        return i
                now = self.clock.now()
                if now - t0 >= patience_s - 1e-9:
                    self.waited_s += now - t0
                    return None
                if self.log is not None and now >= next_report:  # alive, waiting for airspace
                    b = self._carrying
                    end = options[0][-1]
                    self.log.emit(now, self.uav_id, "airspace_wait", b.id if b is not None else None,
                                  to=[round(end.north_m, 2), round(end.east_m, 2), round(end.down_m, 2)])
                    next_report = now + self.report_every_s
                await self.inner.check_alive()
                timeout = min(self.retry_s if ticket is None else self.report_every_s, t0 + patience_s - now)
                waiter = asyncio.ensure_future(self._wake.wait())
                try:
                    await asyncio.wait({waiter}, timeout=max(timeout, 1e-3) / self.clock.speedup)
                finally:
                    waiter.cancel()
        finally:
            self.reservations.withdraw(self.uav_id)

    async def _route(self, routes: list[list[Ned]], patience_s: float | None = None,
                     column: Ned | None = None, kinds: list[str] | None = None) -> int | None:
        """Fly the first of ``routes`` that is granted whole (every leg, or none)
        (:meth:`_grant`); returns the index of the route flown, ``None`` after
        ``patience_s`` (default ``park_after_s``) of refusals. ``column`` (the work point
        below a route's end: a pad, a slot, home on the ground) is asked for with each route,
        not flown: what the vehicle does there (a grasp, a release, a landing) stays in it."""
        n_full = sum(1 for r in routes if r and r[-1] == routes[0][-1])  # routes to the target, not to a stage
        belows = [[column] if column is not None and i < n_full else [] for i in range(len(routes))]
        got = await self._grant([r + b for r, b in zip(routes, belows)], patience_s=patience_s, kinds=kinds)
        if got is not None:
            await self._fly(routes[got], belows[got])
        return got

    async def _fly(self, waypoints: list[Ned], below: list[Ned]) -> None:
        """Fly the granted legs one after the other, giving back what is behind: every
        ``progress_every_s`` the reservation shrinks to where the vehicle is and what is left
        (``below``: what is reserved after the legs, kept: the work column at the end, a
        visit's way out)."""
        for k, wp in enumerate(waypoints):
            rest = waypoints[k + 1:] + below
            self._leg_to = wp
            leg = asyncio.ensure_future(self.inner.fly_to(wp))
            self._flying = True
            try:
                while True:
                    done, _ = await asyncio.wait({leg}, timeout=self.progress_every_s / self.clock.speedup)
                    if done:
                        break
                    self.reservations.progress(self.uav_id, [self.inner.position, wp, *rest])
            finally:
                self._flying = False
                if not leg.done():
                    leg.cancel()
            leg.result()
            self._leg_to = None
            self.reservations.progress(self.uav_id, [wp, *rest])

    def contain(self) -> None:
        """The vehicle has been silent past the rejoin window: its reservation shrinks to where
        it was last known and the leg it was flying, all it may still do by itself. It is
        never given up while the vehicle may be in the air (silent is not gone); a rejoin
        (:meth:`start`) starts from it. Given up if a site camera (``observe``) no longer
        sees the UAV in the air (it fell), or if there is no camera to tell (MAVLink vehicles
        without a site component: the airspace of a vehicle silent past the window is given
        back, as it must be for the others to finish, at the risk that it comes back)."""
        seen = None if self.observe is None else self.uav_id in self.observe()
        if seen is False:  # the camera sees it fall (out of the air): even a leg it was flying is over
            self.reservations.release(self.uav_id)
            return
        if self._flying:  # presumed failed, but still flying what it was granted (a silent link, a slow leg)
            return
        if seen is None:
            self.reservations.release(self.uav_id)
            return
        if self.reservations.held(self.uav_id) is not None:
            here = self.inner.position
            self.reservations.progress(self.uav_id, [here] + ([self._leg_to] if self._leg_to is not None else []))

    def holds_air(self) -> bool:
        """Is airspace reserved for this UAV (it is, or may still be, in the air)?"""
        return self.reservations.held(self.uav_id) is not None

    def wait_point(self, brick: Brick) -> Ned:
        """Not the segment's safe point, shared by every UAV working on that segment: where
        the UAV waits with ``brick`` for its visit. Its own pad hover point, where it grasps,
        if the way straight from there to the slot is free now (the visit will go that way,
        :meth:`place`); else its own holding point near the wall, out of everyone's way, to
        be ready the moment the slot's zone frees."""
        here = self.inner.position
        if here.distance_to(self.pad_hover) < self.there_m:
            inbound = self.plan.direct(self.uav_id, brick)
            route = [here, *inbound, brick.pose.position, inbound[-1], *self.plan.way_out(self.uav_id, brick)] \
                if inbound else []
            if route and self.reservations.free(self.uav_id, route, len(inbound) + 1):
                return self.pad_hover
        return self.hold

    @property
    def hold(self) -> Ned:
        return self.plan.holds[self.uav_id - 1]

    @property
    def pad_hover(self) -> Ned:
        """Where the UAV waits with a brick, and for its next one: ``hover_m`` above its own
        pick pad (nobody else's pad, nobody's work zone)."""
        return self.pick_pad.above(self.hover_m)

    async def fly_to(self, target: Ned, *, stage: bool = False, column: Ned | None = None) -> None:
        """Fly to ``target`` the deconflicted way (:meth:`_fly_to`), once out of the work zone
        (a UAV still at a slot leaves by the way out its visit reserved)."""
        await self._settle()
        if self._way_out is not None:
            await self._leave_slot()
        await self._fly_to(target, stage=stage, column=column)

    async def _fly_to(self, target: Ned, *, stage: bool = False, column: Ned | None = None) -> None:
        """Fly to ``target`` by the shortest route granted: the straight line if it is free,
        else over the lowest transit layer that is. With ``stage`` (a slot's approach point),
        a UAV refused every route flies to :meth:`~skymason.planner.airspace.AirspacePlan.front`
        instead, just outside the work zone, and waits there."""
        if column is None and target.horizontal_distance_to(self.pick_pad) < 0.05:
            column = self.pick_pad  # the grasp goes down to the pad
        if self.inner.position.distance_to(target) < self.there_m:
            return
        while True:
            options = self.plan.routes(self.uav_id, self.inner.position, target)
            kinds, routes = [k for k, _ in options], [r for _, r in options]
            if stage:  # somewhere to wait near the slot: in front of it, or on the way to it
                for waypoint in (self.plan.front(target), self.plan.stage(target, self.inner.position)):
                    if waypoint is not None and self.inner.position.distance_to(waypoint) >= self.there_m:
                        routes.append(self.plan.square(self.inner.position, [waypoint]))
                        kinds.append("stage")
            got = await self._route(routes, column=column, kinds=kinds)
            if got is not None and routes[got][-1] == target:
                return
            if got is not None:
                continue  # at the stage: on from there
            # refused too long: park straight up above every layer (if that is free), then
            # route on from there
            here = self.inner.position
            park = Ned(here.north_m, here.east_m, self.plan.park_down_m(self.uav_id))
            if here.distance_to(park) > 0.05 and await self._route([[park]], kinds=["park"]) is not None:
                self.parked += 1

    async def pick(self, brick: Brick, stock: Ned) -> bool:
        """A grasp at the UAV's own pad (it is there: the fetch flew it to the pad's hover point)."""
        await self._settle()
        ok = await self.inner.pick(brick, self.pick_pad)
        self._carrying = brick if ok else None
        return ok

    async def place(self, brick: Brick) -> bool:
        """One release of ``brick``: the first place of a brick is a *visit*, from the
        holding point to the slot's approach point and back, granted whole (way in, the
        column down to the slot, way out: a UAV at the slot can always leave), queued in the
        order the UAVs asked (:meth:`_grant`'s ticket) and flown as soon as the air is
        given back; a failed release that keeps the brick stays there for the next one; a
        placed or fallen brick sends the UAV out the way it has reserved."""
        if self._at_slot != brick.id:
            await self._settle()
            await self._visit(brick)
        ok = await self.inner.place(brick)
        if ok or not (await self.inner.health()).holding_brick:
            self._carrying = None
            self._clear_the_wall()
        return ok

    async def _visit(self, brick: Brick) -> None:
        """Into ``brick``'s slot (:meth:`place`) from the holding point, by the first granted
        of: over, to :meth:`~skymason.planner.airspace.AirspacePlan.above` the slot (the rest,
        down, the column and the way out, granted from there), or the whole ``under`` visit.
        Each visit is granted with its way out, whose check skips UAVs already leaving (it
        is asked for again before it is flown, :meth:`_leave_slot`)."""
        above = self.plan.above(brick)
        slot = brick.pose.position
        ticket = self.clock.now()
        here = self.inner.position
        visits = {kind: (inbound, outbound) for kind, inbound, outbound in self.plan.visits(self.uav_id, brick)}

        def whole(inbound: list[Ned], outbound: list[Ned]) -> tuple[list[Ned], int]:
            return inbound + [slot, inbound[-1]] + outbound, len(inbound) + 1

        # the rest of an over visit from above the slot: whoever waits above may wait there
        # only where no circle of waits for the way down can close (AirspaceReservations.may_wait_above)
        down = [above, *whole(visits["over"][0][1:], visits["over"][1])[0]] if "over" in visits else []
        may_wait_above = "over" in visits and self.reservations.may_wait_above(self.uav_id, above, down)
        if here.distance_to(self.pad_hover) < self.there_m:
            # straight from the pad when nobody is in the way (a wide wall, a free zone), else
            # straight over to above the slot if that is free, else by the holding point
            inbound, outbound = self.plan.direct(self.uav_id, brick), self.plan.way_out(self.uav_id, brick)
            top = Ned(here.north_m, here.east_m, above.down_m)
            routes, kinds = [inbound + [slot, inbound[-1]] + outbound], ["direct"]
            outs: list[int | None] = [len(inbound) + 1]
            if may_wait_above:
                routes, kinds, outs = routes + [[top, above]], kinds + ["above"], outs + [None]
            got = await self._grant(routes, patience_s=0.0, kinds=kinds, ticket=ticket, way_outs=outs)
            if got == 0:
                self._at_slot, self._way_out = brick.id, outbound
                await self._fly(inbound, [slot, inbound[-1]] + outbound)
                return
            if got == 1:
                self.reservations.above_waits[self.uav_id] = (above, tuple(down))
                await self._fly([top, above], [])
        if min(self.inner.position.distance_to(p) for p in (self.hold, above)) >= self.there_m:
            await self._fly_to(self.hold)
            may_wait_above = "over" in visits and self.reservations.may_wait_above(self.uav_id, above, down)

        kind = next(iter(visits))
        if "over" in visits and self.inner.position.distance_to(above) >= self.there_m:
            under, under_out = whole(*visits["under"])
            ways = self.plan.to_above(self.uav_id, self.inner.position, brick) if may_wait_above else []
            got = await self._grant([*ways, under], patience_s=float("inf"),
                                    kinds=["above", "above, over", "under"][:len(ways)] + ["under"],
                                    ticket=ticket, way_outs=[None] * len(ways) + [under_out])
            assert got is not None  # (no patience limit)
            if got == len(ways):
                kind = "under"
            else:  # above the slot: wait there for the rest
                self.reservations.above_waits[self.uav_id] = (above, tuple(down))
                await self._fly(ways[got], [])
        if kind == "over" and self.inner.position.distance_to(above) < self.there_m:
            inbound, outbound = visits["over"]
            visits["over"] = inbound[1:], outbound
            route, out_at = whole(*visits["over"])
            try:
                await self._grant([route], patience_s=float("inf"), kinds=["down"], ticket=ticket, way_outs=[out_at])
            finally:
                self.reservations.above_waits.pop(self.uav_id, None)
        elif kind != "under":
            route, out_at = whole(*visits[kind])
            await self._grant([route], patience_s=float("inf"), kinds=[kind], ticket=ticket, way_outs=[out_at])
        inbound, outbound = visits[kind]
        self._at_slot, self._way_out = brick.id, outbound
        await self._fly(inbound, [slot, inbound[-1]] + outbound)

    def _clear_the_wall(self) -> None:
        """Done at the slot (placed, or the brick fell): out of the work zone by the way out
        reserved with the visit, to the holding point, so that a UAV waiting for work never
        sits where another must place. The flight starts now, in the background, and the
        place returns at once: the planner hears of the placement when it happens."""
        self._in_background(self._leave_slot())

    async def _leave_slot(self) -> None:
        """The way out, asked for again (it may have been granted over the air of a UAV then
        leaving, which is gone by now or soon) and flown."""
        way_out, self._way_out, self._at_slot = self._way_out, None, None
        if way_out:
            await self._grant([way_out], patience_s=float("inf"), kinds=["out"], leave=True)
            await self._fly(way_out, [])

    async def drop(self) -> None:
        await self._settle()
        await self.inner.drop()
        self._carrying = None
        self._clear_the_wall()

    async def land(self) -> None:
        """Home the deconflicted way, to the hover above home with the column below it
        granted, and land straight down there. The column stays reserved: a vehicle on the
        ground at the end of its mission is still under whoever would fly over it."""
        if self._home is not None:
            top, ground = self._home
            await self.fly_to(top, column=ground)
        else:
            await self._settle()
        await self.inner.land_here()
