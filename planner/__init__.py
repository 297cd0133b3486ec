"""skymason.planner: the sans-IO core. Structures, the assembly graph, both allocation
strategies, the offline partition. No I/O, no asyncio, no clock of its own: every call takes
the state and the mission time (seconds) and returns a decision.

The public API is the names below (``__all__``); the modules behind them are internal and may
change. Positions are local NED metres (:class:`Ned`), durations seconds.

>>> from skymason.planner import AssemblyGraph, CentralizedPlanner, DurationModel, TaskRequest, load_structure
>>> s = load_structure("icuas2020")
>>> planner = CentralizedPlanner(AssemblyGraph(s), DurationModel())
>>> planner.handle(TaskRequest(uav=1, position=s.stock.above(2.0)), 0.0).brick in {b.id for b in s.bricks}
True
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from skymason._lazy import lazy_exports

_EXPORTS = {
    # structures
    "Structure": "planner.structure", "Brick": "planner.structure", "BrickType": "planner.structure",
    "Segment": "planner.structure", "Ned": "planner.geometry", "Pose": "planner.geometry",
    "load_structure": "planner.library", "generate_wall": "planner.library", "icuas2020": "planner.library",
    "mbzirc2020": "planner.library", "read_structure_file": "planner.structure_file",
    # the assembly graph and the duration model
    "AssemblyGraph": "planner.assembly_graph", "DurationModel": "planner.durations",
    # the centralized, communication-based planner (Alg. 1-2) and its messages
    "CentralizedPlanner": "planner.centralized", "heuristic_names": "planner.heuristics",
    "TaskRequest": "planner.messages", "PlaceCheck": "planner.messages", "Placed": "planner.messages",
    "Dropped": "planner.messages", "Lost": "planner.messages", "Progress": "planner.messages",
    "Task": "planner.messages", "Wait": "planner.messages", "GoHome": "planner.messages", "Go": "planner.messages",
    "Hold": "planner.messages", "Closed": "planner.messages", "Abandon": "planner.messages", "Ack": "planner.messages",
    # the distributed, communication-less strategy (Alg. 3) and its offline partition (eq. 10)
    "CommunicationlessAgent": "planner.decentralized", "Execute": "planner.decentralized",
    "Observe": "planner.decentralized", "Finished": "planner.decentralized",
    "make_partition": "planner.partition", "Partition": "planner.partition",
    "interdependencies": "planner.partition", "partition_methods": "planner.partition",
    # errors
    "SkymasonError": "planner.errors", "StructureError": "planner.errors", "PlannerError": "planner.errors",
    "PartitionError": "planner.partition",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from skymason.planner.assembly_graph import AssemblyGraph as AssemblyGraph
    from skymason.planner.centralized import CentralizedPlanner as CentralizedPlanner
    from skymason.planner.decentralized import CommunicationlessAgent as CommunicationlessAgent
    from skymason.planner.decentralized import Execute as Execute, Finished as Finished, Observe as Observe
    from skymason.planner.durations import DurationModel as DurationModel
    from skymason.planner.errors import PlannerError as PlannerError, SkymasonError as SkymasonError
    from skymason.planner.errors import StructureError as StructureError
    from skymason.planner.geometry import Ned as Ned, Pose as Pose
    from skymason.planner.heuristics import heuristic_names as heuristic_names
    from skymason.planner.library import generate_wall as generate_wall, icuas2020 as icuas2020
    from skymason.planner.library import load_structure as load_structure, mbzirc2020 as mbzirc2020
    from skymason.planner.messages import Abandon as Abandon, Ack as Ack, Closed as Closed, Dropped as Dropped
    from skymason.planner.messages import Go as Go, GoHome as GoHome, Hold as Hold, Lost as Lost
    from skymason.planner.messages import PlaceCheck as PlaceCheck, Placed as Placed, Progress as Progress
    from skymason.planner.messages import Task as Task, TaskRequest as TaskRequest, Wait as Wait
    from skymason.planner.partition import Partition as Partition, PartitionError as PartitionError
    from skymason.planner.partition import interdependencies as interdependencies, make_partition as make_partition
    from skymason.planner.partition import partition_methods as partition_methods
    from skymason.planner.structure import Brick as Brick, BrickType as BrickType, Segment as Segment
    from skymason.planner.structure import Structure as Structure
    from skymason.planner.structure_file import read_structure_file as read_structure_file
