"""skymason: a team of UAVs builds a structure of bricks together, robustly, over MAVLink
(Umili et al., ICUAS 2020).

Five subpackages, each with its own public API (``__all__``):

- :mod:`skymason.planner`: the sans-IO core (structures, assembly graph, both strategies);
- :mod:`skymason.vehicles`: the async :class:`~skymason.vehicles.Vehicle` interface and its
  adapters (simulated, pymavlink, MAVSDK);
- :mod:`skymason.mission`: the asyncio runtime (missions on virtual or wall-clock time,
  experiments, the CLI);
- :mod:`skymason.mock_autopilot`: a SITL-style MAVLink vehicle emulator and its pytest fixtures.
- :mod:`skymason.worksite`: the construction site as its own component (the site model, and
  the site process that watches any autopilot's gripper and serves the site observation).

The most used names are re-exported here.

>>> import skymason
>>> r = skymason.simulate(skymason.MissionConfig(structure="icuas2020", uavs=3, seed=0))
>>> r.complete, r.bricks
(True, 23)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from skymason._lazy import lazy_exports
from skymason._version import __version__

_EXPORTS = {
    "load_structure": "planner.library", "Structure": "planner.structure", "AssemblyGraph": "planner.assembly_graph",
    "DurationModel": "planner.durations", "CentralizedPlanner": "planner.centralized",
    "CommunicationlessAgent": "planner.decentralized", "make_partition": "planner.partition",
    "SkymasonError": "planner.errors", "Ned": "planner.geometry",
    "Vehicle": "vehicles.base", "SimulatedVehicle": "vehicles.simulated",
    "MissionConfig": "mission.config", "simulate": "mission.runner", "run_mission": "mission.runner",
    "fly": "mission.mavlink_backend", "MissionResult": "mission.metrics",
    "MockFleet": "mock_autopilot.fleet",
}
__all__ = ["__version__", *sorted(_EXPORTS)]
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from skymason.mission.config import MissionConfig as MissionConfig
    from skymason.mission.mavlink_backend import fly as fly
    from skymason.mission.metrics import MissionResult as MissionResult
    from skymason.mission.runner import run_mission as run_mission, simulate as simulate
    from skymason.mock_autopilot.fleet import MockFleet as MockFleet
    from skymason.planner.assembly_graph import AssemblyGraph as AssemblyGraph
    from skymason.planner.centralized import CentralizedPlanner as CentralizedPlanner
    from skymason.planner.decentralized import CommunicationlessAgent as CommunicationlessAgent
    from skymason.planner.durations import DurationModel as DurationModel
    from skymason.planner.errors import SkymasonError as SkymasonError
    from skymason.planner.geometry import Ned as Ned
    from skymason.planner.library import load_structure as load_structure
    from skymason.planner.partition import make_partition as make_partition
    from skymason.planner.structure import Structure as Structure
    from skymason.vehicles.base import Vehicle as Vehicle
    from skymason.vehicles.simulated import SimulatedVehicle as SimulatedVehicle
