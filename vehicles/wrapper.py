"""A vehicle that wraps another: what the deconfliction wrappers share.

:class:`VehicleWrapper` is a :class:`~skymason.vehicles.base.Vehicle` around ``inner``: it passes on
what it does not change (position, health, site observation, closing), and it keeps at most
one *background flight*: a flight started as an action returns (the way out of a work zone
after a place, whose outcome is then known), that the next action waits for
(:meth:`_settle`: a vehicle lost on the way is lost then) and the end of a mission cancels
(:meth:`cancel_pending`).
"""

from __future__ import annotations

import asyncio
from collections.abc import Coroutine, Set as AbstractSet
from typing import Any

from skymason.planner.geometry import Ned
from skymason.vehicles.base import Health, Vehicle

__all__ = ["VehicleWrapper"]


class VehicleWrapper(Vehicle):
    """``inner``, passed through (module docstring)."""

    def __init__(self, inner: Vehicle) -> None:
        self.inner = inner
        self.uav_id = inner.uav_id
        self.site_source = inner.site_source
        self._background: asyncio.Future[None] | None = None

    @property
    def position(self) -> Ned:
        return self.inner.position

    async def observe_site(self) -> AbstractSet[int]:
        return await self.inner.observe_site()

    async def health(self) -> Health:
        return await self.inner.health()

    async def check_alive(self) -> None:
        await self.inner.check_alive()

    @property
    def confirmed_by(self) -> str:
        return self.inner.confirmed_by

    async def connect(self) -> None:
        await self.inner.connect()

    async def check_grasp_sensor(self) -> None:
        await self.inner.check_grasp_sensor()

    @property
    def may_be_airborne(self) -> bool:
        return self.inner.may_be_airborne

    @may_be_airborne.setter
    def may_be_airborne(self, value: bool) -> None:
        self.inner.may_be_airborne = value

    # -- the background flight ------------------------------------------------------------------
    def _in_background(self, flight: Coroutine[Any, Any, None]) -> None:
        """Start ``flight`` now; the next action waits for it. Its error, should no action
        come to meet it, is not left unretrieved."""
        self._background = asyncio.ensure_future(flight)
        self._background.add_done_callback(lambda f: f.cancelled() or f.exception())

    async def _settle(self) -> None:
        """Wait for the background flight, if one is under way (its error is this action's)."""
        job, self._background = self._background, None
        if job is not None:
            await job

    async def cancel_pending(self) -> None:
        job, self._background = self._background, None
        if job is not None:
            job.cancel()
            await asyncio.gather(job, return_exceptions=True)  # its error, if any, has nobody left to tell

    async def close(self) -> None:
        await self.cancel_pending()
        await self.inner.close()
