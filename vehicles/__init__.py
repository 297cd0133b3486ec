"""skymason.vehicles: one small async interface, :class:`Vehicle` (fly to, pick, place,
observe the site, health), and its adapters. The caller never knows which one it has:

- :class:`SimulatedVehicle` on a :class:`SimulatedSite`, in process, on any :class:`Clock`
  (the virtual clock of Monte Carlo runs, or the wall clock);
- :class:`MavlinkVehicle`, over pymavlink (PX4 and ArduPilot);
- :class:`MavsdkVehicle`, over MAVSDK.

Positions are local NED metres around the site origin, durations seconds. The public API is
the names below (``__all__``); the modules behind them are internal and may change.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from skymason._lazy import lazy_exports

_EXPORTS = {
    "Vehicle": "vehicles.base", "Health": "vehicles.base", "VehicleError": "vehicles.base",
    "VehicleLost": "vehicles.base", "CommandRejected": "vehicles.base", "Clock": "vehicles.clock",
    "SimulatedVehicle": "vehicles.simulated", "SimulatedSite": "vehicles.simulated", "Outage": "vehicles.simulated",
    "MavlinkVehicle": "vehicles.mavlink", "MavsdkVehicle": "vehicles.mavsdk_vehicle",
    "connect_mavsdk_fleet": "vehicles.mavsdk_vehicle", "SiteSource": "vehicles.site_source",
    "SiteUnobservable": "vehicles.site_source", "GeoOrigin": "vehicles.geo",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from skymason.vehicles.base import CommandRejected as CommandRejected, Health as Health, Vehicle as Vehicle
    from skymason.vehicles.base import VehicleError as VehicleError, VehicleLost as VehicleLost
    from skymason.vehicles.clock import Clock as Clock
    from skymason.vehicles.geo import GeoOrigin as GeoOrigin
    from skymason.vehicles.mavlink import MavlinkVehicle as MavlinkVehicle
    from skymason.vehicles.mavsdk_vehicle import MavsdkVehicle as MavsdkVehicle
    from skymason.vehicles.mavsdk_vehicle import connect_mavsdk_fleet as connect_mavsdk_fleet
    from skymason.vehicles.simulated import Outage as Outage, SimulatedSite as SimulatedSite
    from skymason.vehicles.simulated import SimulatedVehicle as SimulatedVehicle
    from skymason.vehicles.site_source import SiteSource as SiteSource, SiteUnobservable as SiteUnobservable
