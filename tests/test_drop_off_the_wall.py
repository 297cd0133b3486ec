"""A brick that has nowhere to go is let go of off the wall (where its UAV waited), never over
the slots: over the wall it would fall into a neighbouring empty slot, as the mock's gripper
(and gravity) would have it. That slip made a communication-less mission on three mock
vehicles end "incomplete" about one run in three: a slot filled that no UAV had been given."""

from __future__ import annotations

import asyncio

from skymason.mission.events import EventLog
from skymason.mission.metrics import UavStats
from skymason.mission.pick_and_place import Delivery, GateAnswer, deliver
from skymason.planner.durations import slot_approach
from skymason.planner.geometry import Ned
from skymason.planner.library import icuas2020
from skymason.vehicles import Clock, Health, Vehicle


class Recorder(Vehicle):
    def __init__(self, clock: Clock, at: Ned) -> None:
        self.uav_id, self.clock, self.at, self.calls = 1, clock, at, []

    async def start(self) -> None:
        pass

    async def fly_to(self, target: Ned) -> None:
        self.calls.append(("fly_to", target))
        self.at = target

    async def pick(self, brick, stock) -> bool:
        return True

    async def place(self, brick) -> bool:
        self.at = slot_approach(brick, 0.2)
        self.calls.append(("place", self.at))
        return False  # the release fails: still held, at the slot

    async def drop(self) -> None:
        self.calls.append(("drop", self.at))

    async def health(self) -> Health:
        return Health(1, alive=True, armed=True, position=self.at, last_heard_s=self.clock.now(), holding_brick=True)

    @property
    def position(self) -> Ned:
        return self.at


def deliver_with(answers: list[GateAnswer], brick_index: int):
    """Deliver brick ``brick_index`` of icuas2020 from its waiting point with these gate
    answers; the outcome, the vehicle's calls and the waiting point."""
    s = icuas2020()
    brick = s.bricks[brick_index]
    wait = s.safe_point(brick)

    async def main():
        clock = Clock()
        v = Recorder(clock, wait)
        given = iter(answers)

        async def gate():
            return next(given), 0.0

        out = await deliver(v, brick, gate, clock, EventLog(), UavStats(1), away=wait)
        return out, v.calls

    out, calls = asyncio.run(main())
    return out, calls, wait


def test_a_brick_closed_after_a_failed_release_is_dropped_where_the_uav_waited():
    out, calls, wait = deliver_with([GateAnswer.GO, GateAnswer.CLOSED], 6)
    assert out is Delivery.DROPPED
    kinds = [k for k, _ in calls]
    assert kinds == ["place", "fly_to", "drop"], calls
    assert calls[-1][1] == wait  # let go of at the waiting point, off the wall
    assert calls[0][1] != wait


def test_at_the_waiting_point_already_it_drops_at_once():
    out, calls, wait = deliver_with([GateAnswer.CLOSED], 3)
    assert out is Delivery.DROPPED
    assert calls == [("drop", wait)]
