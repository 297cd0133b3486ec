"""skymason.mission: the asyncio runtime. Robot life cycles, the planner link, metrics, the
event log, experiments and the CLI. The same mission code runs on a virtual clock
(:func:`simulate`, :class:`VirtualTimeLoop`) for Monte Carlo runs and on the wall clock against
MAVLink vehicles (:func:`fly`), or against any :class:`~skymason.vehicles.Vehicle` you bring
(:func:`run_mission`).

The public API is the names below (``__all__``); the modules behind them are internal and may
change.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from skymason._lazy import lazy_exports

_EXPORTS = {
    "MissionConfig": "mission.config", "ConfigError": "mission.config", "PRESETS": "mission.config",
    "parse_crash": "mission.config", "parse_outage": "mission.config",
    "simulate": "mission.runner", "run_mission": "mission.runner", "prepare": "mission.prepared",
    "Prepared": "mission.prepared", "fly": "mission.mavlink_backend", "demo": "mission.mavlink_backend",
    "MissionResult": "mission.metrics", "UavStats": "mission.metrics", "EventLog": "mission.events",
    "VirtualTimeLoop": "mission.virtual_time", "run_virtual": "mission.virtual_time",
    "run_many": "mission.experiments", "table1": "mission.experiments", "fig11": "mission.experiments",
    "main": "mission.cli",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from skymason.mission.cli import main as main
    from skymason.mission.config import PRESETS as PRESETS, ConfigError as ConfigError
    from skymason.mission.config import MissionConfig as MissionConfig
    from skymason.mission.config import parse_crash as parse_crash, parse_outage as parse_outage
    from skymason.mission.events import EventLog as EventLog
    from skymason.mission.experiments import fig11 as fig11, run_many as run_many, table1 as table1
    from skymason.mission.mavlink_backend import demo as demo, fly as fly
    from skymason.mission.metrics import MissionResult as MissionResult, UavStats as UavStats
    from skymason.mission.prepared import Prepared as Prepared, prepare as prepare
    from skymason.mission.runner import run_mission as run_mission, simulate as simulate
    from skymason.mission.virtual_time import VirtualTimeLoop as VirtualTimeLoop, run_virtual as run_virtual
