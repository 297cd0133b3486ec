"""The robot life cycle of the communication-less strategy (paper Fig. 8).

Each robot observes the construction through its own vehicle (``observe_site``), asks its
own :class:`~skymason.planner.decentralized.CommunicationlessAgent` what to do, and executes the
pick-and-place. No message passes between robots, nor to a planner: the only shared thing
is the wall itself. At the wall a robot looks again: if the slot is already filled (another
robot took the brick over), it drops its brick.

Deconflicted (vehicles in lanes, :class:`~skymason.mission.lane_vehicle.LaneVehicle`), the robot's
gate waits for the brick's dependencies and then for the way in to the slot
(:meth:`~skymason.mission.lane_vehicle.LaneVehicle.enter`) before the first release, and drops the
brick at its holding point if the slot is seen filled meanwhile; the offline partition is then :func:`lane_partition_method`'s, and the lanes'
holding points are put where each UAV's bricks are.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable, Coroutine, Sequence, Set as AbstractSet
from typing import TYPE_CHECKING, Any

from skymason.planner.decentralized import CommunicationlessAgent, Execute, Finished, Observe
from skymason.planner.partition import DEFAULT_METHOD
from skymason.planner.structure import Brick, Structure
from skymason.mission.events import EventLog
from skymason.mission.lane_vehicle import LaneVehicle
from skymason.mission.metrics import UavStats
from skymason.mission.pick_and_place import Delivery, GateAnswer, pick_and_place, with_recovery
from skymason.vehicles.base import Vehicle
from skymason.vehicles.clock import Clock

if TYPE_CHECKING:
    from skymason.mission.config import MissionConfig
    from skymason.mission.prepared import Prepared

__all__ = ["run_decentralized_robot", "decentralized_coroutines", "NoLink", "lane_partition_method", "Entry"]

Entry = Callable[[Brick, Callable[[AbstractSet[int]], bool], float], Awaitable[bool]]
"""How a robot waits for the way in to a slot: ``entry(brick, feasible, seen_s)`` -> ``False`` if
the brick was seen on the wall meanwhile (:meth:`LaneVehicle.enter`)."""

LANE_PARTITION = "zones"
"""The partition method the communication-less strategy flies in lanes with, unless another
than the default is asked for: zones along the wall, one per lane (:mod:`skymason.planner.partition`)."""


def lane_partition_method(asked: str) -> str:
    """The partition a deconflicted (lane) communication-less mission uses when ``asked`` (the
    configuration's) is the default: the geometric ``zones``, so that UAVs work apart and their
    holding points are near their work. Any other method asked for is kept."""
    return LANE_PARTITION if asked == DEFAULT_METHOD else asked


class NoLink:
    """What the communication-less strategy has instead of a planner link: nothing.

    It only counts the emergent re-allocations the agents made, for the metrics."""

    def __init__(self, agents: Sequence[CommunicationlessAgent]) -> None:
        self._agents = agents
        self.messages = 0

    @property
    def reallocations(self) -> int:
        return sum(a.decisions["reallocated"] + a.decisions["extension"] for a in self._agents)

    def close(self) -> None:
        pass


async def run_decentralized_robot(vehicle: Vehicle, agent: CommunicationlessAgent, structure: Structure,
                                  clock: Clock, log: EventLog, stats: UavStats, *, observe_period_s: float = 1.0,
                                  hover_m: float = 2.0, mission_done: Callable[[], bool] = lambda: False,
                                  rejoin_window_s: float = 120.0, max_attempts: int = 0,
                                  confirm_place: bool = False, entry: Entry | None = None) -> UavStats:
    """Run one robot until the wall is complete, or it is lost for good. A vehicle lost and
    back within ``rejoin_window_s`` seconds carries on (it tells nobody: there is nobody).
    ``entry`` (deconflicted vehicles) waits for the way in to a slot before its first release."""
    return await with_recovery(
        vehicle, lambda: _life_cycle(vehicle, agent, structure, clock, log, stats, observe_period_s, hover_m, max_attempts,
                                     confirm_place, entry),
        clock,
        log, stats, mission_done=mission_done, window_s=rejoin_window_s)


async def _life_cycle(vehicle: Vehicle, agent: CommunicationlessAgent, structure: Structure, clock: Clock,
                      log: EventLog, stats: UavStats, observe_period_s: float, hover_m: float,
                      max_attempts: int, confirm_place: bool, entry: Entry | None) -> UavStats:
    uav = vehicle.uav_id
    graph = agent.graph
    await vehicle.start()
    while True:
        observed = await vehicle.observe_site()
        d = agent.decide(observed, clock.now())
        if isinstance(d, Finished):
            log.emit(clock.now(), uav, "go_home")
            stats.finished_s = clock.now()
            await vehicle.land()
            return stats
        if isinstance(d, Observe):
            t = clock.now()
            await clock.sleep(observe_period_s)
            stats.waiting_s += clock.now() - t
            stats.span("waiting", t, clock.now(), d.target)
            continue
        assert isinstance(d, Execute)
        brick = structure.brick(d.brick)
        log.emit(clock.now(), uav, "assigned", brick.id, kind=d.kind, risky=d.kind == "risky",
                 owner=agent.owner[brick.id])

        async def gate() -> tuple[GateAnswer, float]:
            seen = await vehicle.observe_site()
            if brick.id in seen:
                return GateAnswer.CLOSED, 0.0
            if entry is not None:  # its dependencies, then the way in, unless the slot is seen filled meanwhile
                t = clock.now()
                try:
                    went_in = await entry(brick, lambda wall: graph.is_feasible(brick.id, wall),
                                          t if graph.is_feasible(brick.id, seen) else None)
                finally:
                    stats.waiting_s += clock.now() - t
                    stats.span("holding", t, clock.now(), brick.id)
                return (GateAnswer.GO if went_in else GateAnswer.CLOSED), 0.0
            if not graph.is_feasible(brick.id, seen):
                return GateAnswer.HOLD, observe_period_s
            return GateAnswer.GO, 0.0

        outcome = await pick_and_place(vehicle, structure, brick, gate, clock, log, stats, hover_m,
                                       max_attempts=max_attempts, confirm=confirm_place)
        assert outcome in (Delivery.PLACED, Delivery.DROPPED, Delivery.FOUND_PLACED)


def decentralized_coroutines(cfg: MissionConfig, prep: Prepared, vehicles: Sequence[Vehicle], clock: Clock,
                             log: EventLog, stats: dict[int, UavStats],
                             mission_done: Callable[[], bool] = lambda: False,
                             ) -> tuple[list[Coroutine[Any, Any, UavStats]], NoLink]:
    """Partition offline, then one independent agent and robot per vehicle. Vehicles in lanes
    (:class:`LaneVehicle`) get :func:`lane_partition_method`'s partition, their holding points
    where their bricks are, and an entry gate."""
    lanes = next((v.plan for v in vehicles if isinstance(v, LaneVehicle)), None)
    method = cfg.partition if lanes is None else lane_partition_method(cfg.partition)
    part = prep.partition(method, len(vehicles), budget_s=cfg.partition_budget_s)
    if lanes is not None:
        lanes.place_holds(part.assignment, prep.graph.deps)
    agents = [
        CommunicationlessAgent(v.uav_id, prep.graph, part.assignment, threshold_s=cfg.threshold_s,
                               policy=cfg.policy, heuristic=cfg.heuristic, seed=cfg.seed, takeover=cfg.takeover,
                               liveness_s=cfg.liveness_s)
        for v in vehicles
    ]
    coros = [
        run_decentralized_robot(v, a, prep.structure, clock, log, stats[v.uav_id],
                                observe_period_s=float(cfg.options.get("observe_period_s", 1.0)),
                                hover_m=prep.model.hover_m, mission_done=mission_done, rejoin_window_s=cfg.rejoin_window_s,
                                max_attempts=cfg.max_attempts, confirm_place=cfg.confirm_place,
                                entry=v.enter if isinstance(v, LaneVehicle) else None)
        for v, a in zip(vehicles, agents)
    ]
    return coros, NoLink(agents)
