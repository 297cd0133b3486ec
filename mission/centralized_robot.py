"""The robot life cycle of the communication-based strategy (paper Fig. 5).

A robot asks the planner for a task, executes the pick-and-place (Fig. 6), notifies the
planner, and repeats until it is sent home. ``Wait`` replies are slept through and counted
as waiting time. A lost vehicle is reported to the planner through the link (the ground
station noticed the silence) and the robot ends.
"""

from __future__ import annotations

from collections.abc import Callable

from skymason.planner.messages import Abandon, Closed, Dropped, Go, GoHome, Hold, Lost, PlaceCheck, Placed, Task, TaskRequest, Wait
from skymason.planner.structure import Structure
from skymason.mission.events import EventLog
from skymason.mission.metrics import UavStats
from skymason.mission.pick_and_place import Delivery, GateAnswer, pick_and_place, with_recovery
from skymason.mission.planner_link import PlannerLink
from skymason.vehicles.base import Vehicle
from skymason.vehicles.clock import Clock

__all__ = ["run_centralized_robot"]


async def run_centralized_robot(vehicle: Vehicle, link: PlannerLink, structure: Structure, clock: Clock,
                                log: EventLog, stats: UavStats, *, hover_m: float = 2.0,
                                mission_done: Callable[[], bool] = lambda: False,
                                rejoin_window_s: float = 120.0, max_attempts: int = 0,
                                confirm_place: bool = False,
                                others_at_work: Callable[[], bool] = lambda: False) -> UavStats:
    """Run one robot until it is sent home, or lost for good. A vehicle lost and back within
    ``rejoin_window_s`` seconds, or later while ``others_at_work()``, rejoins the mission."""
    return await with_recovery(
        vehicle, lambda: _life_cycle(vehicle, link, structure, clock, log, stats, hover_m, max_attempts,
                                     confirm_place), clock, log, stats,
        on_lost=lambda reason: link.send(Lost(uav=vehicle.uav_id, reason=reason)), mission_done=mission_done,
        window_s=rejoin_window_s, others_at_work=others_at_work)


async def _life_cycle(vehicle: Vehicle, link: PlannerLink, structure: Structure, clock: Clock,
                      log: EventLog, stats: UavStats, hover_m: float, max_attempts: int,
                      confirm_place: bool) -> UavStats:
    uav = vehicle.uav_id
    await vehicle.start()
    while True:
        await vehicle.check_alive()  # a silent vehicle must not be given a task
        reply = await link.send(TaskRequest(uav=uav, position=vehicle.position))
        if isinstance(reply, GoHome):
            log.emit(clock.now(), uav, "go_home")
            stats.finished_s = clock.now()
            await vehicle.land()
            stats.landed = True
            return stats
        if isinstance(reply, Wait):
            t = clock.now()
            log.emit(t, uav, "wait")
            await link.next_opening(reply.retry_after_s)  # no polling: woken when work may be there
            stats.waiting_s += clock.now() - t
            stats.span("waiting", t, clock.now())
            continue
        assert isinstance(reply, Task)
        brick = structure.brick(reply.brick)
        log.emit(clock.now(), uav, "assigned", brick.id, risky=reply.risky,
                 expected_done_s=round(reply.expected_done_s, 3))

        async def gate() -> tuple[GateAnswer, float]:
            r = await link.send(PlaceCheck(uav=uav, brick=brick.id))
            if isinstance(r, Go):
                return GateAnswer.GO, 0.0
            if isinstance(r, Hold):
                return GateAnswer.HOLD, r.retry_after_s
            if isinstance(r, Abandon):
                return GateAnswer.ABANDON, 0.0
            assert isinstance(r, Closed)
            return GateAnswer.CLOSED, 0.0

        outcome = await pick_and_place(vehicle, structure, brick, gate, clock, log, stats, hover_m,
                                       max_attempts=max_attempts, confirm=confirm_place)

        if outcome in (Delivery.PLACED, Delivery.FOUND_PLACED):
            await link.send(Placed(uav=uav, brick=brick.id))
        else:
            await link.send(Dropped(uav=uav, brick=brick.id))
