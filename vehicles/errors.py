"""The vehicle errors: what an adapter raises when a vehicle cannot do what it was asked
(shared by :mod:`skymason.vehicles.base` and the site sources, so neither imports the other
for them)."""

from __future__ import annotations

from skymason.planner.errors import SkymasonError

__all__ = ["VehicleError", "VehicleLost", "CommandRejected"]


class VehicleError(SkymasonError):
    """A vehicle could not do what it was asked."""

    def __init__(self, uav_id: int, message: str):
        self.uav_id = uav_id
        super().__init__(f"UAV {uav_id}: {message}")


class VehicleLost(VehicleError):
    """The vehicle stopped answering (crash, outage, link loss): its current action is void."""


class CommandRejected(VehicleError):
    """The autopilot refused a command (e.g. arming denied)."""
