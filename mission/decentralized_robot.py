"""The robot life cycle of the communication-less strategy (paper Fig. 8).

Each robot observes the construction through its own vehicle (``observe_site``), asks its
own :class:`~skymason.planner.decentralized.CommunicationlessAgent` what to do, and executes the
pick-and-place. No message passes between robots, nor to a planner: the only shared thing
is the wall itself. At the wall a robot looks again: if the slot is already filled (another
robot took the brick over), it drops its brick.

Deconflicted (vehicles in lanes, :class:`~skymason.mission.lane_vehicle.LaneVehicle`), the robot's
gate waits for the brick's dependencies and then for the way in to the slot
(:meth:`~skymason.mission.lane_vehicle.LaneVehicle.enter`) before the first release, and drops the
brick at its holding point if the slot is seen filled meanwhile; the offline partition is then
:func:`lane_partition_method`'s. A robot whose agent observes one of its own risky bricks
(Algorithm 3) with no safe one left fetches that brick at once, and waits with it at the wall,
when every dependency it misses is seen being brought (another UAV waiting over its foot, or on
its way to it: :meth:`~skymason.mission.lane_vehicle.LaneVehicle.being_brought`) or belongs to a
UAV the site sees in the air (likely on its way to bring it); if they are not on the wall within
:data:`EARLY_GIVE_UP_S`, it lets the brick go off the wall and asks its agent again (whose
threshold and re-allocation then apply). The agent itself is Algorithm 3 as is.
"""

from __future__ import annotations

import functools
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

Entry = Callable[[Brick, Callable[[AbstractSet[int]], bool], "float | None", "float | None"], Awaitable[bool]]
"""How a robot waits for a brick's dependencies and the way in to its slot:
``entry(brick, feasible, seen_s, give_up_s)`` -> ``False`` if the brick was seen on the wall
meanwhile, or not feasible within ``give_up_s`` (:meth:`LaneVehicle.enter`)."""

LANE_PARTITION = "zones"
"""The partition method the communication-less strategy flies in lanes with, unless another
than the default is asked for: zones along the wall, one per lane (:mod:`skymason.planner.partition`)."""


EARLY_GIVE_UP_S = 60.0
"""How long a robot that fetched a risky brick early (its dependencies seen being brought) waits
at the wall for them before it lets the brick go (mission seconds)."""

Brought = Callable[[AbstractSet[int]], AbstractSet[int]]
"""The open bricks the other UAVs are seen bringing, given the wall (:meth:`LaneVehicle.being_brought`)."""

InTheAir = Callable[[], AbstractSet[int]]
"""The UAVs the site sees in the air (:meth:`LaneVehicle.in_the_air`)."""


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
                                  confirm_place: bool = False, entry: Entry | None = None,
                                  brought: Brought | None = None, in_the_air: InTheAir | None = None,
                                  others_at_work: Callable[[], bool] = lambda: False) -> UavStats:
    """Run one robot until the wall is complete, or it is lost for good. A vehicle lost and
    back within ``rejoin_window_s`` seconds, or later while ``others_at_work()`` (the wall is
    seen growing), carries on (it tells nobody: there is nobody).
    ``entry`` (deconflicted vehicles) waits for the way in to a slot before its first release;
    with ``brought`` and ``in_the_air`` too, a risky brick whose dependencies are seen being
    brought is fetched at once (module docstring)."""
    return await with_recovery(
        vehicle, lambda: _life_cycle(vehicle, agent, structure, clock, log, stats, observe_period_s, hover_m, max_attempts,
                                     confirm_place, entry, brought, in_the_air),
        clock,
        log, stats, mission_done=mission_done, window_s=rejoin_window_s, others_at_work=others_at_work)


async def _life_cycle(vehicle: Vehicle, agent: CommunicationlessAgent, structure: Structure, clock: Clock,
                      log: EventLog, stats: UavStats, observe_period_s: float, hover_m: float,
                      max_attempts: int, confirm_place: bool, entry: Entry | None,
                      brought: Brought | None, in_the_air: InTheAir | None) -> UavStats:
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
            stats.landed = True
            return stats
        early = _early(agent, d, observed, brought, in_the_air) if isinstance(d, Observe) and entry is not None else None
        if isinstance(d, Observe) and early is None:
            t = clock.now()
            await clock.sleep(observe_period_s)
            stats.waiting_s += clock.now() - t
            stats.span("waiting", t, clock.now(), d.target)
            continue
        if early is not None:
            brick = structure.brick(early)
            log.emit(clock.now(), uav, "assigned", brick.id, kind="risky", risky=True, owner=agent.owner[brick.id],
                     early=True)
        else:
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
                                          t if graph.is_feasible(brick.id, seen) else None,
                                          EARLY_GIVE_UP_S if early is not None else None)
                finally:
                    stats.waiting_s += clock.now() - t
                    stats.span("holding", t, clock.now(), brick.id)
                if went_in:
                    return GateAnswer.GO, 0.0
                return (GateAnswer.CLOSED if brick.id in await vehicle.observe_site() else GateAnswer.ABANDON), 0.0
            if not graph.is_feasible(brick.id, seen):
                return GateAnswer.HOLD, observe_period_s
            return GateAnswer.GO, 0.0

        outcome = await pick_and_place(vehicle, structure, brick, gate, clock, log, stats, hover_m,
                                       max_attempts=max_attempts, confirm=confirm_place)
        assert outcome in (Delivery.PLACED, Delivery.DROPPED, Delivery.FOUND_PLACED)


def _early(agent: CommunicationlessAgent, d: Observe, observed: AbstractSet[int], brought: Brought | None,
           in_the_air: InTheAir | None) -> int | None:
    """The risky brick of its own the agent observes (``d``), worth fetching now: it has no
    safe one left, and every dependency it misses is seen being brought or belongs to a UAV seen
    in the air; else ``None``. (Only what the agent decided and the wall: any agent that decides
    alike makes the robot do alike.)"""
    b = d.target
    if b is None or agent.owner.get(b) != agent.uav or b in observed or brought is None:
        return None
    graph = agent.graph
    missing = [x for x in graph.deps[b] if x not in observed]
    if not missing or any(x not in observed and graph.is_feasible(x, observed) for x in agent.mine):
        return None  # feasible already, or a safe brick of its own to do first
    coming = brought(observed)
    air = in_the_air() if in_the_air is not None and not all(x in coming for x in missing) else frozenset()
    return b if all(x in coming or agent.owner.get(x) in air for x in missing) else None


def decentralized_coroutines(cfg: MissionConfig, prep: Prepared, vehicles: Sequence[Vehicle], clock: Clock,
                             log: EventLog, stats: dict[int, UavStats],
                             mission_done: Callable[[], bool] = lambda: False,
                             others_at_work: Callable[[int], bool] = lambda uav: False,
                             ) -> tuple[list[Coroutine[Any, Any, UavStats]], NoLink]:
    """Partition offline, then one independent agent and robot per vehicle. Vehicles in lanes
    (:class:`LaneVehicle`) get :func:`lane_partition_method`'s partition, their plan the bricks'
    dependencies, and their robots an entry gate and the early fetch (module docstring)."""
    lanes = next((v.plan for v in vehicles if isinstance(v, LaneVehicle)), None)
    own = [isinstance(v, LaneVehicle) and not v.passes_through for v in vehicles]  # lanes of their own
    method = cfg.partition if lanes is None else lane_partition_method(cfg.partition)
    part = prep.partition(method, len(vehicles), budget_s=cfg.partition_budget_s)
    if lanes is not None:
        lanes.set_dependencies(prep.graph.deps)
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
                                entry=v.enter if isinstance(v, LaneVehicle) and lane else None,
                                brought=v.being_brought if isinstance(v, LaneVehicle) and lane else None,
                                in_the_air=v.in_the_air if isinstance(v, LaneVehicle) and lane else None,
                                others_at_work=functools.partial(others_at_work, v.uav_id))
        for v, a, lane in zip(vehicles, agents, own)
    ]
    return coros, NoLink(agents)
