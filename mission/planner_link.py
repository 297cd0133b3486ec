"""The radio between robots and the centralized planner.

Robots ``await link.send(message)`` and get the planner's reply; the link stamps each
message with the mission time, runs the (sans-IO) planner, logs re-allocations, and arms a
timer at the planner's next fault-detection deadline so a silent robot is noticed even when
nobody else speaks. ``latency_s`` models a one-way radio delay each way.

:meth:`PlannerLink.on_event` (an event-log listener) sends the planner a
:class:`~skymason.planner.messages.Progress` report for every step a robot finishes on its brick (a
grasp or release attempt, the arrival at the wall), after ``latency_s``: the robot is alive.
"""

from __future__ import annotations

import asyncio
from typing import Any

from skymason.planner.centralized import CentralizedPlanner
from skymason.mission.events import EventLog
from skymason.planner.messages import Progress, Reply, RobotMessage
from skymason.vehicles.clock import Clock

PROGRESS_EVENTS = frozenset({"pick_ok", "pick_fail", "place_fail", "at_wall", "airspace_wait", "airspace_grant"})

__all__ = ["PlannerLink"]


class PlannerLink:
    def __init__(self, planner: CentralizedPlanner, clock: Clock, log: EventLog, *, latency_s: float = 0.0,
                 wake_on_change: bool = False) -> None:
        self.planner = planner
        self.clock = clock
        self.log = log
        self.latency_s = latency_s
        self._logged = 0
        self._timer: asyncio.TimerHandle | None = None
        self._timer_at: float | None = None
        self.messages = 0
        self.wake_on_change = wake_on_change
        self._openings = planner.openings
        self._opening = asyncio.Event()

    async def send(self, msg: RobotMessage) -> Reply:
        if self.latency_s:
            await self.clock.sleep(self.latency_s)
        self.messages += 1
        now = self.clock.now()
        reply = self.planner.handle(msg, now)
        self._after()

        if self.latency_s:
            await self.clock.sleep(self.latency_s)
        return reply

    def on_event(self, rec: dict[str, Any]) -> None:
        """Report a robot's finished step to the planner (see the module docstring)."""
        if rec["event"] not in PROGRESS_EVENTS or rec["uav"] is None:
            return
        msg = Progress(uav=rec["uav"], brick=rec["brick"] if rec["brick"] is not None else -1)
        if self.latency_s:
            self.clock.call_at(self.clock.now() + self.latency_s, self._deliver, msg)
        else:
            self._deliver(msg)

    def _deliver(self, msg: RobotMessage) -> None:
        self.messages += 1
        self.planner.handle(msg, self.clock.now())
        self._after()

    async def next_opening(self, timeout_s: float) -> None:
        """Wait until the planner has a change that can give an idle robot work (a placement,
        a release: :attr:`CentralizedPlanner.openings`), or ``timeout_s`` mission seconds;
        without ``wake_on_change``, just ``timeout_s`` (the robots poll, as in the paper)."""
        if not self.wake_on_change:
            await self.clock.sleep(timeout_s)
            return
        waiter = asyncio.ensure_future(self._opening.wait())
        try:
            await asyncio.wait({waiter}, timeout=max(timeout_s, 0.0) / self.clock.speedup)
        finally:
            waiter.cancel()

    def _after(self) -> None:
        if self.planner.openings != self._openings:
            self._openings = self.planner.openings
            self._opening.set()
            self._opening = asyncio.Event()
        log = self.planner.stats.reallocation_log
        while self._logged < len(log):
            r = log[self._logged]
            self.log.emit(r.t_s, r.uav, "reallocated", r.brick, reason=r.reason)
            self._logged += 1
        dl = self.planner.next_deadline()
        if dl != self._timer_at:
            if self._timer is not None:
                self._timer.cancel()
            self._timer = self.clock.call_at(dl, self._on_deadline) if dl is not None else None
            self._timer_at = dl

    def _on_deadline(self) -> None:
        self._timer = None
        self._timer_at = None
        self.planner.check(self.clock.now())
        self._after()

    @property
    def reallocations(self) -> int:
        return self.planner.stats.reallocations

    def close(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
