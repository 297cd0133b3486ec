"""The vehicle errors: what an adapter raises when a vehicle cannot do what it was asked
(shared by :mod:`skymason.vehicles.base` and the site sources, so neither imports the other
for them)."""

from __future__ import annotations

from skymason.planner.errors import SkymasonError

__all__ = ["VehicleError", "VehicleLost", "CommandRejected", "VehicleGrounded", "grounded_message"]


class VehicleError(SkymasonError):
    """A vehicle could not do what it was asked."""

    def __init__(self, uav_id: int, message: str):
        self.uav_id = uav_id
        super().__init__(f"UAV {uav_id}: {message}")


class VehicleLost(VehicleError):
    """The vehicle stopped answering (crash, outage, link loss): its current action is void."""


class CommandRejected(VehicleError):
    """The autopilot refused a command (e.g. arming denied)."""


class VehicleGrounded(VehicleError):
    """The vehicle, flown by the mission, reports itself disarmed: its autopilot brought it
    down by itself (a failsafe: ArduCopter's EKF failsafe lands a vehicle that lost its GPS,
    PX4 descends and lands without a position) and it sits on the ground. It still answers,
    but it can do nothing more for the mission: its robot retires at once."""


def grounded_message(mode: str | None = None) -> str:
    """The one message of :class:`VehicleGrounded` (``mode``: the autopilot's mode, if known).

    >>> grounded_message("LAND")
    'disarmed by its autopilot in flight (mode LAND): a failsafe brought it down; it retires'
    """
    where = f" (mode {mode})" if mode else ""
    return f"disarmed by its autopilot in flight{where}: a failsafe brought it down; it retires"
