"""The vehicle interface: what the mission runtime needs from a UAV, and nothing more.

Every backend (the in-process :class:`skymason.vehicles.simulated.SimulatedVehicle`, the pymavlink
and MAVSDK adapters) implements :class:`Vehicle`. Mission code holds a ``Vehicle`` and never
knows which one it has. Positions are local NED metres (see :mod:`skymason.planner.geometry`), times
are mission seconds of the vehicle's :class:`skymason.vehicles.clock.Clock`.

Contract of the pick-and-place actions (paper section III):

- :meth:`Vehicle.fly_to` flies to a point and returns when the vehicle is there (judged from
  position telemetry, never from a command acknowledgement). Flight always succeeds unless
  the vehicle is lost.
- :meth:`Vehicle.pick` is one grasp attempt at the stock: descend, grab, climb back to the
  altitude it started from. It returns ``True`` if the brick is held.
- :meth:`Vehicle.place` is one release attempt: fly over the brick's slot, descend to its
  pose, release, climb back. It returns ``True`` if the brick is now on the wall; on
  ``False`` the brick is still in the gripper.
- Any of them raises :class:`VehicleLost` when the vehicle stops answering (crash, link
  loss). Backend errors (pymavlink, MAVSDK) never leak out of an adapter.
"""

from __future__ import annotations

import abc
from collections.abc import Set as AbstractSet
from dataclasses import dataclass
from typing import TYPE_CHECKING

from skymason.planner.geometry import Ned
from skymason.planner.structure import Brick
from skymason.vehicles.errors import CommandRejected, VehicleError, VehicleLost

if TYPE_CHECKING:
    from skymason.vehicles.site_source import SiteSource

__all__ = ["Vehicle", "Health", "VehicleError", "VehicleLost", "CommandRejected"]


@dataclass(frozen=True, slots=True)
class Health:
    """A snapshot of a vehicle's health.

    ``last_heard_s`` is the mission time (seconds) of the last sign of life; ``position`` is
    the last known local NED position in metres, ``battery_pct`` 0-100 or ``None``.
    """

    uav_id: int
    alive: bool
    armed: bool
    position: Ned | None
    last_heard_s: float
    battery_pct: float | None = None
    holding_brick: bool = False


class Vehicle(abc.ABC):
    """One UAV. ``uav_id`` is 1..N and equals the vehicle's MAVLink system id."""

    uav_id: int

    @abc.abstractmethod
    async def start(self) -> None:
        """Connect, arm and take off to a safe altitude if needed. Idempotent."""

    async def connect(self) -> None:
        """Everything :meth:`start` does on the ground, and nothing that leaves it: the link,
        the vehicle's heartbeat, its home and position, its pre-arm checks. No arming. A
        mission connects every vehicle and checks what can be checked on the ground (site
        observation, grasp source, system ids) before the first one is armed. Idempotent;
        default: nothing (a simulated vehicle has nothing to connect)."""

    async def check_grasp_sensor(self) -> None:
        """On the ground: the grasp source the vehicle relies on answers (a MAVLink vehicle
        with ``--grasp sensor``: its sensor reports); :class:`VehicleError` if not. Default:
        nothing to check."""

    _may_be_airborne: bool = True

    @property
    def may_be_airborne(self) -> bool:
        """Whether the vehicle may have left the ground: ``False`` until it was sent an arm
        command (an adapter that knows sets it), so that a mission ended during start-up brings
        down exactly the vehicles that may be in the air. Default: ``True``."""
        return self._may_be_airborne

    @may_be_airborne.setter
    def may_be_airborne(self, value: bool) -> None:
        self._may_be_airborne = value

    @abc.abstractmethod
    async def fly_to(self, target: Ned) -> None:
        """Fly to ``target`` (local NED metres); return on arrival. Raises :class:`VehicleLost`."""

    @abc.abstractmethod
    async def pick(self, brick: Brick, stock: Ned) -> bool:
        """One grasp attempt of ``brick`` at the stock point ``stock`` below the vehicle."""

    @abc.abstractmethod
    async def place(self, brick: Brick) -> bool:
        """One release attempt of the held brick at ``brick.pose``; ``True`` if it is placed."""

    site_source: SiteSource | None = None
    """Where this vehicle's view of the construction comes from (:mod:`skymason.vehicles.site_source`)."""

    @property
    def confirmed_by(self) -> str:
        """What confirmed a release that :meth:`place` reported placed, one of
        :data:`~skymason.vehicles.grasp.CONFIRMATIONS`: here ``"simulated"`` (the simulation
        knows); the MAVLink adapters say it by their grasp source and autopilot."""
        return "simulated"

    @property
    def pick_pad(self) -> Ned | None:
        """Where this vehicle picks bricks, if it has a pad of its own at the stock (local NED
        metres; ``None``: the structure's stock point)."""
        return None

    @property
    def home_point(self) -> Ned | None:
        """Where the vehicle started on the ground, if it knows (local NED metres; ``None``: it
        is airborne at start, above where it took off)."""
        return None

    def wait_point(self, brick: Brick) -> Ned | None:
        """Where this vehicle goes with ``brick`` to wait until it may place it, if it has a
        place of its own (local NED metres; ``None``: the brick's segment safe point, shared by
        every UAV working on that segment)."""
        return None

    async def observe_site(self) -> AbstractSet[int]:
        """The ids of the bricks the vehicle sees placed on the structure (a set), from its
        :attr:`site_source`; :class:`~skymason.vehicles.site_source.SiteUnobservable` if it has none."""
        if self.site_source is None:
            from skymason.vehicles.site_source import SiteUnobservable

            raise SiteUnobservable(self.uav_id, "no site observation source is configured")
        return await self.site_source.observe()

    @abc.abstractmethod
    async def health(self) -> Health:
        """A health snapshot; never raises for a lost vehicle (``alive`` is then ``False``)."""

    @property
    @abc.abstractmethod
    def position(self) -> Ned:
        """Last known local NED position, metres."""

    async def check_alive(self) -> None:
        """Raise :class:`VehicleLost` if the vehicle is silent (the default asks :meth:`health`)."""
        h = await self.health()
        if not h.alive:
            raise VehicleLost(self.uav_id, "not answering")

    async def drop(self) -> None:
        """Let go of a held brick that has nowhere to go (its slot is already filled)."""

    async def land(self) -> None:
        """Go home and land at the end of the mission (default: stay)."""

    async def cancel_pending(self) -> None:
        """Cancel what the vehicle still does on its own after an action returned (e.g. a
        deconflicted vehicle's flight out of the work zone) when the mission ends. Default:
        nothing."""

    async def land_here(self) -> None:
        """Land straight down from where the vehicle is (a deconflicted mission brings it
        above its home first, through airspace it was granted: an autopilot's own return
        would climb and cross others). Default: :meth:`land`."""
        await self.land()

    async def close(self) -> None:
        """Release the link; the vehicle object is not used afterwards."""

    async def __aenter__(self) -> Vehicle:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()
